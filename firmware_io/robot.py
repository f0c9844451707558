"""RunBot's mechanical facts, in one place for the mock, the simulator and the controller.

Joint ranges are the mechanical stops (degrees: hips 90° = leg vertical, knees 180° = straight;
shared/reference/runbot-robot.md); the UBC swings between its two ends and its RC servo takes
the nominal pulse widths at them (the paper's robot: 19.0°–157.4°).
"""

from __future__ import annotations

from types import MappingProxyType

JOINT_RANGE_DEG = MappingProxyType({
    "lhip": (54.0, 126.0), "rhip": (54.0, 126.0), "lknee": (90.0, 180.0), "rknee": (90.0, 180.0),
})
"""Mechanical stops of each joint, (low, high) in degrees."""

UBC_RANGE_DEG: tuple[float, float] = (19.0, 157.4)
"""The UBC's two ends, in degrees."""

UBC_PULSE_US: tuple[float, float] = (600.0, 2400.0)
"""The servo's nominal pulse widths at the UBC's two ends (µs)."""
