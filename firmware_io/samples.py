"""What a board reads and writes: volts, bits and pulse widths, never neurons or degrees.

Times are integers in nanoseconds (``t_ns``) of the board's or the host's monotonic clock.
"""

from __future__ import annotations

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
