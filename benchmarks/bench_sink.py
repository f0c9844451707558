"""The log's cost to the control thread: the writer thread (``recording/writer.Recorder``, the
daemon's) against the writer process (``recording/sink.ProcessRecorder`` fed with records packed
by ``recording/packing``, ``runbot sim``'s), side by side in one run.

    .venv/bin/python benchmarks/bench_sink.py [--seconds 10] [--rounds 3] [--cpu N] [--no-rt]
                                              [--modes lockstep,paced]

Why: the writer process and its packing are kept only if they save the control thread at
least 10 % of its budget at 1 kHz, i.e. 100 µs per tick, against the writer thread. So the
same closed loop (``sim://`` level walk, seed 1, the shipped pipeline, ``ControlLoop``, at
1 kHz; a tick and a ground-truth record logged every tick, as the daemon and ``runbot sim``
log them) runs with (a) no log, (b) the writer thread, (c) the writer process, in interleaved
rounds (the order rotates each round), ``--seconds`` of simulated time each, in two modes:

- ``lockstep``: ``LockstepPacer``, as fast as the CPU allows, as ``runbot sim`` runs
  (garbage collector on, Python's 5 ms GIL switch interval). Wall time per tick is the
  control thread's whole cost.
- ``paced``: ``RealTimePacer`` at a real 1 kHz (``sim://?realtime=1``) in the daemon's regime:
  the control thread takes SCHED_FIFO where permitted (``--no-rt``: not), a 0.1 ms switch
  interval, the collector frozen and off with a gen-0 collection once a second; the process
  holds mlockall and the 0 µs CPU wake-up latency for the whole benchmark (both modes), as
  the daemon holds them for its life. The writer thread or the writer process works in the
  slack between ticks, so what it costs the control thread shows in the tick's duration.

The loop runs on a thread of its own; the recorder is made on the main thread first, as the
daemon makes it (its writer or feed thread must not inherit the control thread's SCHED_FIFO).
Per run, after ``--warmup`` seconds, a wrapper around the pacer stamps each tick's start (the
wait's return) and end (the next wait's call) with ``perf_counter_ns``: the tick's duration,
everything the loop does in a tick, recording included. The control thread's CPU time
(``time.thread_time_ns``, read at the start and end of the measured ticks; in paced mode it
includes the pacer's spin before each tick) is divided by the ticks. Also reported: the CPU
of the process's other threads (writer or feed thread) and of the writer child, per tick,
from the recorder's creation to its close; the pacer's lateness p99 and skipped ticks
(paced); records dropped.

Per configuration the median over rounds is printed, with its ratio to the no-log run of the
same round (median of the rounds' ratios), then (b) − (c) per round (median and range) in µs
and as a share of the 1000 µs budget, and the verdict of the rule: the writer process stays if
(b) − (c) reaches 100 µs in the control thread's mean tick duration or its CPU time per tick,
in either mode.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import resource
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import mujoco

from firmware_io.board import open_board
from firmware_io.sim.board import SimBoard
from runbot_hw.config import Config, load_config
from runbot_hw.loop import ControlLoop, LockstepPacer, Pacer, RealTimePacer
from runbot_hw.pipeline import Pipeline
from runbot_hw.realtime import SWITCH_INTERVAL_S, enter_realtime
from runbot_hw.recording.sink import ProcessRecorder
from runbot_hw.recording.writer import LogSink, Recorder
from runbot_hw.session import build_pipeline

RATE_HZ = 1000.0
BUDGET_US = 1e6 / RATE_HZ
THRESHOLD_US = 0.1 * BUDGET_US
"""What the writer process must save the control thread per tick to be kept."""
SINKS = ("no log", "writer thread", "writer process")
MODES = ("lockstep", "paced")
DEFAULT_SWITCH_S = 0.005
"""Python's default GIL switch interval (``runbot sim`` keeps it)."""


class TimedPacer:
    """The loop's pacer, with each tick's start and end stamped once ``skip`` ticks are past.

    A tick starts when the wait returns and ends when the loop calls the next wait; the last
    tick of a run has no end and is not counted. The control thread's CPU clock is read once
    at the first measured tick's start and once at the last measured tick's end."""

    def __init__(self, inner: Pacer, skip: int) -> None:
        self.inner = inner
        self.skip = skip
        self.durations_ns: list[int] = []
        self.lateness_ns: list[int] = []
        self.skipped = 0
        self.cpu_ns = 0
        self._waits = 0
        self._start = 0
        self._cpu0 = 0

    def start(self) -> None:
        self.inner.start()

    def wait(self) -> tuple[int, int]:
        end = time.perf_counter_ns()
        measured = self._waits > self.skip
        if measured:
            self.durations_ns.append(end - self._start)
            self.cpu_ns = time.thread_time_ns() - self._cpu0
        lateness, skipped = self.inner.wait()
        self._waits += 1
        if self._waits == self.skip + 1:
            self._cpu0 = time.thread_time_ns()
        if self._waits > self.skip + 1:
            self.lateness_ns.append(lateness)
            self.skipped += skipped
        self._start = time.perf_counter_ns()
        return lateness, skipped


