"""Closed-loop speed of the simulated RunBot against the raw physics of the same trajectory.

1. A closed-loop level walk (SimBoard + pipeline + loop, lockstep, no log; then with the MCAP
   log written by the writer thread, as the daemon and ``runbot sim`` do) gives the real-time
   factor RTF = simulated seconds / wall seconds.
2. The same model is reset to the same start and driven with the recorded controls by bare
   ``mj_step`` calls: the raw physics RTF of that very trajectory.

    .venv/bin/python benchmarks/bench_sim.py [--seconds 60]

Targets: closed-loop RTF >= 25 at 250 Hz on one core, and at least half of the raw mj_step
RTF measured in the same run; a logged trial at >= 80 % of the unlogged RTF. ``--rounds``
repeats the closed-loop runs, interleaved, and reports each one's best. A third, unlogged run
beside a process that only keeps a CPU busy shows what a second busy process costs on this
machine by itself.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import math
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np

from firmware_io.board import open_board
from firmware_io.sim.board import SimBoard
from runbot_hw.config.run_config import Config, load_config
from runbot_hw.controller.pipeline import Pipeline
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


def closed_loop(config: Config, pipeline: Pipeline, ticks: int, logged: bool,
                keep: list[np.ndarray] | None = None) -> float:
    """Wall seconds of one lockstep level walk, optionally logged; ``keep`` collects each
    tick's controls for the raw replay."""
    board = level_board(config.rate_hz)
    data = board.data
    assert data is not None
    on_tick = (lambda i, r: keep.append(np.array(data.ctrl))) if keep is not None else None
    with tempfile.TemporaryDirectory() as tmp:
        recorder = Recorder(Path(tmp) / "bench.mcap", {"config": config.as_dict()}) \
            if logged else None
        loop = ControlLoop(board, pipeline, recorder, LockstepPacer(), max_ticks=ticks,
                           on_tick=on_tick)
        t0 = time.perf_counter()
        loop.run()
        seconds = time.perf_counter() - t0
        if recorder:
            recorder.close()
            assert recorder.dropped == 0, "the benchmark's log dropped records"
    assert not board.fallen, "the benchmark walk fell"
    return seconds


def raw_physics(board: SimBoard, start: mujoco.MjData, controls: list[np.ndarray],
                rate_hz: float) -> float:
    """Wall seconds of bare mj_step calls replaying ``controls`` from ``start``."""
    model = board.model
    assert model is not None
    substeps = round(1.0 / (rate_hz * model.opt.timestep))
    t0 = time.perf_counter()
    for ctrl in controls:
        start.ctrl[:] = ctrl
        mujoco.mj_step(model, start, nstep=substeps)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    config = load_config()
    pipeline = build_pipeline(config)
    ticks = round(args.seconds * config.rate_hz)
    board = level_board(config.rate_hz)
    start = copy.copy(board.data)
    controls: list[np.ndarray] = []
    closed_loop(config, pipeline, ticks, False, controls)
    best = {"none": math.inf, "thread": math.inf, "busy": math.inf}
    for _ in range(args.rounds):
        best["none"] = min(best["none"], closed_loop(config, pipeline, ticks, False))
        best["thread"] = min(best["thread"], closed_loop(config, pipeline, ticks, True))
        with busy_neighbour():
            best["busy"] = min(best["busy"], closed_loop(config, pipeline, ticks, False))
    assert start is not None
    raw = raw_physics(board, start, controls, config.rate_hz)
    rtf = {name: args.seconds / s for name, s in {**best, "raw": raw}.items()}
    print(f"machine: {platform.machine()}, python {platform.python_version()}, "
          f"mujoco {mujoco.__version__}, {args.seconds:g} s simulated at {config.rate_hz:g} Hz")
    print(f"best of {args.rounds} interleaved rounds each")
    print(f"closed loop, no log:   RTF {rtf['none']:6.1f}  ({best['none'] / ticks * 1e6:.0f} "
          "µs/tick)")
    print(f"closed loop, MCAP log: RTF {rtf['thread']:6.1f}  ({best['thread'] / ticks * 1e6:.0f}"
          f" µs/tick), {rtf['thread'] / rtf['none']:.0%} of unlogged (target >= 80 %)")
    print(f"closed loop, no log, a busy process beside it: RTF {rtf['busy']:6.1f}, "
          f"{rtf['busy'] / rtf['none']:.0%} of unlogged (what sharing the machine costs here)")
    print(f"raw mj_step:           RTF {rtf['raw']:6.1f}  ({raw / ticks * 1e6:.0f} µs/tick)")
    print(f"closed / raw = {rtf['none'] / rtf['raw']:.2f} (no log), "
          f"{rtf['thread'] / rtf['raw']:.2f} (log)")


if __name__ == "__main__":
    main()
