"""``runbot replay``: feed a log's raw samples through the stages again."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from runbot_hw.cli.common import EXIT_FAULT, add_out, add_settings, check_output, number
from runbot_hw.cli.log import add_max_chunk, max_bytes
from runbot_hw.errors import ConfigError
from runbot_hw.terminal import printable


def register(sub: Any) -> None:
    rep = sub.add_parser(
        "replay", help="feed a log's raw samples through the stages again",
        description="Replay a log offline. With its own settings (and the run-time changes "
        "it logged) the outputs are compared with the logged ones bit for bit; --w or --im "
        "show what other settings would have done, and the plot then shows the logged trace "
        "dashed under the replayed one. The whole log is replayed (the controller's state "
        "needs its history); --start/--end choose what is plotted, written and summarised. "
        "The log is streamed: memory does not grow with its length (--plot keeps three "
        "numbers a tick of its window).")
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
                     help="exit 1 unless the replay reproduces the log bit for bit: every "
                     "stage boundary of every tick, a learned w and learned IM weights")
    add_max_chunk(rep)
    rep.set_defaults(func=replay_command)


class _Point(NamedTuple):
    a_as: float | None
    a_im: float | None
    n_ubc: float | None


@dataclass
class _Window:
    """What the printout and the plot keep of a streamed replay: the ticks in [lo, hi)."""

    lo: int
    hi: int | None
    plot: bool
    last: Any = None
    records: list[_Point] = field(default_factory=list)
    logged: list[_Point] = field(default_factory=list)
    sections: list[str] = field(default_factory=list)

    def __call__(self, i: int, record: Any, logged: Any, section: str) -> None:
        if i < self.lo or (self.hi is not None and i >= self.hi):
            return
        self.last = record
        if self.plot:
            self.records.append(_Point(record.a_as, record.a_im, record.n_ubc))
            self.logged.append(_Point(logged.a_as, logged.a_im, logged.n_ubc))
            self.sections.append(section)


def _sinks(args: argparse.Namespace, stack: ExitStack, window: _Window, rate: float,
           metadata: dict[str, Any], im: Any) -> list[Callable[..., None]]:
    """Where each replayed tick goes: the window, the CSV, the new log (each written aside
    and renamed into place only when the replay succeeds)."""
    from runbot_hw.offline.replay import CsvTicks, start_pipeline
    from runbot_hw.output_files import replacing

    sinks: list[Callable[..., None]] = [window]
    if args.csv:
        csv_ticks = CsvTicks(stack.enter_context(replacing(args.csv)), rate,
                             (window.lo, window.hi))
        stack.callback(csv_ticks.close)
        sinks.append(csv_ticks)
    if args.out:
        from runbot_hw.daemon.assembly import pipeline_metadata
        from runbot_hw.provenance import provenance
        from runbot_hw.recording.writer import Recorder

        start = start_pipeline(metadata, str(args.log), args.w, im)
        rec = stack.enter_context(Recorder(
            stack.enter_context(replacing(args.out)),
            {**metadata, **pipeline_metadata(start), "replay_of": str(args.log),
             "provenance": provenance({"log": args.log, **({"im": args.im} if args.im else {})})},
            block=True, simulated=_simulated_time(metadata)))

        def write(i: int, record: Any, _logged: Any, _section: str) -> None:
            if i >= window.lo and (window.hi is None or i < window.hi):
                rec.tick(i, record, {})

        sinks.append(write)
    return sinks


def _simulated_time(metadata: dict[str, Any]) -> Any:
    """The source's simulated time base, for a replay of a simulated log (so that two replays
    of one log are the same file but for provenance, and line up with it); None for a log in
    the host's time, whose replay is stamped with the host's clock as it runs."""
    from runbot_hw.json_limits import section
    from runbot_hw.recording.writer import SIM_EPOCH_NS, SimulatedTime

    clock = section(metadata, "time")
    if clock.get("base") != "simulated":
        return None
    epoch = clock.get("epoch_ns")
    if not isinstance(epoch, int) or isinstance(epoch, bool) or not 0 <= epoch < 2**62:
        epoch = SIM_EPOCH_NS
    return SimulatedTime(epoch_ns=epoch)


def _fan_out(sinks: list[Callable[..., None]]) -> Callable[..., None]:
    def each(*tick: Any) -> None:
        for sink in sinks:
            sink(*tick)

    return each


def replay_command(args: argparse.Namespace) -> int:
    from runbot_hw.config.run_config import load_im
    from runbot_hw.offline.replay import replay
    from runbot_hw.recording.reader import log_metadata, logged_rate_hz

    if args.end is not None and args.end <= args.start:
        raise ConfigError(f"--end {args.end:g} must be after --start {args.start:g}")
    for path, what in ((args.out, "replay --out"), (args.csv, "replay --csv"),
                       (args.plot, "replay --plot")):
        check_output(path, what, args.log, args.im, png=what == "replay --plot")
    im = load_im(args.im) if args.im else None
    limit = max_bytes(args)
    metadata = log_metadata(args.log, limit)
    rate = logged_rate_hz(metadata, args.log) if "config" in metadata else 250.0
    window = _Window(round(args.start * rate),
                     None if args.end is None else round(args.end * rate), bool(args.plot))
    with ExitStack() as stack:
        sinks = _sinks(args, stack, window, rate, metadata, im)
        result, pipeline, _ = replay(args.log, w=args.w, im=im, keep=False, limit=limit,
                                     with_truth=bool(args.plot or args.csv),
                                     sink=_fan_out(sinks))
        if window.last is None:
            raise ConfigError(f"--start {args.start:g} s is past the log's end "
                              f"({result.ticks / rate:.2f} s)")
        _report(args, result, pipeline, window, rate)
    if args.plot:
        _plot(args, result, pipeline, window, rate)
    for path, what in ((args.csv, "csv"), (args.out, "log")):
        if path:
            print(printable(f"{what}: {path}"))
    if args.check and not result.identical:
        return EXIT_FAULT
    return 0


def _report(args: argparse.Namespace, result: Any, pipeline: Any, window: _Window,
            rate: float) -> None:
    changed = args.w is not None or args.im is not None
    where = printable(f"tick {result.first_diff_tick} ({result.first_diff})")
    if result.identical:
        print(f"{result.ticks} ticks replayed: identical to the log, bit for bit")
    elif changed:
        print(f"{result.ticks} ticks replayed with changed settings; they first differ at "
              f"{where}")
    else:
        print(f"{result.ticks} ticks replayed: DIFFERENT from the log from {where}")
    hi = result.ticks if window.hi is None else min(result.ticks, window.hi)
    final = window.last
    print(f"N_UBC at {hi / rate:.2f} s: {final.n_ubc:.4f} (UBC {final.ubc_deg:.1f}°), "
          f"w = {pipeline.w:g}, IM {printable(pipeline.im.name)}")


def _plot(args: argparse.Namespace, result: Any, pipeline: Any, window: _Window,
          rate: float) -> None:
    from runbot_hw.offline.plots import plot_replay

    logged = window.logged if not result.identical else None
    plot_replay(window, args.plot, rate, printable(f"{args.log.name}, w = {pipeline.w:g}")
                + (" (dashed: as logged)" if logged else ""), logged, first_tick=window.lo)
    print(printable(f"plot: {args.plot}"))
