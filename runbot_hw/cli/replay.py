"""``runbot replay``: feed a log's raw samples through the stages again."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import EXIT_FAULT, add_out, add_settings, check_output, number
from runbot_hw.errors import ConfigError


def register(sub: Any) -> None:
    rep = sub.add_parser(
        "replay", help="feed a log's raw samples through the stages again",
        description="Replay a log offline. With its own settings (and the run-time changes "
        "it logged) the outputs are compared with the logged ones bit for bit; --w or --im "
        "show what other settings would have done, and the plot then shows the logged trace "
        "dashed under the replayed one. The whole log is replayed (the controller's state "
        "needs its history); --start/--end choose what is plotted, written and summarised.")
    rep.add_argument("log", type=Path, help="the MCAP log to replay")
    add_settings(rep, "w", "im")
    rep.add_argument("--start", type=number(0.0), metavar="S", default=0.0,
                     help="seconds from the log's first tick (default 0)")
    rep.add_argument("--end", type=number(0.0), metavar="S",
                     help="seconds from the log's first tick (default: its end)")
    rep.add_argument("--csv", type=Path, metavar="CSV",
                     help="write a_AS, a_IM, error, N_UBC and the motor volts per tick")
    rep.add_argument("--plot", type=Path, metavar="PNG", help="Fig. 9: a_AS, a_IM, error, N_UBC")
    add_out(rep, "write the replayed ticks as a new log", metavar="MCAP")
    rep.add_argument("--check", action="store_true",
                     help="exit 1 unless the replay reproduces the log bit for bit")
    rep.set_defaults(func=replay_command)


def replay_command(args: argparse.Namespace) -> int:
    from runbot_hw.config.run_config import load_im
    from runbot_hw.offline.replay import replay, write_csv

    if args.end is not None and args.end <= args.start:
        raise ConfigError(f"--end {args.end:g} must be after --start {args.start:g}")
    for path, what in ((args.out, "replay --out"), (args.csv, "replay --csv"),
                       (args.plot, "replay --plot")):
        check_output(path, what, args.log, args.im)
    im = load_im(args.im) if args.im else None
    result, pipeline, log = replay(args.log, w=args.w, im=im,
                                   with_truth=bool(args.plot or args.csv))
    rate = float(log.metadata.get("config", {}).get("rate_hz", 250.0))
    lo = min(result.ticks, round(args.start * rate))
    hi = result.ticks if args.end is None else min(result.ticks, round(args.end * rate))
    if lo >= hi:
        raise ConfigError(f"--start {args.start:g} s is past the log's end "
                          f"({result.ticks / rate:.2f} s)")
    changed = args.w is not None or args.im is not None
    if result.identical:
        print(f"{result.ticks} ticks replayed: identical to the log, bit for bit")
    elif changed:
        print(f"{result.ticks} ticks replayed with changed settings; they first differ at "
              f"tick {result.first_diff_tick} ({result.first_diff})")
    else:
        print(f"{result.ticks} ticks replayed: DIFFERENT from the log from tick "
              f"{result.first_diff_tick}: {result.first_diff}")
    final = result.records[hi - 1]
    print(f"N_UBC at {hi / rate:.2f} s: {final.n_ubc:.4f} (UBC {final.ubc_deg:.1f}°), "
          f"w = {pipeline.w:g}, IM {pipeline.im.name}")
    if args.csv:
        write_csv(result, args.csv, rate, (lo, hi))
        print(f"csv: {args.csv}")
    if args.plot:
        from runbot_hw.offline.plots import plot_replay

        logged = log.topic("/runbot/tick") if not result.identical else None
        plot_replay(result, args.plot, rate, f"{args.log.name}, w = {pipeline.w:g}"
                    + (" (dashed: as logged)" if logged else ""), logged, (lo, hi))
        print(f"plot: {args.plot}")
    if args.out:
        from runbot_hw.daemon.assembly import pipeline_metadata
        from runbot_hw.recording.writer import Recorder

        with Recorder(args.out, {**log.metadata, **pipeline_metadata(pipeline),
                                 "replay_of": str(args.log)}) as rec:
            for i in range(lo, hi):
                rec.tick(i, result.records[i], {})
        print(f"log: {args.out}")
    if args.check and not result.identical:
        return EXIT_FAULT
    return 0
