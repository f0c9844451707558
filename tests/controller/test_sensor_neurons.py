import math

import pytest

from runbot_hw.controller.frames import SensorFrame
from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.controller.stages.sensor_neurons import (
    SensorState,
    accelerometer_neuron,
    sensor_neurons,
)

GAIT = GaitProfile()


def test_eq3_values():
    # a = 1/(1 + exp(2·(4 − 6V)))
    assert accelerometer_neuron(4.0 / 6.0) == pytest.approx(0.5)
    assert accelerometer_neuron(0.0) == pytest.approx(1 / (1 + math.exp(8.0)))
    assert accelerometer_neuron(1.0) == pytest.approx(1 / (1 + math.exp(-4.0)))


def frame(lhip=90.0, lknee=175.0, rhip=90.0, rknee=175.0, contact=(True, False), v=0.5):
    return SensorFrame(0, (lhip, lknee, rhip, rknee), contact, v)


def test_stretch_receptors_switch_at_their_thresholds():
    out, _ = sensor_neurons(frame(lhip=100.0, lknee=115.0), (True, False), SensorState(), GAIT)
    assert out.es[0] == pytest.approx(0.5)  # hip at max_hip = θ_ES
    assert out.fs[1] == pytest.approx(0.5)  # knee at min_knee = θ_FS
    # 1° past the hip threshold with α = 4: 1/(1 + e^4)
    out, _ = sensor_neurons(frame(lhip=101.0), (True, False), SensorState(), GAIT)
    assert out.es[0] == pytest.approx(1 / (1 + math.exp(4.0)))
    assert out.fs[0] == pytest.approx(1 / (1 + math.exp(-4.0 * 23.0)))


def test_aea_latches_during_swing_and_not_in_stance():
    theta = GAIT.aea_deg  # 100 − 0.03·22 = 99.34
    assert theta == pytest.approx(99.34)
    # right leg swings: past θ_A + 1° the plain output is 1/(1+e^-4) ≈ 0.982 ≥ 0.9 → latched
    out, state = sensor_neurons(frame(rhip=theta + 1), (True, False), SensorState(), GAIT)
    assert out.aea[1] == 1.0 and state.aea_latched == (False, True)
    # still swinging, the hip drifts back below θ_A: stays latched at 1
    out, state = sensor_neurons(frame(rhip=theta - 5), (True, False), state, GAIT)
    assert out.aea[1] == 1.0 and state.aea_latched[1]
    # the right leg is now in stance: plain sigmoid, latch cleared
    out, state = sensor_neurons(frame(rhip=theta - 5), (False, True), state, GAIT)
    assert out.aea[1] == pytest.approx(1 / (1 + math.exp(20.0)))
    assert not state.aea_latched[1]


def test_aea_below_latch_level_is_plain_in_swing():
    out, state = sensor_neurons(frame(rhip=GAIT.aea_deg), (True, False), SensorState(), GAIT)
    assert out.aea[1] == pytest.approx(0.5)
    assert not state.aea_latched[1]