@dataclass
class Run:
    """One run's figures, per tick, in µs (counts as counts)."""

    mean: float
    p50: float
    p99: float
    cpu: float
    """The control thread's CPU time per measured tick."""
    wall: float
    """The loop's wall time per tick over the whole run (lockstep: its cost; paced: ≈ 1000)."""
    others: float
    """CPU of this process's other threads (writer or feed thread, the main thread's set-up
    and close) per tick."""
    child: float
    """CPU of the writer child per tick."""
    lateness_p99: float
    skipped: int
    dropped: int
    notes: str
    """What the control thread's real-time measures did (paced mode)."""


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def make_sink(sink: str, path: Path, config: Config) -> LogSink | None:
    metadata = {"config": config.as_dict()}
    if sink == "writer thread":
        return Recorder(path, metadata)
    if sink == "writer process":
        return ProcessRecorder(path, metadata)
    return None


def run_once(sink: str, mode: str, config: Config, pipeline: Pipeline, ticks: int,
             warmup: int, rt: bool, cpu: int | None) -> Run:
    """One walk of ``ticks`` ticks with ``sink``, in ``mode``; the loop on its own thread."""
    paced = mode == "paced"
    board = open_board(f"sim://?track=level&seed=1&realtime={int(paced)}",
                       rate_hz=RATE_HZ).open()
    assert isinstance(board, SimBoard)
    sys.setswitchinterval(SWITCH_INTERVAL_S if paced else DEFAULT_SWITCH_S)
    with tempfile.TemporaryDirectory() as tmp:
        children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        process0 = time.process_time_ns()
        recorder = make_sink(sink, Path(tmp) / "bench.mcap", config)
        pacer = TimedPacer(RealTimePacer(RATE_HZ) if paced else LockstepPacer(), warmup)
        loop = ControlLoop(board, pipeline, recorder, pacer, max_ticks=ticks,
                           gc_every=round(RATE_HZ) if paced else None)
        box: dict[str, int] = {}
        notes: list[str] = []

        def control() -> None:
            if paced and rt:
                notes.extend(enter_realtime(cpu=cpu, lock_memory=False, wakeup_qos=False))
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            result = loop.run()
            box["wall"] = time.perf_counter_ns() - t0
            box["cpu"] = time.thread_time_ns() - c0
            box["ticks"] = result.ticks

        if paced:
            gc.collect()
            gc.freeze()
            gc.disable()
        try:
            thread = threading.Thread(target=control, name="runbot-control")
            thread.start()
            thread.join()
        finally:
            gc.enable()
            gc.unfreeze()
            sys.setswitchinterval(DEFAULT_SWITCH_S)
        dropped = 0
        if recorder is not None:
            recorder.close()
            dropped = recorder.dropped
        others_ns = time.process_time_ns() - process0 - box["cpu"]
        children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert box["ticks"] == ticks, f"{sink}, {mode}: the loop stopped after {box['ticks']} ticks"
    assert not board.fallen, f"{sink}, {mode}: the benchmark walk fell"
    child_s = ((children1.ru_utime + children1.ru_stime)
               - (children0.ru_utime + children0.ru_stime))
    durations = [d / 1e3 for d in pacer.durations_ns]
    measured = len(durations)
    return Run(
        mean=statistics.fmean(durations), p50=statistics.median(durations),
        p99=pct(durations, 0.99), cpu=pacer.cpu_ns / 1e3 / measured,
        wall=box["wall"] / 1e3 / ticks, others=others_ns / 1e3 / ticks,
        child=child_s * 1e6 / ticks,
        lateness_p99=pct([v / 1e3 for v in pacer.lateness_ns], 0.99),
        skipped=pacer.skipped, dropped=dropped, notes="; ".join(notes[1:]))


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info
                       if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{platform.platform()}, {cpu}, {os.cpu_count()} CPUs, "
            f"{platform.python_implementation()} {platform.python_version()}, "
            f"MuJoCo {mujoco.__version__}")


METRICS: dict[str, Callable[[Run], float]] = {
    "tick mean": lambda r: r.mean,
    "tick p50": lambda r: r.p50,
    "tick p99": lambda r: r.p99,
    "thread CPU": lambda r: r.cpu,
}
DECIDING = ("tick mean", "thread CPU")
"""The control thread's cost per tick: its tick's mean duration and its CPU time per tick."""


