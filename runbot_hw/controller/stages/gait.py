"""Gait profiles: thresholds and gains of the reflexive leg network, as data.

A profile holds the hip and knee stretch-receptor thresholds (degrees) and the push-pull gains
(volts). θ_ES = max, θ_FS = min per joint; the AEA threshold follows from the hip range
(docs/robot.md §2.4 item 3, §2.6).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class GaitProfile:
    """Thresholds in degrees, sigmoid slopes per degree, gains in volts."""

    name: str = "default"
    min_hip: float = 78.0
    max_hip: float = 100.0
    min_knee: float = 115.0
    max_knee: float = 175.0
    gain_hip: float = 2.2
    gain_knee: float = 1.8
    hip_alpha: float = 4.0
    knee_alpha: float = 2.0
    aea_alpha: float = 4.0
    aea_fraction: float = 0.03
    """θ_A = max_hip − aea_fraction·(max_hip − min_hip)."""
    touchdown_aea: float = 0.6
    """Flip-flop: the swing leg's AEA output must reach this for a touchdown to count."""
    touchdown_knee_deg: float = 171.0
    """Flip-flop: the swing knee must be at least this straight for a touchdown to count."""

    def as_dict(self) -> dict[str, float | str]:
        return {name: getattr(self, name) for name in self.__slots__}  # type: ignore[attr-defined]

    @property
    def aea_deg(self) -> float:
        return self.max_hip - self.aea_fraction * (self.max_hip - self.min_hip)

    def validate(self) -> list[str]:
        """Problems with the profile, as messages naming the field."""
        problems = []
        if not self.min_hip < self.max_hip:
            problems.append(f"min_hip ({self.min_hip}) must be below max_hip ({self.max_hip})")
        if not self.min_knee < self.max_knee:
            problems.append(
                f"min_knee ({self.min_knee}) must be below max_knee ({self.max_knee})"
            )
        for name in ("gain_hip", "gain_knee", "hip_alpha", "knee_alpha", "aea_alpha"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.aea_fraction < 1:
            problems.append(f"aea_fraction must be in [0, 1), got {self.aea_fraction}")
        for name in ("min_hip", "max_hip", "min_knee", "max_knee", "touchdown_knee_deg"):
            if not 0 <= getattr(self, name) <= 360:
                problems.append(f"{name} must be an angle in [0, 360]°, got {getattr(self, name)}")
        for name in ("gain_hip", "gain_knee"):
            if not getattr(self, name) <= 10:
                problems.append(f"{name} must be at most 10 V, got {getattr(self, name)}")
        for name in ("hip_alpha", "knee_alpha", "aea_alpha"):
            if not getattr(self, name) <= 1000:
                problems.append(f"{name} must be at most 1000 per degree, "
                                f"got {getattr(self, name)}")
        if not 0 <= self.touchdown_aea <= 1:
            problems.append(f"touchdown_aea must be in [0, 1], got {self.touchdown_aea}")
        return problems
