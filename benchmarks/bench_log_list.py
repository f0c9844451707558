"""`runbot log list` on a folder of many logs, side by side with reading each log whole.

    .venv/bin/python benchmarks/bench_log_list.py [--logs 1000] [--seconds 20]

Records one simulated run of ``--seconds`` (the sim board in lockstep, tagged and noted as a
lab would), copies it ``--logs`` times into a folder (each copy a whole file of its own, so
the page cache holds what a real folder's logs would), then times in this process:

* the catalog (`runbot log list FOLDER --json`): each file's summary and metadata only;
* the same rows made by reading every log whole (`read_log`, every message decoded), the
  way a script without the catalog would find a run's duration and outcome;
* the same rows from a linear scan of every log (`runbot log info`'s `describe`).

Every file is read once beforehand, so each way runs from the page cache (the catalog is
favoured least by that: it reads a few KiB a file); the ratio is what matters.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path


def record(folder: Path, seconds: float) -> Path:
    from runbot_hw.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["-q", "run", "--board", "sim://", "--fast", "--no-socket", "--duration",
                     str(seconds), "--log-dir", str(folder), "--tag", "surface=wood",
                     "--note", "benchmark run"])
    assert code == 0, code
    (log,) = folder.glob("*.mcap")
    return log


def timed(what: str, work: object, n: int) -> float:
    assert callable(work)
    start = time.perf_counter()
    rows = work()
    best = time.perf_counter() - start
    assert len(rows) == n, (what, len(rows))
    print(f"{what:<44} {best:8.2f} s   {best / n * 1e3:8.2f} ms a log", flush=True)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--logs", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    from runbot_hw.recording.catalog import catalog
    from runbot_hw.recording.reader import describe, read_log

    with tempfile.TemporaryDirectory() as tmp:
        source = record(Path(tmp) / "one", args.seconds)
        folder = Path(tmp) / "logs"
        folder.mkdir()
        for n in range(args.logs):
            shutil.copyfile(source, folder / f"run-{n:04d}.mcap")
        files = sorted(folder.glob("*.mcap"))
        for f in files:
            f.read_bytes()
        size = source.stat().st_size / 2**20
        print(f"{platform.machine()} {platform.processor() or ''}, Python "
              f"{sys.version.split()[0]}; {args.logs} logs of {args.seconds:g} s "
              f"({size:.1f} MiB each)", flush=True)

        def listed() -> list[object]:
            rows, problems = catalog(files)
            assert not problems, problems
            return list(rows)

        def whole() -> list[object]:
            return [read_log(f).metadata.get("result") for f in files]

        def scanned() -> list[object]:
            return [describe(f)["outcome"] for f in files]

        fast = timed("log list (summary and metadata)", listed, args.logs)
        slow = timed("read_log of each log, whole", whole, args.logs)
        scan = timed("linear scan of each log (log info)", scanned, args.logs)
        print(f"log list is {slow / fast:.0f}x faster than reading whole, "
              f"{scan / fast:.0f}x faster than a scan")


if __name__ == "__main__":
    main()
