import math

import pytest

from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.controller.stages.leg_controller import LegState, flip_flop, leg_controller
from runbot_hw.controller.stages.neuron import LEAK_T, leaky
from runbot_hw.controller.stages.sensor_neurons import SensorNeurons

GAIT = GaitProfile()


def neurons(aea=(0.0, 0.0), contact=(True, False), es=(1.0,) * 4, fs=(1.0,) * 4):
    return SensorNeurons(es, fs, aea, contact, 0.0)


def test_leaky_integrator_step():
    # y' = e^-1·y + (1 − e^-1)·drive
    assert leaky(2.0, 10.0) == pytest.approx(math.exp(-1) * 2 + (1 - math.exp(-1)) * 10)
    y = 0.0
    for _ in range(40):
        y = leaky(y, 10.0)
    assert y == pytest.approx(10.0)
    assert pytest.approx(0.36787944) == LEAK_T


def test_flip_flop_needs_aea_straight_knee_and_contact():
    angles = (80.0, 175.0, 100.0, 172.0)  # right leg in front, knee straight
    ok = neurons(aea=(0.0, 0.95), contact=(True, True))
    assert flip_flop((True, False), ok, angles, GAIT) == (False, True)
    # AEA below 0.6: no switch
    assert flip_flop((True, False), neurons(aea=(0, 0.59), contact=(True, True)), angles, GAIT) \
        == (True, False)
    # knee at 170°, i.e. not straight: no switch
    bent = (80.0, 175.0, 100.0, 170.0)
    assert flip_flop((True, False), ok, bent, GAIT) == (True, False)
    # no contact on the swing foot: no switch
    assert flip_flop((True, False), neurons(aea=(0, 0.95), contact=(True, False)), angles,
                     GAIT) == (True, False)
    # a stance leg meeting the conditions changes nothing
    assert flip_flop((False, True), ok, angles, GAIT) == (False, True)


def test_swing_hip_extensor_and_stance_hip_flexor_fire():
    # left stance (G_L = 1): left hip FI and right hip EI are driven; run to steady state
    state = LegState()
    for _ in range(50):
        out, state = leg_controller(neurons(), (90.0, 175.0, 90.0, 150.0), state, GAIT)
    # interneuron steady state y = 10 → u = σ(5) = 0.9933
    assert out.u_fi[0] == pytest.approx(1 / (1 + math.exp(-5)), abs=1e-6)
    assert out.u_ei[2] == pytest.approx(1 / (1 + math.exp(-5)), abs=1e-6)
    # right hip EM: drive 10·1 + 0.1·u_EI − 10·u_FI(≈σ(−5)) → u ≈ 0.9934; FM ≈ 0.0067
    u_ei, u_fi = 1 / (1 + math.exp(-5)), 1 / (1 + math.exp(5))
    em = 1 / (1 + math.exp(-(10 + 0.1 * u_ei - 10 * u_fi - 5)))
    fm = 1 / (1 + math.exp(-(10 + 0.1 * u_fi - 10 * u_ei - 5)))
    assert out.u_em[2] == pytest.approx(em, abs=1e-6)
    assert out.u_fm[2] == pytest.approx(fm, abs=1e-6)
    # push-pull: V = G·(u_EM − u_FM); right hip forward, left hip backward
    assert out.motor_v[2] == pytest.approx(2.2 * (em - fm), abs=1e-5)
    assert out.motor_v[0] == pytest.approx(-2.2 * (em - fm), abs=1e-5)
    # the swing (right) knee flexes before the AEA, the stance knee extends
    assert out.motor_v[3] < -1.5 and out.motor_v[1] > 1.5


def test_aea_makes_the_swing_knee_extend():
    state = LegState()
    for _ in range(50):
        out, state = leg_controller(neurons(aea=(0.0, 1.0)), (90.0, 175.0, 100.0, 130.0),
                                    state, GAIT)
    assert out.motor_v[3] > 1.7  # G_knee·(σ(≈5) − σ(≈−5))


def test_motor_volts_stay_within_the_gain():
    state = LegState()
    for i in range(200):
        n = neurons(aea=(i % 2, 1 - i % 2), contact=(i % 3 == 0, i % 3 == 1))
        out, state = leg_controller(n, (90.0, 172.0, 90.0, 172.0), state, GAIT)
        assert abs(out.motor_v[0]) <= GAIT.gain_hip and abs(out.motor_v[1]) <= GAIT.gain_knee
