"""Peak memory of `runbot log export` and `runbot replay` against the length of the log.

    .venv/bin/python benchmarks/bench_log_memory.py [--minutes 10,60] [--code DIR]

Writes a 250 Hz log of each length (the mock board in lockstep through the pipeline and the
recorder, as `runbot run --board mock://?lockstep=1` would, without the wall-clock pacing),
then runs each command in a fresh process and reads its peak resident set (``VmHWM``) and
that of its largest child (replay's forked reader). The target: the same peak for every
length (memory independent of the log's length). ``--code DIR`` runs the commands from
another checkout (e.g. the code before streaming) for a side-by-side column.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RATE_HZ = 250
CHILD = """
import re, resource, sys
sys.path.insert(0, sys.argv[1])
from runbot_hw.cli import main
code = main(sys.argv[2:])
status = open("/proc/self/status").read()
own = int(re.search(r"VmHWM:\\s+(\\d+) kB", status).group(1)) / 1024
child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print("RESULT", code, own, child)
"""
"""The command in a fresh interpreter, then its peak resident set: VmHWM, this process's own
(ru_maxrss would carry the peak of the process that started it across the exec), and the
largest child's (replay's forked reader; its count includes the pages it shares with the
parent)."""


def write_log(path: Path, minutes: float) -> None:
    """A mock-board run of ``minutes`` at 250 Hz: every tick through the pipeline, logged by
    the recorder (waiting for its writer, so no tick is dropped)."""
    from firmware_io.mock import MockBoard
    from runbot_hw.config.run_config import load_config
    from runbot_hw.config.shipped_files import SHIPPED
    from runbot_hw.daemon.assembly import build_pipeline, pipeline_metadata
    from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
    from runbot_hw.recording.writer import Recorder

    config = load_config(SHIPPED / "config" / "mock.yaml")
    pipeline = build_pipeline(config)
    metadata = {"config": {**config.as_dict(), "rate_hz": RATE_HZ},
                **pipeline_metadata(pipeline)}
    with Recorder(path, metadata, block=True) as recorder:
        ControlLoop(MockBoard(lockstep=True).open(), pipeline, recorder, LockstepPacer(),
                    max_ticks=round(minutes * 60 * RATE_HZ)).run()


def measure(code: Path, argv: list[str]) -> tuple[float, float, float]:
    """``runbot ARGV`` run from ``code`` in a fresh process: (peak RSS MiB of the command,
    of its largest child, wall s)."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", CHILD, str(code), *argv],
                          capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    line = next((x for x in done.stdout.splitlines() if x.startswith("RESULT")), None)
    if line is None or line.split()[1] != "0":
        raise SystemExit(f"runbot {' '.join(argv)} failed: {done.stderr.strip()[-500:]}")
    _, _, own, child = line.split()
    return float(own), float(child), wall


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    top.add_argument("--minutes", default="10,60", help="log lengths, comma-separated")
    top.add_argument("--code", type=Path, help="another checkout to compare with")
    args = top.parse_args()
    here = Path(__file__).resolve().parents[1]
    codes = {"this checkout": here, **({f"{args.code}": args.code} if args.code else {})}
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python "
          f"{platform.python_version()}")
    print("| command | log | ticks | file | " + " | ".join(
        f"peak RSS ({name}) | its child" for name in codes) + " | wall |")
    with tempfile.TemporaryDirectory() as tmp:
        for minutes in (float(m) for m in args.minutes.split(",")):
            log = Path(tmp) / f"mock-{minutes:g}min.mcap"
            t0 = time.perf_counter()
            write_log(log, minutes)
            size = log.stat().st_size / 2**20
            print(f"(wrote {log.name}: {size:.0f} MiB in {time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr)
            commands = {"log export": ["log", "export", str(log), "-o", f"{tmp}/ticks.csv"],
                        "replay": ["replay", str(log), "--check"]}
            for name, argv in commands.items():
                cells, wall = [], 0.0
                for code in codes.values():
                    own, child, wall = measure(code, argv)
                    cells.append(f"{own:.0f} MiB | {child:.0f} MiB")
                print(f"| `runbot {name}` | {minutes:g} min | {round(minutes * 60 * RATE_HZ)} "
                      f"| {size:.0f} MiB | " + " | ".join(cells) + f" | {wall:.0f} s |",
                      flush=True)
                Path(f"{tmp}/ticks.csv").unlink(missing_ok=True)


if __name__ == "__main__":
    main()
