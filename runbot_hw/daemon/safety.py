"""Fault detection for the control loop: what makes it latch into safe-off.

Board errors are caught by the loop itself; this module looks at what a sample says: a
non-finite value, a sample that stopped changing (stale), a sensor that does not move while
the motors drive (stuck), a joint outside its calibrated range, a run of overruns, a stall
(the loop did not run for longer than its tick budget: the process was stopped or starved),
and a fall (neither foot on the ground for too long); at what a command would do: a
non-finite or out-of-range motor voltage or UBC pulse is never written; and at the log: a
run whose log can no longer be written is not left driving the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_io.samples import ACCEL, JOINTS, RawCommand, RawSample, command_problem
from runbot_hw.controller.calibration import Calibration
from runbot_hw.controller.frames import SensorFrame


@dataclass(frozen=True)
class SafetyLimits:
    stale_ticks: int = 5
    """This many reads in a row of the same sample (board sequence number and time), i.e.
    ``stale_ticks - 1`` repeats: stale. The fault comes on the last of them."""
    stall_ticks: int = 25
    """The tick budget: a tick that starts more than this many periods after the one before
    it was due (the process was stopped, e.g. SIGSTOP, or starved of CPU) is a stall. 25
    periods is 100 ms at 250 Hz, the serial device's default watchdog; the config's
    ``stall_ticks`` sets it."""
    range_margin_deg: float = 15.0
    """A joint further than this outside its calibrated range: a broken or slipped pot."""
    overrun_streak: int = 10
    """This many ticks in a row that each skipped deadlines."""
    airborne_s: float = 1.0
    """No foot contact at all for this long: the robot fell or was lifted."""
    stuck_s: float = 1.0
    """A pot (or the accelerometer) that stays within ``stuck_v`` of one value for this many
    seconds of ticks on which its motor (any motor, for the accelerometer) was driven with
    more than ``stuck_drive_v``: a broken wire, a slipped pot or a dead sensor. A driven joint
    moves 50–150°/s (≈ 1–3 V/s at the pots), so a second without moving is far from walking;
    ticks without drive neither count nor reset."""
    stuck_v: float = 0.02
    """≈ 1° at the pots, ten AD steps of the 12-bit ±4.096 V input: ten times the sim's pot
    noise, so a stuck but noisy channel is still caught."""
    stuck_drive_v: float = 0.5
    """Motor voltage (before the calibration's sign) above which a motor counts as driving."""


def sample_fault(raw: RawSample) -> str | None:
    """A non-finite input: a broken wire or a driver bug, never something to act on."""
    for name, value in raw.analog.items():
        if not math.isfinite(value):
            return f"analog channel {name!r} reads {value!r}"
    return None


class SafetyMonitor:
    """Per-tick checks with the little state they need (counters)."""

    def __init__(self, calibration: Calibration, rate_hz: float,
                 limits: SafetyLimits | None = None) -> None:
        self.limits = limits or SafetyLimits()
        self.calibration = calibration
        self.airborne_ticks = max(1, round(self.limits.airborne_s * rate_hz))
        self.period_ns = round(1e9 / rate_hz)
        self.reset()

        self.stuck_ticks = max(1, round(self.limits.stuck_s * rate_hz))
        lo = min(self.calibration.ubc.pulse_us_at_min, self.calibration.ubc.pulse_us_at_max)
        hi = max(self.calibration.ubc.pulse_us_at_min, self.calibration.ubc.pulse_us_at_max)
        self._pulse_range = (lo, hi)

    def reset(self) -> None:
        self._last: tuple[int, int] | None = None
        self._same = 0
        self._overruns = 0
        self._airborne = 0
        self._anchor: dict[str, float] = {}
        self._still: dict[str, int] = dict.fromkeys((*JOINTS, ACCEL), 0)
        self._driven: tuple[bool, ...] = (False,) * len(JOINTS)

    def check_sample(self, raw: RawSample) -> str | None:
        """Before the pipeline: values that must not reach the controller."""
        cause = sample_fault(raw)
        if cause:
            return cause
        key = (raw.seq, raw.t_ns)
        self._same = self._same + 1 if key == self._last else 0
        self._last = key
        if self._same + 1 >= self.limits.stale_ticks:
            return (f"stale sample: the board gave sample {raw.seq} {self._same + 1} times in "
                    "a row")
        return self._check_stuck(raw)

    def _check_stuck(self, raw: RawSample) -> str | None:
        driven = self._driven
        any_driven = any(driven)
        eps, anchor, still = self.limits.stuck_v, self._anchor, self._still
        for name, drive in (*zip(JOINTS, driven), (ACCEL, any_driven)):
            value = raw.analog[name]
            ref = anchor.get(name)
            if ref is None or abs(value - ref) > eps:
                anchor[name] = value
                still[name] = 0
            elif drive:
                still[name] += 1
                if still[name] >= self.stuck_ticks:
                    what = "accelerometer" if name == ACCEL else f"pot {name!r}"
                    return (f"stuck sensor: the {what} stayed within {eps:g} V of "
                            f"{ref:.3f} V for {self.limits.stuck_s:g} s while the motors "
                            "drove")
        return None

    def check_command(self, command: RawCommand) -> str | None:
        """Before the write: a non-finite value, a motor beyond its calibrated limit, a UBC
        pulse beyond the calibrated ends. The command then counts for stuck detection."""
        problem = command_problem(command)
        if problem is not None:
            return f"refused output: {problem}"
        for name, cal in zip(JOINTS, self.calibration.motors):
            volts = command.motor_v.get(name, 0.0)
            if abs(volts) > cal.limit_v * (1 + 1e-9):
                return (f"refused output: motor {name!r} commanded {volts!r} V, beyond its "
                        f"calibrated limit ±{cal.limit_v:g} V")
        lo, hi = self._pulse_range
        if not lo <= command.ubc_pulse_us <= hi:
            return (f"refused output: UBC pulse width {command.ubc_pulse_us!r} µs outside "
                    f"the calibrated {lo:g}–{hi:g} µs")
        drive = self.limits.stuck_drive_v
        self._driven = tuple(abs(command.motor_v.get(name, 0.0)) > drive for name in JOINTS)
        return None

    def check_frame(self, frame: SensorFrame) -> str | None:
        """After calibration: a sensor outside its range, or a fall."""
        margin = self.limits.range_margin_deg
        for name, angle, cal in zip(JOINTS, frame.angles_deg, self.calibration.joints):
            if not cal.min_deg - margin <= angle <= cal.max_deg + margin:
                return (f"sensor {name} reads {angle:.1f}°, outside its calibrated range "
                        f"{cal.min_deg:g}–{cal.max_deg:g}° (± {margin:g}°)")
        self._airborne = 0 if any(frame.contact) else self._airborne + 1
        if self._airborne >= self.airborne_ticks:
            return f"fall: no foot contact for {self.limits.airborne_s:g} s"
        return None

    def check_stall(self, gap_ns: int, board_paced: bool = False) -> str | None:
        """``gap_ns``: the time since the previous tick started. More than one period plus
        the tick budget is a stall, however many ticks it skipped. ``board_paced``: the
        loop waits on the board's samples, so a board that sent none stalls it too."""
        budget = self.limits.stall_ticks
        late = gap_ns - self.period_ns
        if late <= budget * self.period_ns:
            return None
        return (f"stall: the control loop did not run for {late / 1e9:.3f} s (the tick "
                f"budget is {budget} periods, {budget * self.period_ns / 1e9:g} s): the "
                "process was stopped or starved" +
                (", or the board sent no sample" if board_paced else ""))

    def check_timing(self, skipped: int) -> str | None:
        self._overruns = self._overruns + 1 if skipped else 0
        if self._overruns >= self.limits.overrun_streak:
            return f"overrun streak: {self._overruns} ticks in a row missed their deadline"
        return None
