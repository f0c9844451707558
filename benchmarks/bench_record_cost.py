"""Where a logged simulated walk's extra CPU goes on the simulating process, recorder part by
recorder part: the same 20 s level walk (SimBoard, pipeline, loop, lockstep) with

- no log;
- records made and dropped at once (the loop's timing dict, the ground-truth dict, the queued
  tuples: what any log costs before it writes anything);
- records made and packed (``recording/packing.Layout``, as the writer process's caller does),
  then dropped;
- the writer process (``recording/sink.ProcessRecorder``, ``runbot sim``'s log);
- the writer process without the ground truth (the board's ``truth()`` returns None): what
  the simulator's truth record costs of it.

Each is run ``--rounds`` times, interleaved; the least CPU time of this process (all its
threads) per tick is reported, and its share of the unlogged walk's (issue 15's target: a
logged trial at >= 80 % of the unlogged rate).

    .venv/bin/python benchmarks/bench_record_cost.py [--seconds 20] [--rounds 3]
"""

from __future__ import annotations

import argparse
import math
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco

from firmware_io.board import open_board
from firmware_io.sim.board import SimBoard
from runbot_hw.config import load_config
from runbot_hw.loop import ControlLoop, LockstepPacer
from runbot_hw.recording.packing import Layout, spec_of
from runbot_hw.recording.sink import ProcessRecorder
from runbot_hw.recording.writer import LogSink, Records
from runbot_hw.session import build_pipeline


class Dropped(Records):
    """Records made, queued nowhere."""

    @property
    def dropped(self) -> int:
        return 0

    def _put(self, item: tuple[Any, ...]) -> None:
        pass

    def close(self) -> None:
        pass


class Packed(Dropped):
    """Records made and packed with a layout per topic (learned from its first record), as
    the writer process's calling thread packs them; the bytes are dropped."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.layouts: dict[str, Layout | None] = {}
        self.packed = 0

    def _put(self, item: tuple[Any, ...]) -> None:
        layout = self.layouts.get(item[0])
        if layout is None and item[0] not in self.layouts:
            spec = spec_of(item)
            self.layouts[item[0]] = layout = None if spec is None else Layout(spec)
        if layout is not None and layout.pack(item) is not None:
            self.packed += 1


def recorder_for(variant: str, path: Path, config: dict[str, Any]) -> LogSink | None:
    if variant == "no log":
        return None
    if variant == "made, dropped":
        return Dropped(path)
    if variant == "made, packed":
        return Packed(path)
    return ProcessRecorder(path, {"config": config})


VARIANTS = ("no log", "made, dropped", "made, packed", "writer process",
            "writer process, no truth")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated s per walk")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    args = parser.parse_args()
    if not (args.seconds > 0 and args.rounds > 0):
        parser.error("--seconds and --rounds must be positive")
    config = load_config()
    pipeline = build_pipeline(config)
    ticks = round(args.seconds * config.rate_hz)

    def walk(variant: str) -> float:
        board = open_board("sim://?track=level&seed=1", rate_hz=config.rate_hz).open()
        assert isinstance(board, SimBoard)
        if variant == "writer process, no truth":
            setattr(board, "truth", lambda: None)  # noqa: B010 (a method replaced on one board)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "bench.mcap"
            recorder = recorder_for(variant, path, config.as_dict())
            loop = ControlLoop(board, pipeline, recorder, LockstepPacer(), max_ticks=ticks)
            c0 = time.process_time()
            loop.run()
            cpu = time.process_time() - c0
            if isinstance(recorder, ProcessRecorder):
                recorder.close()
                assert recorder.dropped == 0, "the benchmark's log dropped records"
            if isinstance(recorder, Packed):
                assert recorder.packed >= 2 * ticks - 4, "records did not pack"
        assert not board.fallen, "the benchmark walk fell"
        return cpu / ticks * 1e6

    best = {name: math.inf for name in VARIANTS}
    for _ in range(args.rounds):
        for name in VARIANTS:
            best[name] = min(best[name], walk(name))
    print(f"machine: {platform.machine()}, python {platform.python_version()}, mujoco "
          f"{mujoco.__version__}; {args.seconds:g} s level walks at {config.rate_hz:g} Hz, "
          f"least of {args.rounds} interleaved rounds, CPU of this process per tick")
    base = best["no log"]
    for name in VARIANTS:
        print(f"{name:26s} {best[name]:7.1f} µs  (+{best[name] - base:5.1f})  "
              f"{base / best[name]:5.1%} of the unlogged rate")


if __name__ == "__main__":
    main()
