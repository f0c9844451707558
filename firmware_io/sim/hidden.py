"""The simulated robot's hidden electrical side: what the board sees instead of angles.

Like a real RunBot, each simulated robot has its own pot offsets and gains (the right-side
servos are mounted mirrored, so their pots and motors run the other way), foot-switch levels,
accelerometer zero, UBC servo pulse mapping and motor strength spread. ``HiddenRobot.draw(n)``
gives robot number n; robot 0 is the default robot whose calibration ships as
``calibration/sim.yaml`` (see :func:`calibration_data`). ``HiddenRobot.from_calibration`` is
the inverse: the robot a calibration describes exactly, so that a simulator can be wired as any
robot's calibration says (a real one's too).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_io.errors import BoardConfigError
from firmware_io.robot import (
    JOINT_RANGE_DEG,
    UBC_PULSE_US,
    UBC_RANGE_DEG,
    V_AS_AT_REST,
    V_AS_PER_MS2,
)

JOINTS = ("lhip", "lknee", "rhip", "rknee")
MID_DEG = {"lhip": 90.0, "rhip": 90.0, "lknee": 135.0, "rknee": 135.0}
POT_V_PER_DEG = 0.02
ACCEL_ZERO_V = 1.65
ACCEL_V_PER_MS2 = 0.0306
"""300 mV/g, an ADXL335-class analog MEMS accelerometer at 3.3 V."""
FOOT_CONTACT_V = 0.1
FOOT_OPEN_V = 3.3
UBC_MIN_DEG, UBC_MAX_DEG = UBC_RANGE_DEG
UBC_PULSE_AT_MIN_US, UBC_PULSE_AT_MAX_US = UBC_PULSE_US
AD_RANGE_V = 4.096
AD_LSB_V = 2 * AD_RANGE_V / 4096
"""12-bit bipolar ±4.096 V, the USB-DUX D's widest input range."""


@dataclass(frozen=True)
class HiddenRobot:
    """Volts per degree and volts at mid-range per joint, and the other hidden levels."""

    pot_gain_v_per_deg: dict[str, float]
    pot_mid_v: dict[str, float]
    motor_sign: dict[str, int]
    motor_strength: dict[str, float]
    foot_contact_v: tuple[float, float]
    foot_open_v: tuple[float, float]
    accel_zero_v: float
    accel_v_per_ms2: float
    ubc_pulse_at_min_us: float
    ubc_pulse_at_max_us: float

    @classmethod
    def draw(cls, robot: int) -> HiddenRobot:
        rng = np.random.default_rng([robot, 0x52756E])
        mirror = {"lhip": 1, "lknee": 1, "rhip": -1, "rknee": -1}
        return cls(
            pot_gain_v_per_deg={
                j: mirror[j] * POT_V_PER_DEG * float(rng.uniform(0.92, 1.08)) for j in JOINTS
            },
            pot_mid_v={j: float(rng.uniform(-0.3, 0.3)) for j in JOINTS},
            motor_sign=dict(mirror),
            motor_strength={j: float(rng.uniform(0.97, 1.03)) for j in JOINTS},
            foot_contact_v=tuple(float(v) for v in FOOT_CONTACT_V + rng.uniform(0, 0.1, 2)),  # type: ignore[arg-type]
            foot_open_v=tuple(float(v) for v in FOOT_OPEN_V - rng.uniform(0, 0.3, 2)),  # type: ignore[arg-type]
            accel_zero_v=ACCEL_ZERO_V + float(rng.uniform(-0.05, 0.05)),
            accel_v_per_ms2=ACCEL_V_PER_MS2 * float(rng.uniform(0.95, 1.05)),
            ubc_pulse_at_min_us=UBC_PULSE_AT_MIN_US + float(rng.uniform(-40, 40)),
            ubc_pulse_at_max_us=UBC_PULSE_AT_MAX_US + float(rng.uniform(-40, 40)),
        )

    @classmethod
    def from_calibration(cls, data: Mapping[str, Any],
                         v_as_per_ms2: float = V_AS_PER_MS2,
                         v_as_at_rest: float = V_AS_AT_REST) -> HiddenRobot:
        """The robot that ``data`` (a checked calibration in the calibration/<robot>.yaml
        layout) describes exactly: :func:`calibration_data` of it gives ``data``'s values back.
        What a calibration does not hold is nominal: motors of strength 1, foot switches
        ``FOOT_SWING_V`` either side of their threshold."""
        joints, motors, ubc = data["joints"], data["motors"], data["ubc"]
        gains = {j: 1.0 / float(joints[j]["gain_deg_per_v"]) for j in JOINTS}
        levels = [_switch_levels(data["feet"][side], side) for side in ("lfoot", "rfoot")]
        scale = float(data["accel"]["scale"])
        lo_deg, hi_deg = float(ubc["min_deg"]), float(ubc["max_deg"])
        lo_us, hi_us = float(ubc["pulse_us_at_min"]), float(ubc["pulse_us_at_max"])
        per_deg = (hi_us - lo_us) / (hi_deg - lo_deg)
        return cls(
            pot_gain_v_per_deg=gains,
            pot_mid_v={j: (MID_DEG[j] - float(joints[j]["offset_deg"])) * gains[j]
                       for j in JOINTS},
            motor_sign={j: int(motors[j]["sign"]) for j in JOINTS},
            motor_strength=dict.fromkeys(JOINTS, 1.0),
            foot_contact_v=(levels[0][0], levels[1][0]),
            foot_open_v=(levels[0][1], levels[1][1]),
            accel_zero_v=float(data["accel"]["zero_v"]) + v_as_at_rest / scale,
            accel_v_per_ms2=v_as_per_ms2 / scale,
            ubc_pulse_at_min_us=lo_us + per_deg * (UBC_MIN_DEG - lo_deg),
            ubc_pulse_at_max_us=lo_us + per_deg * (UBC_MAX_DEG - lo_deg),
        )

    def pot_v(self, joint: str, angle_deg: float) -> float:
        return self.pot_mid_v[joint] + self.pot_gain_v_per_deg[joint] * (angle_deg - MID_DEG[joint])

    def ubc_target_deg(self, pulse_us: float) -> float:
        lo, hi = self.ubc_pulse_at_min_us, self.ubc_pulse_at_max_us
        frac = (pulse_us - lo) / (hi - lo)
        return UBC_MIN_DEG + (UBC_MAX_DEG - UBC_MIN_DEG) * min(1.0, max(0.0, frac))


