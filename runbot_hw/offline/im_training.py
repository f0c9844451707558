"""Training the forward internal model from level-floor logs, as the paper did (§3.1):

drop the transient, shuffle, start from weights in [0.01, 0.05], target = the accelerometer
neuron of the next tick, backpropagation with the weights updated after every pattern, about
2000 epochs, repeated from new seeds keeping the best. ``method="batch"`` trains the same
network with iRPROP− on whole epochs (FANN's default algorithm), vectorised, for speed.

Inputs are taken from the logged motor neurons and joint angles, not from the logged IM
inputs, so any input set can be trained from any log: ``both`` (8 efference copies + 4 angles),
``motor`` or ``sensors`` (Fig. 4).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from runbot_hw.controller.stages.internal_model import (
    ALL_INPUTS,
    ANGLE_INPUTS,
    DEFAULT_ANGLE_RANGE_DEG,
    MOTOR_INPUTS,
    IMWeights,
    delayed_inputs,
    delays_problem,
    split_input,
)
from runbot_hw.errors import ConfigError, LogError
from runbot_hw.recording.reader import MAX_RECORD_BYTES, logged_rate_hz, read_log
from runbot_hw.recording.schemas import TICK_TOPIC, TRUTH_TOPIC, tick_struct

INPUT_SETS: dict[str, tuple[str, ...]] = {
    "both": ALL_INPUTS, "motor": MOTOR_INPUTS, "sensors": ANGLE_INPUTS,
}
N_ZERO = 1.0


@dataclass
class Dataset:
    """Patterns x(t) → a_AS(t+1), kept per log so held-out logs stay whole."""

    x: np.ndarray
    y: np.ndarray
    groups: np.ndarray
    names: tuple[str, ...] = ALL_INPUTS
    rate_hz: float = 250.0
    """The tick rate of the logs the patterns come from."""

    def columns(self, names: Sequence[str]) -> np.ndarray:
        """The named inputs; ``name@D`` is the input D patterns earlier in the same log, the
        log's first pattern standing in before there is one (as the pipeline does)."""
        out = np.empty((len(self.y), len(names)))
        starts = np.flatnonzero(np.r_[True, self.groups[1:] != self.groups[:-1]])
        first = np.repeat(starts, np.diff(np.r_[starts, len(self.y)]))
        rows = np.arange(len(self.y))
        for k, name in enumerate(names):
            base, delay = split_input(name)
            source = np.maximum(rows - delay, first)
            out[:, k] = self.x[source, self.names.index(base)]
        return out


_TrainTick: Any = tick_struct("TrainTick", {
    "tick": True, "leg": {"u_em": True, "u_fm": True}, "sensors": {"angles_deg": True},
    "n_ubc": True, "a_as": True,
})
"""The fields of a tick message training reads (the rest is skipped, not decoded)."""


_decode_tick = msgspec.json.Decoder(_TrainTick).decode


def _row(tick: _TrainTick) -> list[float]:
    leg, angles = tick.leg, tick.sensors.angles_deg
    row = []
    for name in MOTOR_INPUTS:
        kind, joint = name.split("_")
        row.append(float((leg.u_em if kind == "em" else leg.u_fm)[joint]))  # type: ignore[arg-type]
    for joint in ANGLE_INPUTS:
        lo, hi = DEFAULT_ANGLE_RANGE_DEG[joint]
        row.append(min(1.0, max(-1.0, 2.0 * (float(angles[joint]) - lo) / (hi - lo) - 1.0)))  # type: ignore[arg-type]
    return row


def load_dataset(logs: Sequence[Path], skip_s: float = 2.0,
                 limit: int = MAX_RECORD_BYTES) -> Dataset:
    """Patterns from level-floor logs with the UBC held at its zero position (N_UBC = 1).

    The tick rate is each log's own (its metadata); logs of different rates are refused,
    since a pattern's target is the next tick and ``skip_s`` counts ticks at that rate."""
    xs, ys, groups = [], [], []
    rate: tuple[float, Path] | None = None
    for i, path in enumerate(logs):
        log = read_log(path, {TICK_TOPIC, TRUTH_TOPIC}, {TICK_TOPIC: _decode_tick}, strict=True,
                       limit=limit)
        here = logged_rate_hz(log.metadata, path)
        if rate is not None and here != rate[0]:
            raise ConfigError(f"{path}: recorded at {here:g} Hz, {rate[1]} at {rate[0]:g} Hz; "
                              "train on logs of one rate")
        rate = rate or (here, path)
        rows, target = _patterns(path, log, round(skip_s * here))
        if not rows:
            raise LogError(f"{path}: nothing left after dropping the first {skip_s} s")
        xs.append(np.array(rows))
        ys.append(np.array(target))
        groups.append(np.full(len(rows), i))
    assert rate is not None, "no logs"
    return Dataset(np.vstack(xs), np.concatenate(ys), np.concatenate(groups),
                   rate_hz=rate[0])


