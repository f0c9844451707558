"""Loop timing on the mock board against two baselines in the same run, and the cost of
recording.

    .venv/bin/python benchmarks/bench_loop.py [--seconds 60] [--cpu 1]

Per rate, four variants run interleaved in rounds of ``--round`` seconds (so slow drifts in
the machine's noise hit all of them alike), ``--seconds`` each in total, all on one thread that
takes the measures of runbot_hw.daemon.realtime as the daemon does (SCHED_FIFO, mlockall, 0.1 ms GIL
switch interval, GC frozen and off with gen-0 collections in slack time):

1. machine floor: a thread that only reads the clock (busy, 90 % duty so the kernel's RT
   throttling does not cut in) and counts stalls longer than one period. No loop on this
   machine can miss fewer ticks than this thread sees stalls; on a VM these are the hypervisor.
2. empty loop: the RealTimePacer with no work per tick.
3. control loop: mock board + pipeline, no log.
4. control loop with the MCAP recorder (what the daemon runs).

Then the asyncio.sleep baseline (lateness against the same absolute deadlines), the cost of
Recorder.tick on the control thread and the writer's throughput on a backlog.

Targets (issue "The daemon in production"): p99 lateness <= 150 µs and no missed tick at both
rates; recording <= 5 µs per tick on the control thread; the writer >= 20 000 ticks/s.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from firmware_io.mock import MockBoard
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, RealTimePacer
from runbot_hw.daemon.realtime import enter_realtime
from runbot_hw.recording.writer import Recorder


def pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def on_rt_thread(fn: Callable[[], dict], cpu: int | None) -> dict:
    """Run ``fn`` on a new thread set up as the daemon sets up its control thread."""
    box: dict = {}

    def body():
        box["notes"] = enter_realtime(cpu=cpu)
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            box["result"] = fn()
        finally:
            gc.enable()

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    sys.setswitchinterval(0.005)
    box["result"]["notes"] = box["notes"]
    return box["result"]


def machine_floor(rate: float, seconds: float) -> dict:
    """Stalls longer than one period seen by a thread that only reads the clock."""
    period = round(1e9 / rate)
    clock = time.monotonic_ns
    stalls, worst = 0, 0
    end = clock() + round(seconds * 1e9)
    while (start := clock()) < end:
        last = start
        stop = start + 900_000_000
        while (now := clock()) < stop:
            gap = now - last
            if gap > period:
                stalls += 1
                worst = max(worst, gap)
            last = now
        time.sleep(0.1)
    return {"missed": stalls, "max": worst / 1e3}


def paced(rate: float, seconds: float, work: Callable[[], None] | None) -> dict:
    """The RealTimePacer alone (``work`` None) or around ``work``; lateness and missed ticks."""
    pacer = RealTimePacer(rate)
    lateness, missed = [], 0
    pacer.start()
    for i in range(round(seconds * rate)):
        late, skipped = pacer.wait()
        lateness.append(late / 1e3)
        missed += skipped
        if work is not None:
            work()
        if i % round(rate) == 0:
            gc.collect(0)
    return {"lateness": lateness, "missed": missed}


def control_loop(pipeline, rate: float, seconds: float, recorder: Recorder | None) -> dict:
    board = MockBoard(rate_hz=rate).open()
    loop = ControlLoop(board, pipeline, recorder, RealTimePacer(rate),
                       max_ticks=round(seconds * rate), gc_every=round(rate))
    lateness = []
    original = loop.pacer.wait

    def wait():
        late, skipped = original()
        lateness.append(late / 1e3)
        return late, skipped

    loop.pacer.wait = wait  # type: ignore[method-assign]
    result = loop.run()
    return {"lateness": lateness, "missed": result.missed}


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
              "record_us": 1.0, "missed": 0}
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


def report_rate(pipeline, rate: float, seconds: float, rounds: int, tmp: Path,
                cpu: int | None) -> None:
    """The four variants interleaved, then the asyncio baseline, printed."""
    seg = seconds / rounds
    variants: dict[str, Callable[[Recorder | None], dict]] = {
        "machine floor (clock reader)": lambda rec: machine_floor(rate, seg),
        "empty loop (pacer only)": lambda rec: paced(rate, seg, None),
        "control loop, no log": lambda rec: control_loop(pipeline, rate, seg, None),
        "control loop + MCAP log": lambda rec: control_loop(pipeline, rate, seg, rec),
    }
    totals: dict[str, dict] = {name: {"lateness": [], "missed": 0, "dropped": 0, "max": 0.0}
                               for name in variants}
    for i in range(rounds):
        for name, run in variants.items():
            # made here, as the daemon does: a writer thread started from the control thread
            # would inherit its SCHED_FIFO priority and CPU and compete with it
            rec = Recorder(tmp / f"loop-{rate:g}-{i}.mcap") if "MCAP" in name else None
            r = on_rt_thread(lambda: run(rec), cpu)  # noqa: B023 (called at once)
            if rec is not None:
                rec.close()
                r["dropped"] = rec.dropped
            t = totals[name]
            t["lateness"] += r.get("lateness", [])
            t["missed"] += r["missed"]
            t["dropped"] += r.get("dropped", 0)
            t["max"] = max(t["max"], r.get("max", 0.0))
            t["notes"] = r["notes"]
    print(f"{rate:6g} Hz, thread: {'; '.join(totals['empty loop (pacer only)']['notes'])}")
    for name, t in totals.items():
        if t["lateness"]:
            lat = t["lateness"]
            print(f"  {name:30s} lateness p50 {statistics.median(lat):6.1f} µs, "
                  f"p99 {pct(lat, 0.99):6.1f} µs, max {max(lat):7.0f} µs, "
                  f"missed {t['missed']}" +
                  (f", dropped records {t['dropped']}" if "MCAP" in name else ""))
        else:
            print(f"  {name:30s} stalls > 1 period: {t['missed']}, longest {t['max']:.0f} µs")
    base = asyncio.run(asyncio_baseline(rate, seconds))
    ours = totals["control loop + MCAP log"]
    print(f"  {'asyncio.sleep baseline':30s} lateness p50 {base['p50']:6.1f} µs, "
          f"p99 {base['p99']:6.1f} µs, max {base['max']:7.0f} µs, late > 1 period "
          f"{base['missed']}")
    print(f"  p99 ratio asyncio / ours = {base['p99'] / pct(ours['lateness'], 0.99):.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds per variant")
    parser.add_argument("--round", type=float, default=10.0, help="seconds per round")
    parser.add_argument("--rates", default="1000,250", help="comma-separated rates in Hz")
    parser.add_argument("--cpu", type=int, help="pin the timed thread to this CPU")
    args = parser.parse_args()
    pipeline = build_pipeline(load_config(SHIPPED / "config" / "mock.yaml"))
    rounds = max(1, round(args.seconds / args.round))
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}; {args.seconds:g} s per variant in {rounds} rounds")
    with tempfile.TemporaryDirectory() as tmp:
        for rate in (float(r) for r in args.rates.split(",")):
            report_rate(pipeline, rate, args.seconds, rounds, Path(tmp), args.cpu)
        cost, rate = recording_cost(pipeline, Path(tmp))
        print(f"Recorder.tick on the control thread: median {cost:.2f} µs per tick")
        print(f"writer throughput: {rate:,.0f} ticks/s")


if __name__ == "__main__":
    main()
