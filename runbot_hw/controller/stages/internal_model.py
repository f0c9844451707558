"""The forward internal model: a 12-3-1 network that predicts the next tick's accelerometer
neuron a_AS from the efference copy (8 motor-neuron outputs in [0, 1]) and the 4 joint angles
normalised to [−1, 1] (paper eq. 1, Fig. 3, Table 2).

Hidden neurons are tanh(s_h·x), the output is linear s_o·x, each with a bias neuron of constant
output 1. The steepness s per layer is kept because FANN, which the paper trained with, uses
0.5 by default while the paper's text implies 1 (runbot-robot.md §0.12).
"""

from __future__ import annotations

import dataclasses
import math
import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from firmware_io.robot import JOINT_RANGE_DEG
from runbot_hw.controller.stages.leg_controller import LegOutputs

MOTOR_INPUTS: tuple[str, ...] = (
    "em_lhip", "fm_lhip", "em_lknee", "fm_lknee", "em_rhip", "fm_rhip", "em_rknee", "fm_rknee",
)
ANGLE_INPUTS: tuple[str, ...] = ("lhip", "lknee", "rhip", "rknee")
ALL_INPUTS: tuple[str, ...] = MOTOR_INPUTS + ANGLE_INPUTS
DEFAULT_ANGLE_RANGE_DEG = JOINT_RANGE_DEG
"""The default normalisation range of each angle input: the joint's mechanical range."""
DELAY_MARK = "@"
"""``em_lhip@10``: the input ``em_lhip`` as it was 10 ticks ago (a time-delay network, the
forward model with memory; the plain name is the current tick)."""
MAX_DELAY = 250


def split_input(name: str) -> tuple[str, int]:
    """``"em_lhip@10"`` → ``("em_lhip", 10)``; ``"em_lhip"`` → ``("em_lhip", 0)``; a delay
    that is not a whole number in 1..MAX_DELAY gives −1."""
    base, mark, delay = name.partition(DELAY_MARK)
    if not mark:
        return base, 0
    return base, int(delay) if delay.isdigit() and 1 <= int(delay) <= MAX_DELAY else -1


def delays_problem(delays: tuple[int, ...]) -> str | None:
    """What is wrong with a list of delays (ticks), or None: each in 1..MAX_DELAY, distinct."""
    if all(1 <= d <= MAX_DELAY for d in delays) and len(set(delays)) == len(delays):
        return None
    return f"each delay a distinct whole number of ticks in 1..{MAX_DELAY}, got {list(delays)}"


def delayed_inputs(names: tuple[str, ...], delays: tuple[int, ...]) -> tuple[str, ...]:
    """The inputs ``names`` now, then each of them ``d`` ticks ago for each delay."""
    return (*names, *(f"{n}{DELAY_MARK}{d}" for d in delays for n in names))


@dataclass(frozen=True, slots=True)
class IMWeights:
    """Weights of the forward model.

    ``hidden[k]`` has one weight per input (in ``inputs`` order) then the input-bias weight;
    ``output`` has one weight per hidden neuron then the hidden-bias weight. ``inputs`` is any
    subset of :data:`ALL_INPUTS`, so motor-only and sensor-only models (Fig. 4) fit too.
    """

    name: str
    inputs: tuple[str, ...]
    hidden: tuple[tuple[float, ...], ...]
    output: tuple[float, ...]
    steepness_hidden: float = 1.0
    steepness_output: float = 1.0
    angle_range_deg: tuple[tuple[str, float, float], ...] = tuple(
        (k, lo, hi) for k, (lo, hi) in DEFAULT_ANGLE_RANGE_DEG.items()
    )

    def as_dict(self) -> dict[str, Any]:
        """The weights in the calibration/im/<name>.yaml layout."""
        return {
            "name": self.name,
            "inputs": list(self.inputs),
            "steepness_hidden": self.steepness_hidden,
            "steepness_output": self.steepness_output,
            "angle_range_deg": {k: [lo, hi] for k, lo, hi in self.angle_range_deg},
            "hidden": [list(row) for row in self.hidden],
            "output": list(self.output),
        }

    def shape_problems(self) -> list[str]:
        """What is wrong with the shapes, naming the part."""
        problems = []
        unknown = [name for name in self.inputs if split_input(name)[0] not in ALL_INPUTS]
        if unknown:
            problems.append(f"inputs: unknown names {unknown}; known: {', '.join(ALL_INPUTS)}"
                            f", each optionally {DELAY_MARK}D, D ticks ago")
        bad = [name for name in self.inputs if split_input(name)[1] < 0]
        if bad:
            problems.append(f"inputs: {bad}: a delay is a whole number of ticks, "
                            f"1..{MAX_DELAY}")
        if len(set(self.inputs)) != len(self.inputs):
            problems.append("inputs: names repeat")
        if not self.hidden:
            problems.append("hidden: needs at least one hidden neuron")
        for k, row in enumerate(self.hidden):
            if len(row) != len(self.inputs) + 1:
                problems.append(
                    f"hidden[{k}]: expected {len(self.inputs) + 1} weights "
                    f"({len(self.inputs)} inputs + bias), got {len(row)}"
                )
        if len(self.output) != len(self.hidden) + 1:
            problems.append(
                f"output: expected {len(self.hidden) + 1} weights "
                f"({len(self.hidden)} hidden + bias), got {len(self.output)}"
            )
        return problems


