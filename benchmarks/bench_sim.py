"""Closed-loop speed of the simulated RunBot against the raw physics of the same trajectory.

1. A closed-loop level walk (SimBoard + pipeline + loop, lockstep, no log; then with the MCAP
   log written by a thread, as the daemon does; then by a writer process, as ``runbot sim``
   does) gives the real-time factor RTF = simulated seconds / wall seconds.
2. The same model is reset to the same start and driven with the recorded controls by bare
   ``mj_step`` calls: the raw physics RTF of that very trajectory.

    .venv/bin/python benchmarks/bench_sim.py [--seconds 60]

Targets (issue "RunBot in MuJoCo"): closed-loop RTF >= 25 at 250 Hz on one core, and at least
half of the raw mj_step RTF measured in the same run. Issue 15: a logged trial (writer
process) at >= 80 % of the unlogged RTF, both measured here. ``--rounds`` repeats the
closed-loop runs, interleaved, and reports each one's best. A fourth, unlogged run beside a
process that only keeps a CPU busy shows what a second busy process costs on this machine
by itself: the writer process's share cannot beat it. The CPU time per tick of this process
(all its threads) and of the writer child separate what the log costs the simulating process
from what sharing the machine costs it.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import math
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
from runbot_hw.recording.sink import ProcessRecorder

from firmware_io.board import open_board
from firmware_io.sim.board import SimBoard
from runbot_hw.config.run_config import load_config
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
from runbot_hw.recording.writer import Recorder


@contextlib.contextmanager
def busy_neighbour() -> Iterator[None]:
    """A process that keeps one CPU busy with Python work (JSON encoding, as a log writer
    does) while the block runs: on a machine whose CPUs share a core, or its caches, this
    alone slows the simulating process."""
    process = subprocess.Popen([sys.executable, "-c", BUSY])
    try:
        time.sleep(0.3)
        yield
    finally:
        process.kill()
        process.wait()


def level_board(rate_hz: float) -> SimBoard:
    """The benchmark's walk: the level track, seed 1, opened."""
    board = open_board("sim://?track=level&seed=1", rate_hz=rate_hz).open()
    assert isinstance(board, SimBoard)
    return board


BUSY = "import json\nrecord = {'x': [1.5] * 50}\nwhile True:\n    json.dumps(record)\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    config = load_config()
    pipeline = build_pipeline(config)
    ticks = round(args.seconds * config.rate_hz)

    cpu: dict[str, float] = {}
    """Per closed loop, the least CPU time per tick seen: this process's (all its threads),
    and the writer child's (``child``)."""

    def closed_loop(sink: type[Recorder] | type[ProcessRecorder] | None,
                    keep: list[np.ndarray] | None = None, name: str = "") -> float:
        board = level_board(config.rate_hz)
        data = board.data
        assert data is not None
        on_tick = (lambda i, r: keep.append(np.array(data.ctrl))) if keep is not None \
            else None
        with tempfile.TemporaryDirectory() as tmp:
            recorder = sink(Path(tmp) / "bench.mcap", {"config": config.as_dict()}) \
                if sink else None
            loop = ControlLoop(board, pipeline, recorder, LockstepPacer(), max_ticks=ticks,
                               on_tick=on_tick)
            children = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0, c0 = time.perf_counter(), time.process_time()
            loop.run()
            seconds, parent = time.perf_counter() - t0, time.process_time() - c0
            if recorder:
                recorder.close()
                assert recorder.dropped == 0, "the benchmark's log dropped records"
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
        assert not board.fallen, "the benchmark walk fell"
        if name:
            child = (after.ru_utime + after.ru_stime) - (children.ru_utime + children.ru_stime)
            cpu[name] = min(cpu.get(name, math.inf), parent / ticks)
            cpu[name + " child"] = min(cpu.get(name + " child", math.inf), child / ticks)
        return seconds

    board = level_board(config.rate_hz)
    start_data = copy.copy(board.data)
    controls: list[np.ndarray] = []
    closed_loop(None, controls)
    best = {"none": math.inf, "thread": math.inf, "process": math.inf, "busy": math.inf}
    for _ in range(args.rounds):
        for name, sink in (("none", None), ("thread", Recorder), ("process", ProcessRecorder)):
            best[name] = min(best[name], closed_loop(sink, name=name))
        with busy_neighbour():
            best["busy"] = min(best["busy"], closed_loop(None))
    closed, logged, process = best["none"], best["thread"], best["process"]

    model, data = board.model, start_data
    assert model is not None and data is not None
    substeps = round(1.0 / (config.rate_hz * model.opt.timestep))
    t0 = time.perf_counter()
    for ctrl in controls:
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data, nstep=substeps)
    raw = time.perf_counter() - t0

    print(f"machine: {platform.machine()}, python {platform.python_version()}, "
          f"mujoco {mujoco.__version__}, {args.seconds:g} s simulated at {config.rate_hz:g} Hz")
    rtf_closed, rtf_logged = args.seconds / closed, args.seconds / logged
    rtf_process, rtf_raw = args.seconds / process, args.seconds / raw
    print(f"best of {args.rounds} interleaved rounds each")
    print(f"closed loop, no log:   RTF {rtf_closed:6.1f}  ({closed / ticks * 1e6:.0f} µs/tick)")
    print(f"closed loop, MCAP log (writer thread):  RTF {rtf_logged:6.1f}  "
          f"({logged / ticks * 1e6:.0f} µs/tick), {rtf_logged / rtf_closed:.0%} of unlogged")
    print(f"closed loop, MCAP log (writer process): RTF {rtf_process:6.1f}  "
          f"({process / ticks * 1e6:.0f} µs/tick), {rtf_process / rtf_closed:.0%} of unlogged "
          "(target >= 80 %)")
    us = {name: value * 1e6 for name, value in cpu.items()}
    print(f"CPU per tick (least of the rounds): this process {us['none']:.0f} µs unlogged, "
          f"{us['process']:.0f} µs with the writer process ({us['none'] / us['process']:.0%}: "
          f"the rate with a second core to itself), its child {us['process child']:.0f} µs")
    rtf_busy = args.seconds / best["busy"]
    print(f"closed loop, no log, a busy process beside it: RTF {rtf_busy:6.1f}, "
          f"{rtf_busy / rtf_closed:.0%} of unlogged (what sharing the machine costs here)")
    print(f"raw mj_step:           RTF {rtf_raw:6.1f}  ({raw / ticks * 1e6:.0f} µs/tick)")
    print(f"closed / raw = {rtf_closed / rtf_raw:.2f} (no log), {rtf_logged / rtf_raw:.2f} (log)")


if __name__ == "__main__":
    main()
