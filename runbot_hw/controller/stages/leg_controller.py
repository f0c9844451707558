"""The reflexive leg network: ground-contact flip-flop, leaky-integrator interneurons and motor
neurons, push-pull to four motor voltages.

Wiring and weights: docs/robot.md §2.2–2.4 (Widenka's cnnet.cpp). Per
joint, "extensor" increases the joint angle (hip forward, knee straight). Everything is in
JOINTS order (lhip, lknee, rhip, rknee).
"""

from __future__ import annotations

from typing import NamedTuple

from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.controller.stages.neuron import LEAK_T, THETA, sigmoid
from runbot_hw.controller.stages.sensor_neurons import SensorNeurons

W_STRETCH = 10.0  # ES → EM, FS → FM
W_SELF = 0.1  # EI → EM, FI → FM
W_CROSS = -10.0  # EI → FM, FI → EM
W_CONTACT = 10.0  # G → interneurons
W_AEA_EXT = 10.0  # A → knee EI
W_AEA_FLEX = -20.0  # A → knee FI

Quad = tuple[float, float, float, float]
_ZERO: Quad = (0.0, 0.0, 0.0, 0.0)
LEAK_1 = 1.0 - LEAK_T


class LegState(NamedTuple):
    """Membrane potentials per joint and the flip-flop (left stance, right stance)."""

    y_ei: Quad = _ZERO
    y_fi: Quad = _ZERO
    y_em: Quad = _ZERO
    y_fm: Quad = _ZERO
    stance: tuple[bool, bool] = (True, False)


class LegOutputs(NamedTuple):
    """Motor-neuron outputs (the efference copy), interneuron outputs, motor volts."""

    u_em: Quad
    u_fm: Quad
    u_ei: Quad
    u_fi: Quad
    motor_v: Quad
    stance: tuple[bool, bool]


def flip_flop(
    stance: tuple[bool, bool], sensors: SensorNeurons, angles_deg: Quad, gait: GaitProfile
) -> tuple[bool, bool]:
    """The ground-contact flip-flop (§2.4 item 1).

    The swing leg becomes the stance leg only if it has swung past the AEA (output ≥ 0.6),
    its knee is straight (≥ 171°) and its foot reports contact; the other leg then swings.
    """
    swing = 1 if stance[0] else 0
    knee = angles_deg[1 if swing == 0 else 3]
    if (
        sensors.aea[swing] >= gait.touchdown_aea
        and knee >= gait.touchdown_knee_deg
        and sensors.contact[swing]
    ):
        return (swing == 0, swing == 1)
    return stance


def _interneuron_drives(g: tuple[bool, bool], aea: tuple[float, float]) -> tuple[Quad, Quad]:
    gl = W_CONTACT if g[0] else 0.0
    gr = W_CONTACT if g[1] else 0.0
    al, ar = aea
    ei = (gr, gl + W_AEA_EXT * al, gl, gr + W_AEA_EXT * ar)
    fi = (gl, gr + W_AEA_FLEX * al, gr, gl + W_AEA_FLEX * ar)
    return ei, fi


def leg_controller(
    sensors: SensorNeurons, angles_deg: Quad, state: LegState, gait: GaitProfile
) -> tuple[LegOutputs, LegState]:
    """One tick of the leg network. Interneurons update first; motor neurons use their new
    outputs in the same tick."""
    stance = flip_flop(state.stance, sensors, angles_deg, gait)
    drive_ei, drive_fi = _interneuron_drives(stance, sensors.aea)
    t, t1, es, fs = LEAK_T, LEAK_1, sensors.es, sensors.fs
    y_ei0, y_fi0, y_em0, y_fm0 = state.y_ei, state.y_fi, state.y_em, state.y_fm
    y_ei, y_fi, u_ei, u_fi = [], [], [], []
    y_em, y_fm, u_em, u_fm = [], [], [], []
    for j in (0, 1, 2, 3):  # each neuron: y ← T·y + (1 − T)·drive, u = σ(y − Θ)
        ye = t * y_ei0[j] + t1 * drive_ei[j]
        yf = t * y_fi0[j] + t1 * drive_fi[j]
        ue, uf = sigmoid(ye - THETA), sigmoid(yf - THETA)
        y_ei.append(ye)
        y_fi.append(yf)
        u_ei.append(ue)
        u_fi.append(uf)
        ye = t * y_em0[j] + t1 * (W_STRETCH * es[j] + W_SELF * ue + W_CROSS * uf)
        yf = t * y_fm0[j] + t1 * (W_STRETCH * fs[j] + W_SELF * uf + W_CROSS * ue)
        y_em.append(ye)
        y_fm.append(yf)
        u_em.append(sigmoid(ye - THETA))
        u_fm.append(sigmoid(yf - THETA))
    gh, gk = gait.gain_hip, gait.gain_knee
    motor_v = (
        gh * (u_em[0] - u_fm[0]),
        gk * (u_em[1] - u_fm[1]),
        gh * (u_em[2] - u_fm[2]),
        gk * (u_em[3] - u_fm[3]),
    )
    out = LegOutputs(tuple(u_em), tuple(u_fm), tuple(u_ei), tuple(u_fi), motor_v, stance)  # type: ignore[arg-type]
    new = LegState(tuple(y_ei), tuple(y_fi), tuple(y_em), tuple(y_fm), stance)  # type: ignore[arg-type]
    return out, new