def _patterns(path: Path, log: Any, start: int) -> tuple[list[list[float]], list[float]]:
    """One log's inputs and next-tick targets from tick ``start`` up to a fall."""
    ticks: list[_TrainTick] = log.topic(TICK_TOPIC)
    if len(ticks) < 10:
        raise LogError(f"{path}: only {len(ticks)} tick messages; nothing to train on")
    moving = next((t.tick for t in ticks if t.n_ubc != N_ZERO), None)
    if moving is not None:
        raise ConfigError(
            f"{path}: the UBC moved (N_UBC != 1 from tick {moving}); the model is trained "
            "on walks with the UBC fixed at its zero position (w = 0)"
        )
    end = len(ticks)
    fallen = next((j for j, t in enumerate(log.topic(TRUTH_TOPIC))
                   if isinstance(t, dict) and t.get("fallen")), None)
    if fallen is not None:
        end = min(end, fallen)
    rows = [_row(t) for t in ticks[start:end - 1]]
    target = [float(t.a_as) for t in ticks[start + 1:end]]  # type: ignore[arg-type]
    return rows, target


@dataclass
class Network:
    """12-3-1 (or n-h-1) weights as arrays; the last column/entry is the bias weight."""

    w1: np.ndarray
    w2: np.ndarray
    steepness_hidden: float = 1.0
    steepness_output: float = 1.0

    @classmethod
    def initial(cls, n_in: int, n_hidden: int, rng: np.random.Generator) -> Network:
        """Weights uniform in [0.01, 0.05] as in the paper."""
        return cls(rng.uniform(0.01, 0.05, (n_hidden, n_in + 1)),
                   rng.uniform(0.01, 0.05, n_hidden + 1))

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xb = with_bias(x)
        h = np.tanh(self.steepness_hidden * (xb @ self.w1.T))
        hb = np.hstack([h, np.ones((len(h), 1))])
        return xb, hb, self.steepness_output * (hb @ self.w2)

    def mse(self, x: np.ndarray, y: np.ndarray) -> float:
        return float(np.mean((self.forward(x)[2] - y) ** 2))

    def gradients(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d(MSE/2)/dW averaged over the patterns."""
        g1, g2, _ = _gradients(self, with_bias(x), y)
        return g1, g2

    def to_weights(self, name: str, inputs: Sequence[str]) -> IMWeights:
        return IMWeights(
            name=name, inputs=tuple(inputs),
            hidden=tuple(tuple(float(v) for v in row) for row in self.w1),
            output=tuple(float(v) for v in self.w2),
            steepness_hidden=self.steepness_hidden, steepness_output=self.steepness_output,
        )


def with_bias(x: np.ndarray) -> np.ndarray:
    """The patterns with the bias input (1) as their last column."""
    return np.hstack([x, np.ones((len(x), 1))])


def _gradients(net: Network, xb: np.ndarray,
               y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """d(MSE/2)/dW over the patterns and, from the same forward pass, the MSE itself."""
    sh, so, w2 = net.steepness_hidden, net.steepness_output, net.w2
    h = np.tanh(sh * (xb @ net.w1.T))
    diff = so * (h @ w2[:-1] + w2[-1]) - y
    err = diff * (so / len(y))
    g2 = np.append(h.T @ err, err.sum())
    dh = np.outer(err, w2[:-1]) * (1.0 - h * h) * sh
    return dh.T @ xb, g2, float(diff @ diff) / len(y)


Progress = Callable[[int, float], None]


def _incremental_epoch(w1: np.ndarray, w2: np.ndarray, sh: float, so: float,
                       xb_all: np.ndarray, y: np.ndarray, rng: np.random.Generator,
                       rate: float) -> None:
    for i in rng.permutation(len(y)):
        xb = xb_all[i]
        h = np.tanh(sh * (w1 @ xb))
        out = so * (w2[:-1] @ h + w2[-1])
        err = (out - y[i]) * so
        dh = err * w2[:-1] * (1.0 - h * h) * sh
        w2[:-1] -= rate * err * h
        w2[-1] -= rate * err
        w1 -= rate * np.outer(dh, xb)


def train_incremental(net: Network, x: np.ndarray, y: np.ndarray, epochs: int,
                      rng: np.random.Generator, rate: float = 0.01,
                      progress: Progress | None = None,
                      after_epoch: Callable[[Network], object] | None = None) -> list[float]:
    """Standard backpropagation, weights updated after each pattern, patterns shuffled.

    FANN's default learning rate, 0.7, suits its steepness-0.5 activations; with the paper's
    tanh(x) and these nearly rectangular targets it diverges, so the default here is 0.01.
    A diverging run (non-finite MSE) stops with a ConfigError that says to lower the rate."""
    w1, w2, sh, so = net.w1, net.w2, net.steepness_hidden, net.steepness_output
    xb_all = with_bias(x)
    curve = []
    for epoch in range(epochs):
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is checked below
            _incremental_epoch(w1, w2, sh, so, xb_all, y, rng, rate)
        curve.append(net.mse(x, y))
        if not np.isfinite(curve[-1]):
            raise ConfigError(f"incremental training diverged in epoch {epoch + 1} at learning "
                              f"rate {rate:g}: lower --learning-rate")
        if progress:
            progress(epoch, curve[-1])
        if after_epoch is not None:
            after_epoch(net)
    return curve


def train_batch(net: Network, x: np.ndarray, y: np.ndarray, epochs: int,
                progress: Progress | None = None,
                stop_when: Callable[[Network], bool] | None = None) -> list[float]:
    """iRPROP− on whole epochs (FANN defaults: ×1.2, ×0.5, step 0.1 in [1e-6, 50]);
    ``stop_when(net)``, checked after each epoch, ends training early.

    One forward pass per epoch: as in FANN, an epoch's MSE is that of the weights it started
    with, computed with its gradient."""
    params = [net.w1, net.w2]
    steps = [np.full_like(p, 0.1) for p in params]
    prev = [np.zeros_like(p) for p in params]
    xb = with_bias(x)
    curve = []
    for epoch in range(epochs):
        g1, g2, mse = _gradients(net, xb, y)
        curve.append(mse)
        for p, g, s, pg in zip(params, (g1, g2), steps, prev):
            sign = np.sign(g * pg)
            s[:] = np.clip(np.where(sign > 0, s * 1.2, np.where(sign < 0, s * 0.5, s)), 1e-6, 50)
            g = np.where(sign < 0, 0.0, g)
            p -= np.sign(g) * s
            pg[:] = g
        if progress:
            progress(epoch, curve[-1])
        if stop_when is not None and stop_when(net):
            break
    return curve


@dataclass
class TrainResult:
    network: Network
    inputs: tuple[str, ...]
    train_mse: float
    test_mse: float
    curve: list[float]
    test_curve: list[float] = field(default_factory=list)
    seed: int = 0
    seconds: float = 0.0
    bias_shift: float | None = None
    """What centring added to the output (None: not centred)."""


def train(data: Dataset, *, inputs: str = "both", method: str = "batch", epochs: int = 2000,
          rate: float = 0.01, delays: Sequence[int] = (),
          restarts: int = 3, seed: int = 0, hidden: int = 3, holdout: float = 0.2,
          max_patterns: int | None = None, center_bias: bool = False,
          held_out_curve: bool = False,
          progress: Callable[[int, int, int, float], None] | None = None) -> TrainResult:
    """Train from several seeds, keep the network with the lowest held-out MSE.

    The held-out set is the last ``holdout`` share of the logs (whole logs, so it is unseen
    walking), or of the patterns when there is only one log. ``center_bias`` then sets the
    output bias so the mean residual on all training patterns is zero, as it is for a fully
    converged least-squares fit: a short incremental run leaves an offset, and eq. (2)
    integrates any offset into a steady drift of the UBC on the level. ``held_out_curve``
    also records the held-out MSE after every epoch (one more forward pass each, for Fig. 4).
    ``delays`` (ticks) add each input as it was that many ticks ago: a time-delay network,
    the forward model with memory (``train-im --arch tdnn``).
    """
    import time

    if inputs not in INPUT_SETS:
        raise ConfigError(f"--inputs must be one of {', '.join(INPUT_SETS)}, got {inputs!r}")
    if method not in ("batch", "incremental"):
        raise ConfigError(f"--method must be batch or incremental, got {method!r}")
    problem = delays_problem(tuple(delays))
    if problem:
        raise ConfigError(f"--delays: {problem}")
    names = delayed_inputs(INPUT_SETS[inputs], tuple(delays))
    (x_all, y_all), (xtr, ytr), (xte, yte) = _split(data, names, holdout, max_patterns, seed)
    best: TrainResult | None = None
    for r in range(restarts):
        rng = np.random.default_rng([seed, r])
        net = Network.initial(len(names), hidden, rng)
        t0 = time.perf_counter()

        def report(epoch: int, mse: float, r: int = r) -> None:
            if progress:
                progress(r, epoch, epochs, mse)

        test_curve: list[float] = []

        def watch(net: Network, into: list[float] = test_curve) -> bool:
            into.append(net.mse(xte, yte))
            return False

        after = watch if held_out_curve else None
        if method == "batch":
            curve = train_batch(net, xtr, ytr, epochs, report, stop_when=after)
        else:
            curve = train_incremental(net, xtr, ytr, epochs, rng, rate=rate, progress=report,
                                      after_epoch=after)
        shift = _center(net, x_all, y_all) if center_bias else None
        result = TrainResult(net, names, net.mse(xtr, ytr), net.mse(xte, yte), curve,
                             test_curve, seed=r, seconds=time.perf_counter() - t0,
                             bias_shift=shift)
        if best is None or result.test_mse < best.test_mse:
            best = result
    assert best is not None
    return best


def _center(net: Network, x: np.ndarray, y: np.ndarray) -> float:
    """Shift the output bias so the mean residual on ``x`` is zero; the shift."""
    shift = float(np.mean(y - net.forward(x)[2]))
    net.w2[-1] += shift / net.steepness_output
    return shift


Patterns = tuple[np.ndarray, np.ndarray]


def _split(data: Dataset, names: Sequence[str], holdout: float, max_patterns: int | None,
           seed: int) -> tuple[Patterns, Patterns, Patterns]:
    """All training patterns, those trained on (a random ``max_patterns`` of them) and the
    held-out ones: the last ``holdout`` share of the logs, or of one log's patterns."""
    x, y = data.columns(names), data.y
    groups = np.unique(data.groups)
    if len(groups) > 1:
        n_test = max(1, round(holdout * len(groups)))
        test = np.isin(data.groups, groups[-n_test:])
    else:
        test = np.arange(len(y)) >= round((1 - holdout) * len(y))
    xtr, ytr = x[~test], y[~test]
    every = (xtr, ytr)
    if max_patterns and len(ytr) > max_patterns:
        keep = np.random.default_rng(seed).choice(len(ytr), max_patterns, replace=False)
        xtr, ytr = xtr[keep], ytr[keep]
    return every, (xtr, ytr), (x[test], y[test])


def slope_error(result: TrainResult, data: Dataset) -> float:
    """The mean prediction error a_AS − a_IM over the last fifth of a walk up a slope with the
    UBC fixed (up to its fall): the signal eq. (2) would lean on there. An IM that has learned
    to predict the lean from the joint angles leaves it near zero."""
    error = data.y - result.network.forward(data.columns(result.inputs))[2]
    return float(np.mean(error[len(error) * 4 // 5:]))


def weights_yaml(result: TrainResult, name: str, logs: Sequence[Path], method: str,
                 epochs: int) -> dict[str, Any]:
    """The calibration/im/<name>.yaml layout, with how it was trained."""
    w = result.network.to_weights(name, result.inputs)
    data = w.as_dict()
    data["source"] = "runbot train-im"
    data["training"] = {
        "logs": [str(p) for p in logs], "method": method, "epochs": epochs,
        "train_mse": result.train_mse, "test_mse": result.test_mse, "restart": result.seed,
    }
    if result.bias_shift is not None:
        data["training"]["output_bias_centred_by"] = result.bias_shift
    return data
