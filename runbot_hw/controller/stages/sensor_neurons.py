"""Sensor neurons: ground contact, AEA stretch receptors with their latch, hip and knee
extensor/flexor stretch receptors, and the accelerometer neuron of eq. (3).

Reference: docs/robot.md §2.2, §2.4 and §0.3.
"""

from __future__ import annotations

from typing import NamedTuple

from runbot_hw.controller.frames import SensorFrame
from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.controller.stages.neuron import sigmoid

AS_THETA = 4.0
AS_ALPHA = 2.0
AS_C = 6.0
AEA_LATCH_AT = 0.9
"""A swinging leg's AEA output latches to 1 once the plain sigmoid reaches this."""


def accelerometer_neuron(v_as: float) -> float:
    """Eq. (3): a_AS = 1 / (1 + exp(α·(θ − C·V_AS))), θ = 4, α = 2, C = 6."""
    return sigmoid(AS_ALPHA * (AS_C * v_as - AS_THETA))


class SensorState(NamedTuple):
    """The AEA latch per leg (left, right)."""

    aea_latched: tuple[bool, bool] = (False, False)


class SensorNeurons(NamedTuple):
    """Outputs in JOINTS order for ES/FS; (left, right) for contact and AEA."""

    es: tuple[float, float, float, float]
    fs: tuple[float, float, float, float]
    aea: tuple[float, float]
    contact: tuple[bool, bool]
    a_as: float


def _aea(hip_deg: float, stance: bool, latched: bool, gait: GaitProfile) -> tuple[float, bool]:
    plain = sigmoid(gait.aea_alpha * (hip_deg - gait.aea_deg))
    if stance:
        return plain, False
    if latched or plain >= AEA_LATCH_AT:
        return 1.0, True
    return plain, False


def sensor_neurons(
    frame: SensorFrame,
    stance: tuple[bool, bool],
    state: SensorState,
    gait: GaitProfile,
) -> tuple[SensorNeurons, SensorState]:
    """Compute the sensor neurons for one tick.

    ``stance`` is the leg network's ground-contact flip-flop of the previous tick: it decides
    whether each leg's AEA output is the plain sigmoid (stance) or latched (swing).
    """
    lhip, lknee, rhip, rknee = frame.angles_deg
    ha, ka = gait.hip_alpha, gait.knee_alpha
    es = (
        sigmoid(ha * (gait.max_hip - lhip)),
        sigmoid(ka * (gait.max_knee - lknee)),
        sigmoid(ha * (gait.max_hip - rhip)),
        sigmoid(ka * (gait.max_knee - rknee)),
    )
    fs = (
        sigmoid(ha * (lhip - gait.min_hip)),
        sigmoid(ka * (lknee - gait.min_knee)),
        sigmoid(ha * (rhip - gait.min_hip)),
        sigmoid(ka * (rknee - gait.min_knee)),
    )
    a_l, latch_l = _aea(lhip, stance[0], state.aea_latched[0], gait)
    a_r, latch_r = _aea(rhip, stance[1], state.aea_latched[1], gait)
    out = SensorNeurons(es, fs, (a_l, a_r), frame.contact, accelerometer_neuron(frame.accel_v))
    return out, SensorState((latch_l, latch_r))
