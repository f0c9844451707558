"""RunBot's mechanical facts, in one place for the mock, the simulator and the controller.

Joint ranges are the mechanical stops (degrees: hips 90° = leg vertical, knees 180° = straight;
docs/robot.md); the UBC swings between its two ends and its RC servo takes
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

V_AS_AT_REST = 0.25
"""The accelerometer chain's target: V_AS (the input of eq. 3) reads this at rest, level."""
V_AS_PER_MS2 = 0.1
"""… and changes by this many volts per m/s² of forward specific force. The walking trunk
leans back (≈ 17° on the simulated robot), so the level walk's mean sits near 0.53 V, inside
eq. (3)'s graded window (0.28–1.05 V, docs/robot.md); fitted to the paper's figures
(docs/experiments.md): the real robot's chain is not published."""
