"""Online IM learning (``--learn-im``) against the shipped offline-trained IM.

    .venv/bin/python -m runbot_research.studies.online_im [--method backprop|ekf] \
        [--rate 0.2] [--seeds 20]
                                             [--jobs 2]

1. From a fresh random 12-3-1 (weights uniform in [0.01, 0.05], as the paper), 60 s of level
   walking at w = 0 with learning; the prediction MSE over the last 10 s against the shipped
   IM's on a walk of the same seed (target: ≤ 1.2×).
2. That learned IM, frozen, on track #1 at w = 0.05 (the shipped IM's best w, Exp. 1), 20
   seeds, against the shipped IM.
3. The gate: the shipped IM learning while it climbs track #1 at w = 0.05, gated (only while
   the UBC is at its zero) and ungated, at three rates (backprop) or at the config's p0, r, q
   (ekf), 20 seeds each.
4. What one learning tick costs (forward only, backprop step, EKF step), µs.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np

from runbot_hw.config.run_config import load_config
from runbot_hw.controller.stages.internal_model import (
    IMLearning,
    IMState,
    IMWeights,
    internal_model,
)
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.experiment.executors import ProcessExecutor
from runbot_hw.experiment.trial import run_trial

CONFIG = load_config()
BASE = build_pipeline(CONFIG)


def random_im(seed: int, like: IMWeights) -> IMWeights:
    rng = np.random.default_rng(seed)
    hidden = tuple(tuple(float(v) for v in rng.uniform(0.01, 0.05, len(like.inputs) + 1))
                   for _ in like.hidden)
    output = tuple(float(v) for v in rng.uniform(0.01, 0.05, len(like.hidden) + 1))
    return replace(like, name="random", hidden=hidden, output=output)


def last_mse(series: object, seconds: float = 10.0) -> float:
    n = round(seconds * CONFIG.rate_hz)
    a, m = np.array(series.a_as[-n:]), np.array(series.a_im[-n:])  # type: ignore[attr-defined]
    return float(np.mean((a - m) ** 2))


def learn_from_random(job: tuple[int, IMLearning]) -> tuple[float, float, IMWeights]:
    seed, learning_rule = job
    level = BASE.with_w(0.0)
    shipped = run_trial(CONFIG, track="level", seed=seed, duration_s=60.0, log=False,
                        pipeline=level)
    learning = replace(level, im=random_im(seed, BASE.im), im_learning=learning_rule)
    learned = run_trial(CONFIG, track="level", seed=seed, duration_s=60.0, log=False,
                        pipeline=learning)
    assert learned.im_learned is not None
    return last_mse(shipped.series), last_mse(learned.series), learned.im_learned


def climb(job: tuple[int, IMWeights, IMLearning | None]) -> bool:
    seed, im, learning = job
    pipeline = replace(BASE.with_w(0.05), im=im, im_learning=learning)
    return run_trial(CONFIG, track="1", seed=seed, duration_s=60.0, log=False,
                     pipeline=pipeline).outcome.reached_end


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--method", choices=("backprop", "ekf"), default="backprop")
    ap.add_argument("--rate", type=float, default=0.2, help="backprop's learning rate")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    pool = ProcessExecutor(args.jobs)
    ratios = []
    learned_ims = []
    print("| seed | shipped IM MSE, last 10 s | learned from random | ratio |")
    print("|---|---|---|---|")
    for seed, (shipped, learned, im) in zip(range(3), pool.map(
            learn_from_random, [(s, IMLearning(rate=args.rate, method=args.method))
                                for s in range(3)]), strict=True):
        ratios.append(learned / shipped)
        learned_ims.append(im)
        print(f"| {seed} | {shipped:.4f} | {learned:.4f} | {learned / shipped:.2f} |",
              flush=True)
    seeds = range(args.seeds)
    rows: list[tuple[str, IMWeights, IMLearning | None]] = [
        ("shipped IM, frozen", BASE.im, None),
        ("learned IM (seed 0), frozen", learned_ims[0], None)]
    if args.method == "ekf":
        ekf = IMLearning(method="ekf")
        rows += [(f"shipped IM learning by EKF (p0 {ekf.p0:g}), gated", BASE.im, ekf),
                 (f"shipped IM learning by EKF (p0 {ekf.p0:g}), ungated", BASE.im,
                  replace(ekf, gate_n=None))]
    for rate in sorted({args.rate, 0.01, 0.002}, reverse=True) if args.method == "backprop" \
            else ():
        rows += [(f"shipped IM learning at rate {rate:g}, gated", BASE.im,
                  IMLearning(rate=rate)),
                 (f"shipped IM learning at rate {rate:g}, ungated", BASE.im,
                  IMLearning(rate=rate, gate_n=None))]
    print()
    print("| track #1, w = 0.05 | reached G |")
    print("|---|---|")
    for name, im, learning in rows:
        reached = sum(pool.map(climb, [(s, im, learning) for s in seeds]))
        print(f"| {name} | {reached} of {args.seeds} |", flush=True)
    print()
    print("| one tick of the IM | µs |")
    print("|---|---|")
    for name, micros in tick_costs().items():
        print(f"| {name} | {micros:.1f} |")


def tick_costs(n: int = 20_000) -> dict[str, float]:
    """Median over batches of the IM stage alone: predicting, and predicting while learning."""
    x = tuple(float(v) for v in np.linspace(0.1, 0.9, len(BASE.im.inputs)))
    out = {}
    for name, learning in (("forward only", None), ("backprop step + forward",
                                                     IMLearning(rate=0.002, gate_n=None)),
                           ("EKF step + forward", IMLearning(method="ekf", gate_n=None))):
        state = IMState()
        batches = []
        for _ in range(5):
            t = time.perf_counter()
            for k in range(n // 5):
                _, state = internal_model(x, 0.5 + 1e-4 * (k % 7), state, BASE.im, learning,
                                          learning is not None)
            batches.append((time.perf_counter() - t) / (n // 5) * 1e6)
        out[name] = statistics.median(batches)
    return out


if __name__ == "__main__":
    main()
