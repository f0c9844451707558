"""Closed-loop speed of the simulated RunBot against the raw physics of the same trajectory.

1. A closed-loop level walk (SimBoard + pipeline + loop, lockstep, no log; then with the MCAP
   log) gives the real-time factor RTF = simulated seconds / wall seconds.
2. The same model is reset to the same start and driven with the recorded controls by bare
   ``mj_step`` calls: the raw physics RTF of that very trajectory.

    .venv/bin/python benchmarks/bench_sim.py [--seconds 60]

Targets (issue "RunBot in MuJoCo"): closed-loop RTF >= 25 at 250 Hz on one core, and at least
half of the raw mj_step RTF measured in the same run.
"""

from __future__ import annotations

import argparse
import copy
import platform
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from firmware_io.board import open_board
from runbot_hw.config import load_config
from runbot_hw.loop import ControlLoop, LockstepPacer
from runbot_hw.recording.writer import Recorder
from runbot_hw.session import build_pipeline


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args()
    config = load_config()
    pipeline = build_pipeline(config)
    ticks = round(args.seconds * config.rate_hz)

    board = open_board("sim://?track=level&seed=1", rate_hz=config.rate_hz).open()
    start_data = copy.copy(board.data)
    controls = []
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=ticks,
                       on_tick=lambda i, r: controls.append(np.array(board.data.ctrl)))
    t0 = time.perf_counter()
    loop.run()
    closed = time.perf_counter() - t0
    assert not board.fallen, "the benchmark walk fell"

    with tempfile.TemporaryDirectory() as tmp:
        board2 = open_board("sim://?track=level&seed=1", rate_hz=config.rate_hz).open()
        recorder = Recorder(Path(tmp) / "bench.mcap", {"config": config.as_dict()})
        loop2 = ControlLoop(board2, pipeline, recorder, LockstepPacer(), max_ticks=ticks)
        t0 = time.perf_counter()
        loop2.run()
        logged = time.perf_counter() - t0
        recorder.close()

    model, data = board.model, start_data
    substeps = round(1.0 / (config.rate_hz * model.opt.timestep))
    t0 = time.perf_counter()
    for ctrl in controls:
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data, nstep=substeps)
    raw = time.perf_counter() - t0

    print(f"machine: {platform.machine()}, python {platform.python_version()}, "
          f"mujoco {mujoco.__version__}, {args.seconds:g} s simulated at {config.rate_hz:g} Hz")
    rtf_closed, rtf_logged = args.seconds / closed, args.seconds / logged
    rtf_raw = args.seconds / raw
    print(f"closed loop, no log:   RTF {rtf_closed:6.1f}  ({closed / ticks * 1e6:.0f} µs/tick)")
    print(f"closed loop, MCAP log: RTF {rtf_logged:6.1f}  ({logged / ticks * 1e6:.0f} µs/tick)")
    print(f"raw mj_step:           RTF {rtf_raw:6.1f}  ({raw / ticks * 1e6:.0f} µs/tick)")
    print(f"closed / raw = {rtf_closed / rtf_raw:.2f} (no log), {rtf_logged / rtf_raw:.2f} (log)")


if __name__ == "__main__":
    main()
