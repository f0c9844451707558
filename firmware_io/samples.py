"""What a board reads and writes: volts, bits and pulse widths, never neurons or degrees.

Times are integers in nanoseconds (``t_ns``) of the board's or the host's monotonic clock.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

JOINTS: tuple[str, ...] = ("lhip", "lknee", "rhip", "rknee")
"""Joint names, used for pots, motors, MJCF joints and calibration keys alike."""

FEET: tuple[str, ...] = ("lfoot", "rfoot")
ACCEL = "accel"
ANALOG_CHANNELS: tuple[str, ...] = (*JOINTS, *FEET, ACCEL)
"""The analog inputs every RunBot board provides, in volts."""


@dataclass(frozen=True, slots=True)
class RawSample:
    """One scan of the board's inputs.

    ``analog`` holds volts per named channel (:data:`ANALOG_CHANNELS` at least), ``digital``
    any digital input bits, ``seq`` the board's own sample counter (stale detection).
    """

    t_ns: int
    analog: Mapping[str, float]
    digital: int = 0
    seq: int = 0


@dataclass(frozen=True, slots=True)
class RawCommand:
    """One set of outputs: DA volts per motor and the UBC servo pulse width in µs."""

    motor_v: Mapping[str, float]
    ubc_pulse_us: float
    digital: int = 0
    extra: Mapping[str, float] = field(default_factory=dict)


def zero_command(ubc_pulse_us: float) -> RawCommand:
    """All motors at 0 V, the UBC at the given pulse width."""
    return RawCommand(motor_v=dict.fromkeys(JOINTS, 0.0), ubc_pulse_us=ubc_pulse_us)


PULSE_RANGE_US: tuple[float, float] = (400.0, 2600.0)
"""Servo pulse widths any board accepts: beyond them an RC servo hits its end stop (or, on
many, starts to turn without end)."""

MOTOR_RANGE_V: float = 10.0
"""The largest DA voltage any board is asked for (the USB-DUX D outputs ±4.096 V)."""


def command_problem(command: RawCommand) -> str | None:
    """What makes a command unfit for any board (a non-finite or absurd value), or None."""
    for name, volts in command.motor_v.items():
        if not -MOTOR_RANGE_V <= volts <= MOTOR_RANGE_V:  # NaN fails both
            return f"motor {name!r} commanded {volts!r} V (allowed ±{MOTOR_RANGE_V:g} V)"
    lo, hi = PULSE_RANGE_US
    if not lo <= command.ubc_pulse_us <= hi:
        return (f"UBC pulse width {command.ubc_pulse_us!r} µs outside {lo:g}–{hi:g} µs")
    for name, value in command.extra.items():
        if not math.isfinite(value):
            return f"output {name!r} commanded {value!r}"
    return None