def report(mode: str, runs: dict[str, list[Run]]) -> dict[str, float]:
    """Print one mode's table and its (b) − (c); return the median (b) − (c) of the metrics
    the rule reads."""
    base = runs["no log"]
    print(f"\n{mode}: medians over {len(base)} rounds; ratios are to the no-log run of the "
          "same round (median of the rounds')")
    print(f"{'sink':15s} {'tick mean':>9s} {'p50':>7s} {'p99':>7s} {'thread CPU':>10s} "
          f"{'wall/tick':>9s} {'× no log (mean, CPU)':>21s} {'other thr.':>10s} "
          f"{'child':>7s} {'late p99':>8s} {'skipped':>7s} {'dropped':>7s}")
    for sink in SINKS:
        rs = runs[sink]

        def med(get: Callable[[Run], float], rs: list[Run] = rs) -> float:
            return statistics.median(get(r) for r in rs)

        ratio_mean = statistics.median(r.mean / b.mean for r, b in zip(rs, base, strict=True))
        ratio_cpu = statistics.median(r.cpu / b.cpu for r, b in zip(rs, base, strict=True))
        print(f"{sink:15s} {med(lambda r: r.mean):9.1f} {med(lambda r: r.p50):7.1f} "
              f"{med(lambda r: r.p99):7.1f} {med(lambda r: r.cpu):10.1f} "
              f"{med(lambda r: r.wall):9.1f} {ratio_mean:10.2f}, {ratio_cpu:9.2f} "
              f"{med(lambda r: r.others):10.1f} {med(lambda r: r.child):7.1f} "
              f"{med(lambda r: r.lateness_p99):8.1f} {sum(r.skipped for r in rs):7d} "
              f"{sum(r.dropped for r in rs):7d}")
    print(f"(b) writer thread − (c) writer process, per round (µs per tick; share of the "
          f"{BUDGET_US:g} µs budget at {RATE_HZ:g} Hz):")
    out: dict[str, float] = {}
    for name, get in METRICS.items():
        diffs = [get(b) - get(c) for b, c in
                 zip(runs["writer thread"], runs["writer process"], strict=True)]
        median = statistics.median(diffs)
        if name in DECIDING:
            out[name] = median
        print(f"  {name:10s} median {median:+7.1f} µs ({median / BUDGET_US:+6.1%}), rounds "
              f"{min(diffs):+.1f} … {max(diffs):+.1f} µs")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="simulated seconds per run (default 10)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    parser.add_argument("--warmup", type=float, default=1.0,
                        help="seconds at the start of each run left out of the tick figures")
    parser.add_argument("--modes", default=",".join(MODES),
                        help="comma-separated: lockstep, paced (default both)")
    parser.add_argument("--cpu", type=int, help="pin the paced control thread to this CPU")
    parser.add_argument("--no-rt", action="store_true",
                        help="no SCHED_FIFO, mlockall or wake-up latency request")
    args = parser.parse_args()
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not (args.seconds > 0 and args.rounds > 0 and 0 <= args.warmup < args.seconds):
        parser.error("--seconds and --rounds must be positive, --warmup in [0, --seconds)")
    if not modes or any(m not in MODES for m in modes):
        parser.error(f"--modes: choose from {', '.join(MODES)}")
    config = load_config().replace(rate_hz=RATE_HZ)
    pipeline = build_pipeline(config)
    ticks, warmup = round(args.seconds * RATE_HZ), round(args.warmup * RATE_HZ)

    notes = [] if args.no_rt else enter_realtime(fifo=False)  # mlockall, wake-up latency
    sys.setswitchinterval(DEFAULT_SWITCH_S)
    print(f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC; {machine()}")
    print(f"sim://?track=level&seed=1 at {RATE_HZ:g} Hz, {args.seconds:g} s per run "
          f"({args.warmup:g} s warm-up left out), {args.rounds} interleaved rounds; "
          f"process: {'; '.join(notes[1:]) or 'no real-time measures'}")
    runs: dict[str, dict[str, list[Run]]] = {mode: {sink: [] for sink in SINKS}
                                             for mode in modes}
    t0 = time.monotonic()
    for i in range(args.rounds):
        order = SINKS[i % len(SINKS):] + SINKS[:i % len(SINKS)]
        for mode in modes:
            for sink in order:
                runs[mode][sink].append(run_once(sink, mode, config, pipeline, ticks, warmup,
                                                 not args.no_rt, args.cpu))
    print(f"({time.monotonic() - t0:.0f} s)")
    if "paced" in modes:
        print("paced, the control thread: " + (runs["paced"]["no log"][0].notes
                                               or "normal scheduling"))
    saved: dict[str, float] = {}
    for mode in modes:
        for name, value in report(mode, runs[mode]).items():
            saved[f"{mode} {name}"] = value
    best = max(saved, key=lambda k: saved[k])
    verdict = "STAYS" if saved[best] >= THRESHOLD_US else "is REMOVED"
    print(f"\nrule: the writer process stays if it saves the control thread >= "
          f"{THRESHOLD_US:g} µs per tick ({THRESHOLD_US / BUDGET_US:.0%} of {BUDGET_US:g} µs). "
          f"Largest saving measured: {saved[best]:+.1f} µs ({best}). The writer process "
          f"{verdict}.")


if __name__ == "__main__":
    main()
