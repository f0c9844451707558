"""Replay speed and IM training speed.

    .venv/bin/python benchmarks/bench_replay_train.py

1. Replay of a 60 s simulated walk log (with its ground-truth messages): simulated seconds
   per wall second (target >= 100x), best of 5, with the MCAP parsing in a forked reader
   process (what `runbot replay` does) and all in one process; a fixed pure-Python reference
   workload timed in the same run, so machines (and a noisy VM's moments) compare.
2. IM training on the same data: incremental backpropagation (the paper's method) for a fixed
   budget, then batch iRPROP until it reaches the incremental method's held-out MSE; the time
   ratio (target: batch in a tenth of incremental's time).
"""

from __future__ import annotations

import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from runbot_hw.config.run_config import load_config
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.experiment.trial import run_trial
from runbot_hw.offline.im_training import Network, load_dataset, train_batch, train_incremental
from runbot_hw.offline.replay import replay


def reference() -> None:
    """A fixed pure-Python workload (the interpreter's speed on this machine, right now)."""
    sum(i * i for i in range(3_000_000))


def best_of(n: int, fn) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    print(f"machine: {platform.machine()}, python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        config = replace(load_config(), log_dir=Path(tmp), w=0.0)
        pipeline = build_pipeline(config)
        logs: list[Path] = []
        for seed in range(3):
            log = run_trial(config, track="level", seed=seed, duration_s=60.0,
                            pipeline=pipeline).log
            assert log is not None  # run_trial logs by default
            logs.append(log)
        ref = best_of(5, reference)
        for prefetch in (True, False):
            def run(prefetch: bool = prefetch) -> None:
                result, _, _ = replay(logs[0], prefetch=prefetch)
                assert result.identical and result.ticks == 15_000
            wall = best_of(5, run)
            sim_s = 15_000 / config.rate_hz
            how = "reader process" if prefetch else "one process   "
            print(f"replay, {how}: {sim_s:.0f} s of ticks in {wall:.3f} s = "
                  f"{sim_s / wall:.0f}x real time (read, decode, check included), bit-exact; "
                  f"replay / reference = {wall / ref:.2f}")
        print(f"reference workload: {ref:.3f} s")

        data = load_dataset(logs)
        test = data.groups == 2
        x, y = data.x[~test], data.y[~test]
        xt, yt = data.x[test], data.y[test]
        rng = np.random.default_rng(0)
        net = Network.initial(12, 3, rng)
        t0 = time.perf_counter()
        train_incremental(net, x, y, epochs=10, rng=rng, rate=0.01)
        t_inc = time.perf_counter() - t0
        target = net.mse(xt, yt)
        print(f"incremental backprop: 10 epochs of {len(y)} patterns in {t_inc:.1f} s, "
              f"held-out MSE {target:.5f}")
        net_b = Network.initial(12, 3, np.random.default_rng(0))
        t0 = time.perf_counter()
        checks = iter(range(10**9))
        curve = train_batch(net_b, x, y, 5000,  # held-out MSE looked at every 5th epoch
                            stop_when=lambda n: next(checks) % 5 == 4 and n.mse(xt, yt) <= target)
        epochs = len(curve)
        t_batch = time.perf_counter() - t0
        print(f"batch iRPROP: reached held-out MSE {net_b.mse(xt, yt):.5f} <= {target:.5f} "
              f"after {epochs} epochs in {t_batch:.1f} s; time ratio batch / incremental = "
              f"{t_batch / t_inc:.3f}")


if __name__ == "__main__":
    main()