def normalise_angle(angle_deg: float, lo: float, hi: float) -> float:
    """Linear map of [lo, hi] degrees to [−1, 1], clipped."""
    x = 2.0 * (angle_deg - lo) / (hi - lo) - 1.0
    return -1.0 if x < -1.0 else 1.0 if x > 1.0 else x


CANDIDATES = 12
"""Values per tick the builder chooses from: u_EM per joint (0–3), u_FM (4–7), angles (8–11)."""


class InputBuilder:
    """Turns leg outputs and joint angles into the model's input vector, in the weights'
    order. Built once per weights file so the tick does no name look-ups.

    A model with delayed inputs (``name@D``) needs the past: :meth:`with_history` takes and
    returns the last :attr:`max_delay` ticks' values, newest first, as one flat tuple (the
    pipeline carries it in its state). Before there is a past, the first tick's values stand
    in for it."""

    def __init__(self, weights: IMWeights) -> None:
        ranges = {k: (lo, hi) for k, lo, hi in weights.angle_range_deg}
        self._ranges = tuple(ranges.get(name, DEFAULT_ANGLE_RANGE_DEG[name])
                             for name in ANGLE_INPUTS)
        order = []
        for name in weights.inputs:
            base, delay = split_input(name)
            if base in MOTOR_INPUTS:
                i = MOTOR_INPUTS.index(base)
                slot = (0 if i % 2 == 0 else 4) + i // 2
            else:
                slot = 8 + ANGLE_INPUTS.index(base)
            order.append(delay * CANDIDATES + slot)
        self.max_delay = max(order) // CANDIDATES
        pick = operator.itemgetter(*order)
        self._pick: Callable[[tuple[float, ...]], tuple[float, ...]] = (
            pick if len(order) > 1 else lambda values: (pick(values),))

    def candidates(self, leg: LegOutputs, angles_deg: tuple[float, ...]) -> tuple[float, ...]:
        (lo0, hi0), (lo1, hi1), (lo2, hi2), (lo3, hi3) = self._ranges
        return (
            *leg.u_em, *leg.u_fm,
            normalise_angle(angles_deg[0], lo0, hi0), normalise_angle(angles_deg[1], lo1, hi1),
            normalise_angle(angles_deg[2], lo2, hi2), normalise_angle(angles_deg[3], lo3, hi3),
        )

    def __call__(self, leg: LegOutputs, angles_deg: tuple[float, ...]) -> tuple[float, ...]:
        """The inputs of a model without delays."""
        return self._pick(self.candidates(leg, angles_deg))

    def with_history(self, leg: LegOutputs, angles_deg: tuple[float, ...],
                     history: tuple[float, ...]) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The inputs, and the history for the next tick."""
        now = self.candidates(leg, angles_deg)
        if not history:
            history = now * self.max_delay
        values = now + history
        return self._pick(values), values[:CANDIDATES * self.max_delay]


def forward(weights: IMWeights, x: tuple[float, ...]) -> float:
    """Eq. (1) through the network: a_IM = s_o·(Σ_k v_k·tanh(s_h·(Σ_j W_kj·x_j + b_k)) + c)."""
    sh = weights.steepness_hidden
    total = weights.output[-1]
    for row, v in zip(weights.hidden, weights.output):
        s = row[-1]
        for w, xi in zip(row, x):
            s += w * xi
        total += v * math.tanh(sh * s)
    return weights.steepness_output * total


LEARNING_METHODS = ("backprop", "ekf")


@dataclass(frozen=True)
class IMLearning:
    """Online learning of the IM from its own prediction error (``--learn-im``).

    ``RATE_RANGE`` bounds the rate wherever it is set (config, command line, control socket).

    One pattern per tick: last tick's inputs and this tick's a_AS. ``method``:

    - ``backprop``: incremental backpropagation at ``rate``, as the paper trained offline;
    - ``ekf``: the extended Kalman filter over all the weights (Puskorius & Feldkamp's
      "global EKF" training): the weights are the state, the network the measurement, the
      covariance starts at ``p0``·I, ``r`` is the measurement noise (a_AS's unexplained
      variance) and ``q``·I the process noise that keeps it adapting. Each step is a
      Gauss-Newton step, so it learns from random weights in tens of seconds what
      backpropagation needs many epochs for (docs/experiments.md, the online IM).

    Gated so that it cannot learn the slope away: on a slope the error is what the body
    controller needs, so the model learns only while the UBC sits at its zero
    (|N_UBC − 1| ≤ ``gate_n``), which on a slope it soon leaves.
    """

    RATE_RANGE: ClassVar[tuple[float, float]] = (1e-9, 10.0)
    rate: float = 0.02
    gate_n: float | None = 0.05
    """None: learn on every tick (the ungated rule, to show what goes wrong)."""
    method: str = "backprop"
    p0: float = 1.0
    r: float = 0.02
    q: float = 1e-6

    def as_dict(self) -> dict[str, Any]:
        """The layout of a config's ``im_learning:`` section (config.parse_im_learning)."""
        return {"enabled": True, "method": self.method, "rate": self.rate,
                "gate_n": self.gate_n, "p0": self.p0, "r": self.r, "q": self.q}


