"""One pipeline tick (calibration → neurons → leg network → IM → body controller → outputs).

Prints median and p99 in µs, and the same as a ratio to a fixed pure-Python reference workload
timed in the same process, so results from different machines can be compared.

    .venv/bin/python benchmarks/bench_pipeline.py [--ticks N]
"""

from __future__ import annotations

import argparse
import gc
import math
import platform
import statistics
import time

from firmware_io.mock import MockBoard
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.assembly import build_pipeline


def reference_workload() -> float:
    """100 exp calls and float adds: roughly what the network does per tick."""
    total = 0.0
    for i in range(100):
        total += 1.0 / (1.0 + math.exp(-i * 0.01))
    return total


def time_each(fn, items, repeat=1):
    out = []
    clock = time.perf_counter_ns
    for _ in range(repeat):
        for item in items:
            t0 = clock()
            fn(item)
            out.append((clock() - t0) / 1e3)
    return out


def percentile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=20_000)
    args = parser.parse_args()
    pipeline = build_pipeline(load_config(SHIPPED / "config" / "mock.yaml"))
    board = MockBoard(lockstep=True, noise_v=0.005, seed=1).open()
    samples, state = [], pipeline.initial_state()
    for _ in range(args.ticks):
        raw = board.read()
        rec, state = pipeline.step(raw, state)
        board.write(rec.command)
        samples.append(raw)

    holder = [pipeline.initial_state()]

    def tick(raw):
        _, holder[0] = pipeline.step(raw, holder[0])

    gc.collect()
    gc.freeze()
    gc.disable()
    ref = time_each(lambda _: reference_workload(), range(args.ticks))
    ticks = time_each(tick, samples)
    gc.enable()
    med, p99 = statistics.median(ticks), percentile(ticks, 0.99)
    ref_med = statistics.median(ref)
    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"python {platform.python_version()}, {args.ticks} ticks")
    print(f"pipeline tick: median {med:.1f} µs, p99 {p99:.1f} µs, max {max(ticks):.1f} µs")
    print(f"reference workload: median {ref_med:.1f} µs; tick/reference = {med / ref_med:.2f}")
    print(f"1 kHz would use {med / 1000 * 100:.1f} % of a core for the pipeline")


if __name__ == "__main__":
    main()
