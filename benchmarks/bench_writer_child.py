"""The writer process's work per tick (``runbot sim``'s log, recording/sink.py), measured in one
process: the frames of a recorded level walk read and written as the child does, with the
generated views (a packed tick straight to its JSON dict, ``Layout.view``) against the
baseline that unpacks each record into its objects and then builds the message.

    .venv/bin/python benchmarks/bench_writer_child.py [--seconds 20] [--rounds 8]

Prints the median µs per tick (a tick and a ground-truth message) of each, reading only and
reading plus writing the MCAP file, and the median ratio view / baseline over rounds that
alternate the two, so a machine whose speed drifts still gives a fair ratio.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from firmware_io.board import open_board
from runbot_hw.config import load_config
from runbot_hw.loop import ControlLoop, LockstepPacer
from runbot_hw.recording.packing import Layout, spec_of
from runbot_hw.recording.sink import BATCH, FrameReader, _pickled
from runbot_hw.recording.writer import Recorder, Records
from runbot_hw.session import build_pipeline


class Capture(Records):
    """Keeps the records a run queues, as the writer process would receive them."""

    def __init__(self) -> None:
        super().__init__(Path("capture"))
        self.items: list[tuple[Any, ...]] = []

    def _put(self, item: tuple[Any, ...]) -> None:
        self.items.append(item)

    def close(self) -> None:
        pass


def frames_of_a_walk(seconds: float) -> tuple[list[bytes], int, dict[str, Any]]:
    config = load_config()
    board = open_board("sim://?track=level&seed=1", rate_hz=config.rate_hz).open()
    capture = Capture()
    ticks = round(seconds * config.rate_hz)
    ControlLoop(board, build_pipeline(config), capture, LockstepPacer(), max_ticks=ticks).run()
    layouts: dict[str, Layout] = {}
    for item in capture.items:
        if item[0] not in layouts:
            spec = spec_of(item)
            assert spec is not None, item[0]
            layouts[item[0]] = Layout(spec, tag=len(layouts) + 1)
    packed = [layouts[item[0]].pack(item) for item in capture.items]
    assert all(p is not None for p in packed)
    frames = [b"".join(_pickled(("layout", layout.tag, layout.spec, topic))
                       for topic, layout in layouts.items())]
    frames += [b"".join(packed[i:i + BATCH]) for i in range(0, len(packed), BATCH)]  # type: ignore[arg-type]
    return frames, ticks, config.as_dict()


def child(frames: list[bytes], ticks: int, config: dict[str, Any], views: bool,
          write: bool) -> float:
    """µs per tick of the child's loop over ``frames``."""
    with tempfile.TemporaryDirectory() as folder:
        recorder = Recorder(Path(folder) / "bench.mcap", {"config": config}, thread=False)
        reader = FrameReader(views=views)
        t0 = time.perf_counter()
        for frame in frames:
            for message in reader.messages(frame):
                if write:
                    recorder.put_message(message)
        seconds = time.perf_counter() - t0
        recorder.close()
    assert reader.compiled == (2 if views else 0)
    return seconds / ticks * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--rounds", type=int, default=8)
    args = parser.parse_args()
    frames, ticks, config = frames_of_a_walk(args.seconds)
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"{ticks} ticks, {args.rounds} alternating rounds")
    for write in (False, True):
        base, view = [], []
        for _ in range(args.rounds):
            base.append(child(frames, ticks, config, views=False, write=write))
            view.append(child(frames, ticks, config, views=True, write=write))
        ratio = statistics.median(v / b for v, b in zip(view, base, strict=True))
        what = "read and write" if write else "read only"
        print(f"{what:>14}: unpack + message {statistics.median(base):6.1f} µs/tick, "
              f"view {statistics.median(view):6.1f} µs/tick, ratio {ratio:.2f}")


if __name__ == "__main__":
    main()
