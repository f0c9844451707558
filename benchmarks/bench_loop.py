"""Loop timing on the mock board, against an asyncio.sleep loop in the same run, and the cost
of recording.

    .venv/bin/python benchmarks/bench_loop.py [--seconds 60]

1. The control loop (RealTimePacer: absolute deadlines, sleep then spin) at 1 kHz and 250 Hz
   with the mock board and the MCAP recorder, on its own thread, plain and with the measures
   of runbot_hw.realtime (as the daemon takes them): lateness p50/p99/max and missed ticks.
2. Baseline: an asyncio loop sleeping to the same absolute deadlines (`asyncio.sleep`).
3. Recorder.tick() on the control thread, µs per call; and the writer thread's throughput
   (ticks encoded and written per second) on a backlog.

Targets (issue "The daemon in production"): p99 lateness <= 150 µs and no missed tick at both
rates; recording <= 5 µs per tick on the control thread; the writer >= 20 000 ticks/s.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import platform
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from firmware_io.mock import MockBoard
from runbot_hw.config import PROJECT_ROOT, load_config
from runbot_hw.daemon import build_pipeline
from runbot_hw.loop import ControlLoop, RealTimePacer
from runbot_hw.realtime import enter_realtime
from runbot_hw.recording.writer import Recorder


def pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def control_loop(pipeline, rate: float, seconds: float, tmp: Path,
                 rt: bool) -> dict[str, float]:
    board = MockBoard(rate_hz=rate).open()
    lateness = []
    recorder = Recorder(tmp / f"loop-{rate:g}.mcap", {"bench": {"rate": rate}})
    loop = ControlLoop(board, pipeline, recorder, RealTimePacer(rate),
                       max_ticks=round(seconds * rate), gc_every=round(rate) if rt else None)
    original = loop.pacer.wait

    def wait():
        late, skipped = original()
        lateness.append(late / 1e3)
        return late, skipped

    loop.pacer.wait = wait  # type: ignore[method-assign]
    box = {}

    def control():
        if rt:  # as the daemon does: RT measures, GC frozen and off, gen 0 collected in slack
            box["notes"] = enter_realtime()
            gc.collect()
            gc.freeze()
            gc.disable()
        box["result"] = loop.run()
        gc.enable()

    thread = threading.Thread(target=control)
    thread.start()
    thread.join()
    sys.setswitchinterval(0.005)
    result = box["result"]
    recorder.close()
    return {"p50": statistics.median(lateness), "p99": pct(lateness, 0.99),
            "max": max(lateness), "missed": result.missed, "dropped": recorder.dropped}


async def asyncio_baseline(rate: float, seconds: float) -> dict[str, float]:
    period = 1.0 / rate
    lateness = []
    nxt = time.monotonic()
    for _ in range(round(seconds * rate)):
        nxt += period
        await asyncio.sleep(max(0.0, nxt - time.monotonic()))
        lateness.append((time.monotonic() - nxt) * 1e6)
    return {"p50": statistics.median(lateness), "p99": pct(lateness, 0.99),
            "max": max(lateness), "missed": sum(v > period * 1e6 for v in lateness)}


def recording_cost(pipeline, tmp: Path, n: int = 20_000) -> tuple[float, float]:
    board = MockBoard(lockstep=True).open()
    records, state = [], pipeline.initial_state()
    for _ in range(n):
        rec, state = pipeline.step(board.read(), state)
        board.write(rec.command)
        records.append(rec)
    recorder = Recorder(tmp / "cost.mcap", queue_size=n + 10)
    timing = {"lateness_us": 1.0, "read_us": 1.0, "compute_us": 1.0, "write_us": 1.0,
              "missed": 0}
    clock = time.perf_counter_ns
    costs = []
    t0 = time.perf_counter()
    for i, rec in enumerate(records):
        a = clock()
        recorder.tick(i, rec, timing)
        costs.append((clock() - a) / 1e3)
    recorder.close()  # drains the backlog
    elapsed = time.perf_counter() - t0
    return statistics.median(costs), n / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rates", default="1000,250", help="comma-separated rates in Hz")
    args = parser.parse_args()
    pipeline = build_pipeline(load_config(PROJECT_ROOT / "config" / "mock.yaml"))
    print(f"machine: {platform.machine()}, python {platform.python_version()}, "
          f"{args.seconds:g} s per run")
    with tempfile.TemporaryDirectory() as tmp:
        for rate in (float(r) for r in args.rates.split(",")):
            for rt in (False, True):
                ours = control_loop(pipeline, rate, args.seconds, Path(tmp), rt)
                label = "real-time measures" if rt else "plain thread      "
                print(f"{rate:6g} Hz control loop, {label}: lateness p50 {ours['p50']:.1f} "
                      f"µs, p99 {ours['p99']:.1f} µs, max {ours['max']:.0f} µs, missed "
                      f"{ours['missed']}, dropped records {ours['dropped']}")
            base = asyncio.run(asyncio_baseline(rate, args.seconds))
            print(f"{rate:6g} Hz asyncio.sleep:  lateness p50 {base['p50']:.1f} µs, "
                  f"p99 {base['p99']:.1f} µs, max {base['max']:.0f} µs, late > 1 period "
                  f"{base['missed']}")
            print(f"         p99 ratio asyncio / ours = {base['p99'] / ours['p99']:.1f}")
        cost, rate = recording_cost(pipeline, Path(tmp))
        print(f"Recorder.tick on the control thread: median {cost:.2f} µs per tick")
        print(f"writer thread throughput: {rate:,.0f} ticks/s")


if __name__ == "__main__":
    main()