class IMState(NamedTuple):
    """The prediction made last tick for this one (None before the first tick); while
    learning, also the inputs it was made from, the weights learned so far and, for the EKF,
    their covariance (a new array each step: the state is never changed in place)."""

    prediction: float | None = None
    x: tuple[float, ...] | None = None
    weights: IMWeights | None = None
    cov: np.ndarray | None = None


def learn_step(weights: IMWeights, x: tuple[float, ...], target: float,
               rate: float) -> IMWeights:
    """One step of backpropagation on the squared error of ``forward(weights, x)``."""
    sh, so = weights.steepness_hidden, weights.steepness_output
    hs = []
    for row in weights.hidden:
        s = row[-1]
        for w, xi in zip(row, x):
            s += w * xi
        hs.append(math.tanh(sh * s))
    out = weights.output[-1]
    for v, h in zip(weights.output, hs):
        out += v * h
    err = (so * out - target) * so
    hidden = []
    for row, v, h in zip(weights.hidden, weights.output, hs):
        d = err * v * (1.0 - h * h) * sh  # with the output weight before its own step
        hidden.append((*(w - rate * d * xi for w, xi in zip(row, x)), row[-1] - rate * d))
    output = (*(v - rate * err * h for v, h in zip(weights.output, hs)),
              weights.output[-1] - rate * err)
    return dataclasses.replace(weights, hidden=tuple(hidden), output=output)


def ekf_step(weights: IMWeights, cov: np.ndarray, x: tuple[float, ...], target: float,
             learning: IMLearning) -> tuple[IMWeights, np.ndarray]:
    """One extended-Kalman-filter step on all the weights toward ``target``.

    The weights are ordered hidden rows (inputs, then bias) then the output layer; H is the
    output's gradient with respect to them, K = P·H / (H·P·H + r), w += K·(target − y),
    P −= K·(P·H)ᵀ, P += q·I."""
    sh, so = weights.steepness_hidden, weights.steepness_output
    w1 = np.array(weights.hidden)
    w2 = np.array(weights.output)
    xb = np.array((*x, 1.0))
    h = np.tanh(sh * (w1 @ xb))
    y = so * (w2[:-1] @ h + w2[-1])
    grad_hidden = (so * sh) * (w2[:-1] * (1.0 - h * h))
    jac = np.concatenate((np.outer(grad_hidden, xb).ravel(), so * h, (so,)))
    ph = cov @ jac
    gain = ph / (jac @ ph + learning.r)
    step = gain * (target - y)
    n1 = w1.size
    new_w1 = w1 + step[:n1].reshape(w1.shape)
    new_w2 = w2 + step[n1:]
    new_cov = cov - np.outer(gain, ph)
    new_cov.flat[::len(new_cov) + 1] += learning.q
    learned = dataclasses.replace(weights, hidden=tuple(map(tuple, new_w1.tolist())),
                                  output=tuple(new_w2.tolist()))
    return learned, new_cov


def initial_cov(weights: IMWeights, learning: IMLearning) -> np.ndarray:
    """The EKF's starting covariance: p0·I over all the weights."""
    n = sum(len(row) for row in weights.hidden) + len(weights.output)
    return np.eye(n) * learning.p0


def internal_model(
    x: tuple[float, ...], a_as: float, state: IMState, weights: IMWeights,
    learning: IMLearning | None = None, learn_now: bool = False,
) -> tuple[float, IMState]:
    """Return a_IM for this tick (last tick's prediction) and the state holding the new one.

    On the very first tick there is no prediction yet; a_IM is then a_AS, so the error is 0.
    With ``learning``, the weights carried in the state first learn from this tick's a_AS
    (when ``learn_now``), then predict the next; a step that would make the prediction
    non-finite is not taken.
    """
    a_im = a_as if state.prediction is None else state.prediction
    if learning is None:
        return a_im, IMState(forward(weights, x))
    w = state.weights or weights
    cov = state.cov
    if learning.method == "ekf" and cov is None:
        cov = initial_cov(w, learning)
    if learn_now and state.x is not None:
        new_cov = cov
        if cov is None:
            learned = learn_step(w, state.x, a_as, learning.rate)
        else:
            learned, new_cov = ekf_step(w, cov, state.x, a_as, learning)
        prediction = forward(learned, x)
        if math.isfinite(prediction):  # a rate too high diverges: keep the last good weights
            return a_im, IMState(prediction, x, learned, new_cov)
    return a_im, IMState(forward(w, x), x, w, cov)
