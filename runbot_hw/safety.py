"""Fault detection for the control loop: what makes it latch into safe-off.

Board errors are caught by the loop itself; this module looks at what a sample says: a
non-finite value, a sample that stopped changing (stale), a joint outside its calibrated range,
a run of overruns, and a fall (neither foot on the ground for too long).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_io.samples import JOINTS, RawSample
from runbot_hw.calibration import Calibration
from runbot_hw.frames import SensorFrame


@dataclass(frozen=True)
class SafetyLimits:
    stale_ticks: int = 5
    """This many reads in a row with the same board sequence number and time: stale."""
    range_margin_deg: float = 15.0
    """A joint further than this outside its calibrated range: a broken or slipped pot."""
    overrun_streak: int = 10
    """This many ticks in a row that each skipped deadlines."""
    airborne_s: float = 1.0
    """No foot contact at all for this long: the robot fell or was lifted."""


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
        self.reset()

    def reset(self) -> None:
        self._last: tuple[int, int] | None = None
        self._same = 0
        self._overruns = 0
        self._airborne = 0

    def check_sample(self, raw: RawSample) -> str | None:
        """Before the pipeline: values that must not reach the controller."""
        cause = sample_fault(raw)
        if cause:
            return cause
        key = (raw.seq, raw.t_ns)
        self._same = self._same + 1 if key == self._last else 0
        self._last = key
        if self._same >= self.limits.stale_ticks:
            return f"stale sample: the board repeated sample {raw.seq} {self._same + 1} times"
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

    def check_timing(self, skipped: int) -> str | None:
        self._overruns = self._overruns + 1 if skipped else 0
        if self._overruns >= self.limits.overrun_streak:
            return f"overrun streak: {self._overruns} ticks in a row missed their deadline"
        return None