FOOT_SWING_V = 1.5
"""How far a foot switch built from a calibration reads from its threshold, closed and open."""


def _switch_levels(foot: Mapping[str, Any], side: str) -> tuple[float, float]:
    """(closed, open) volts of a foot switch whose calibration is ``foot``, each
    :data:`FOOT_SWING_V` from the threshold on its side and inside the converter's range."""
    threshold = float(foot["threshold_v"])
    below = bool(foot.get("contact_below", True))
    limit = AD_RANGE_V - 2 * AD_LSB_V
    swing = min(FOOT_SWING_V, limit - abs(threshold))
    if swing < 0.05:
        raise BoardConfigError(f"calibration {side}.threshold_v {threshold:g} V leaves no room "
                               f"for a switch level inside ±{AD_RANGE_V:g} V")
    return (threshold - swing, threshold + swing) if below else (threshold + swing,
                                                                 threshold - swing)


def calibration_data(robot: HiddenRobot, name: str = "sim",
                     v_as_per_ms2: float = V_AS_PER_MS2,
                     v_as_at_rest: float = V_AS_AT_REST) -> dict[str, object]:
    """The exact calibration of a hidden robot, in the calibration/<robot>.yaml layout;
    ``v_as_per_ms2`` and ``v_as_at_rest`` are the accelerometer chain's scale and offset into
    eq. (3) (the fit moves them)."""
    joints = {}
    for j in JOINTS:
        gain = 1.0 / robot.pot_gain_v_per_deg[j]
        lo, hi = JOINT_RANGE_DEG[j]
        joints[j] = {
            "offset_deg": round(MID_DEG[j] - gain * robot.pot_mid_v[j], 6),
            "gain_deg_per_v": round(gain, 6),
            "min_deg": lo,
            "max_deg": hi,
        }
    feet = {
        side: {"threshold_v": round(float(robot.foot_contact_v[i] + robot.foot_open_v[i]) / 2, 4),
               "contact_below": bool(robot.foot_contact_v[i] < robot.foot_open_v[i])}
        for i, side in enumerate(("lfoot", "rfoot"))
    }
    scale = v_as_per_ms2 / robot.accel_v_per_ms2
    return {
        "version": 1,
        "robot": name,
        "board": "sim",
        "joints": joints,
        "feet": feet,
        "accel": {"zero_v": round(robot.accel_zero_v - v_as_at_rest / scale, 6),
                  "scale": round(scale, 6)},
        "motors": {j: {"sign": robot.motor_sign[j], "limit_v": 4.0} for j in JOINTS},
        "ubc": {"min_deg": UBC_MIN_DEG, "max_deg": UBC_MAX_DEG,
                "pulse_us_at_min": round(robot.ubc_pulse_at_min_us, 3),
                "pulse_us_at_max": round(robot.ubc_pulse_at_max_us, 3)},
    }
