"""``runbot log``: inspect, print, export, join and repair MCAP logs (ours or anyone's)."""

from __future__ import annotations

import argparse
import base64
import csv
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from runbot_hw.cli.common import (
    EXIT_BOARD,
    EXIT_FAULT,
    add_out,
    check_output,
    given_path,
    log,
    number,
    tag,
)
from runbot_hw.errors import ConfigError, LogError
from runbot_hw.json_limits import section, strict_json
from runbot_hw.terminal import printable

DEFAULT_MAX_CHUNK_MB = 64


def register(sub: Any) -> None:
    logp = sub.add_parser(
        "log", help="inspect, print, export, join or repair MCAP logs",
        description="Every action reads any valid MCAP file, not only runbot's, and checks "
        "its CRCs. Exit 3 for a file that is not MCAP, is damaged or (info) unfinished; 2 for "
        "an input that is not a regular file (a FIFO, a device).")
    actions = logp.add_subparsers(dest="action", required=True, metavar="ACTION")

    info = actions.add_parser("info", help="what is in a log, as `mcap info`",
                              description="Size, time range, compression and chunking, per "
                              "topic count, rate and schema, attachments, metadata, and for a "
                              "runbot log the run's outcome and faults.")
    info.add_argument("file", type=Path, help="the MCAP file")
    info.add_argument("--json", action="store_true", help="one JSON object, for scripts")
    add_max_chunk(info)
    info.set_defaults(func=info_command)

    cat = actions.add_parser("cat", help="messages as JSON lines, as `mcap cat --json`",
                             description="One JSON object per message: topic, sequence, "
                             "log_time and publish_time (integer ns), data (decoded JSON, or "
                             "data_base64 for other encodings). --start/--end are seconds "
                             "after the first message of the chosen topics.")
    _selection(cat)
    cat.add_argument("--fields", metavar="A.B,C",
                     help="only these fields of each message's data (dots for nesting)")
    cat.set_defaults(func=cat_command)

    export = actions.add_parser("export", help="one topic's messages as CSV columns",
                                description="Flattens each JSON message into columns "
                                "(a.b.c; lists as a.0, a.1) for pandas or MATLAB; the first "
                                "columns are log_time_ns, publish_time_ns and t_s (seconds "
                                "after the first exported message, of --clock). Streams: "
                                "memory does not grow with the log; the CSV appears whole "
                                "or not at all (none for an unfinished or damaged log: "
                                "recover it first).")
    export.add_argument("file", type=Path, help="the MCAP file")
    export.add_argument("-o", "--out", "--csv", dest="out", type=Path, required=True,
                        metavar="CSV", help="the CSV file to write")
    export.add_argument("--topic", default="/runbot/tick",
                        help="the topic to export (default /runbot/tick)")
    export.add_argument("--fields", metavar="A.B,C", help="only these columns")
    _window(export)
    add_max_chunk(export)
    export.set_defaults(func=export_command)
    _register_merge_recover(actions)
    _register_list(actions)
    _register_play_plot(actions)


def _register_play_plot(actions: Any) -> None:
    play = actions.add_parser(
        "play", help="serve a log to Foxglove in its own time, as a live run was",
        description="Starts the live view (as runbot run --live does), waits for a Foxglove "
        "client to subscribe (Open connection, ws://HOST:PORT), then sends the log's messages "
        "each at its logged time, --speed times real time. Messages keep their log times (a "
        "simulated run's simulated time), so played simulated runs line up. A played run "
        "offers no parameters or services. Ends after the last message (with --hold, on "
        "Ctrl-C).")
    play.add_argument("file", type=given_path, help="the MCAP file")
    play.add_argument("--speed", type=number(0.01, 1000.0), default=1.0, metavar="X",
                      help="times real time (default 1; 0.5 is slow motion)")
    play.add_argument("--live", default=None, metavar="[HOST:]PORT",
                      help="where to serve (default 127.0.0.1:8765; only loopback unless a "
                      "host is given)")
    play.add_argument("--no-wait", action="store_true",
                      help="start at once, not when a client has subscribed")
    play.add_argument("--hold", action="store_true",
                      help="keep serving after the last message, until Ctrl-C")
    _window(play, clock=False)
    add_max_chunk(play)
    play.set_defaults(func=play_command)

    plot = actions.add_parser(
        "plot", help="draw a log as the Foxglove layout's panels, to a PNG",
        description="One row per panel of the shipped Foxglove layout: hip and knee angles "
        "against their motor commands and the gait's reflex angles, the UBC commanded and "
        "(simulator) true, a_AS against a_IM, the error and N_UBC, foot contacts, loop "
        "lateness; faults, notes and changes marked. A long log is thinned to 20 000 points "
        "a line. An unfinished or damaged log is drawn as far as it can be read, the "
        "problem named, exit 3.")
    plot.add_argument("file", type=given_path, help="the MCAP file")
    add_out(plot, "the PNG to write", required=True, metavar="PNG")
    _window(plot, clock=False)
    add_max_chunk(plot)
    plot.set_defaults(func=plot_command)


def _register_list(actions: Any) -> None:
    listing = actions.add_parser(
        "list", help="one line per log of a folder: start, duration, board, w, outcome, tags",
        description="Reads only each file's summary and metadata, never its messages, so a "
        "folder of a thousand runs lists in a moment. Rows are ordered by start time; an "
        "unfinished log is listed from its start metadata (no duration or outcome). A file "
        "that is not a readable log is named on stderr and the exit status is 3; the others "
        "are still listed.")
    listing.add_argument("paths", nargs="*", type=given_path, metavar="FOLDER|LOG",
                         help="folders (their *.mcap files) and log files (default: ./logs, "
                         "where runbot run writes without --log-dir)")
    listing.add_argument("-r", "--recursive", action="store_true",
                         help="look into the folders' subfolders too")
    listing.add_argument("--tag", type=tag, action="append", default=[], metavar="KEY=VALUE",
                         help="only runs with this tag (repeatable: every one must match)")
    listing.add_argument("--since", metavar="WHEN",
                         help="only runs that started at or after WHEN (ISO date or date and "
                         "time, UTC unless it says otherwise)")
    listing.add_argument("--until", metavar="WHEN",
                         help="only runs that started at or before the end of WHEN (a date: "
                         "that whole day; a time to the minute: that whole minute)")
    listing.add_argument("--json", action="store_true", help="one JSON object per line")
    add_max_chunk(listing)
    listing.set_defaults(func=list_command)


def _register_merge_recover(actions: Any) -> None:
    merge = actions.add_parser("merge", help="join the parts of a rotated run, in order",
                               description="Writes one finished file with every message of "
                               "the parts in the order given (run-…mcap, run-…-001.mcap, …), "
                               "schemas and channels matched, metadata and attachments once. "
                               "Parts of different runs (by the run id in their metadata, or "
                               "for older logs their start metadata) are refused (exit 2) "
                               "unless --force.")
    merge.add_argument("parts", nargs="+", type=Path, metavar="PART",
                       help="the parts, first to last")
    add_out(merge, "the merged file", required=True, metavar="MCAP")
    merge.add_argument("--force", action="store_true",
                       help="merge files of different runs too")
    add_max_chunk(merge)
    merge.set_defaults(func=merge_command)

    recover = actions.add_parser("recover", help="rebuild an unfinished or damaged log",
                                 description="A linear scan keeps every message of every "
                                 "chunk whose CRC is right and writes a new, finished file. "
                                 "Every chunk or record it could not read is listed (byte "
                                 "offset and reason); exit 1 when anything was lost, unless "
                                 "--allow-loss.")
    recover.add_argument("file", type=Path, help="the MCAP file")
    add_out(recover, "output (default F.recovered.mcap)", metavar="MCAP")
    recover.add_argument("--allow-loss", action="store_true",
                         help="exit 0 even when chunks or records could not be read")
    add_max_chunk(recover)
    recover.set_defaults(func=recover_command)


def add_max_chunk(parser: argparse.ArgumentParser) -> None:
    """``--max-chunk-mb``: the reader's bound on a record or a decompressed chunk."""
    parser.add_argument("--max-chunk-mb", type=number(0.001, 2.0**20), metavar="MIB",
                        default=DEFAULT_MAX_CHUNK_MB,
                        help="refuse a record, or a chunk once decompressed, bigger than "
                        f"this (default {DEFAULT_MAX_CHUNK_MB} MiB; runbot's chunks are "
                        "64 KiB)")


def max_bytes(args: argparse.Namespace) -> int:
    return round(args.max_chunk_mb * 2**20)


MAX_WINDOW_S = 1e9
"""The largest --start/--end (about 32 years): past it, seconds would not fit nanoseconds."""


def _window(parser: argparse.ArgumentParser, clock: bool = True) -> None:
    parser.add_argument("--start", "--from", dest="start", type=number(0.0, MAX_WINDOW_S),
                        metavar="S", help="seconds after the first message of the chosen "
                        "topics")
    parser.add_argument("--end", "--to", dest="end", type=number(0.0, MAX_WINDOW_S),
                        metavar="S", help="seconds after the first message of the chosen "
                        "topics (after --start)")
    if not clock:
        return
    parser.add_argument("--clock", choices=("log", "publish"), default="log",
                        help="which time --start/--end count: log (when recorded, default) or "
                        "publish (a runbot log's board sample time: simulated time in a "
                        "lockstep sim log)")


def _selection(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="the MCAP file")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    _window(parser)
    add_max_chunk(parser)


def check_window(args: argparse.Namespace) -> None:
    """--end after --start, where both are given."""
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise ConfigError(f"--end/--to {args.end:g} is not after --start/--from {args.start:g}")


def _fields(text: str | None) -> list[list[str]] | None:
    if text is None:
        return None
    fields = [f.strip().split(".") for f in text.split(",") if f.strip()]
    if not fields:
        raise ConfigError(f"--fields {text!r} names no field")
    return fields


def _problem(path: Path, problem: str | None) -> int:
    if problem:
        log.error(printable(f"{path}: {problem}"))
        return EXIT_BOARD
    return 0


def _when(ns: int | None) -> str:
    if ns is None:
        return "–"
    return datetime.fromtimestamp(ns / 1e9, UTC).strftime("%Y-%m-%d %H:%M:%S.%f UTC")


def _bytes(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return str(n)


def info_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import describe

    info = describe(args.file, max_bytes(args))
    if args.json:  # JSON escapes every control character itself
        print(strict_json(info, indent=1))
    else:
        print("\n".join(info_lines(info)))
    return _problem(args.file, info["problem"])


def _record_lines(info: dict[str, Any]) -> list[str]:
    """The run's time base, note and tags, and its provenance, where the log has them."""
    p, lines = printable, []
    clock = section(info, "time")
    if clock:
        lines.append(f"time base:   {p(clock.get('base'))}" + (
            f", from {p(clock.get('epoch_utc'))}" if clock.get("base") == "simulated" else ""))
    run, tags = section(info, "run"), section(info.get("run"), "tags")
    if run.get("note") or tags:
        lines.append(f"note, tags:  {p(run.get('note') or '–')}; "
                     + (" ".join(f"{p(k)}={p(v)}" for k, v in sorted(tags.items())) or "–"))
    record = section(info, "provenance")
    if record:
        package, host = section(record, "package"), section(record, "host")
        deps = section(record, "dependencies")
        lines += [
            f"made by:     {p(package.get('name'))} {p(package.get('version'))}"
            + (f" (commit {p(package.get('git_commit'))})" if package.get("git_commit") else ""),
            f"command:     {p(record.get('command'))}",
            f"on:          {p(host.get('name'))}, {p(record.get('created_utc'))}; run "
            f"{p(record.get('run_id'))}",
            "with:        " + ", ".join(f"{p(k)} {p(v)}" for k, v in sorted(deps.items())),
        ]
        for role, item in sorted(section(record, "files").items()):
            if isinstance(item, dict):
                lines.append(f"  {p(role):<11} {p(item.get('path'))} sha256 "
                             f"{p(str(item.get('sha256'))[:16])}…")
    return lines


def info_lines(info: dict[str, Any]) -> list[str]:
    """``log info``'s table; every text from the file through :func:`printable`."""
    p = printable
    lines = [
        f"file:        {p(info['file'])}",
        f"library:     {p(info.get('library') or '–')} (profile {p(info.get('profile') or '–')})",
        f"size:        {_bytes(info['bytes'])}",
        f"state:       {info['status']}" + (f" — {p(info['problem'])}" if info["problem"]
                                            else ""),
        f"start:       {_when(info['start_ns'])}",
        f"end:         {_when(info['end_ns'])}",
        f"duration:    {info['duration_s']:.3f} s",
        f"chunks:      {info['chunks']}"
        + (f" ({', '.join(info['compression'])}; {_bytes(info['chunk_bytes'])} stored, "
           f"{_bytes(info['uncompressed_bytes'])} uncompressed)" if info["chunks"]
           else " (messages outside chunks)"),
        "topics:",
    ]
    topics = {p(topic): t for topic, t in info["topics"].items()}
    width = max((len(t) for t in topics), default=5)
    for topic, t in sorted(topics.items()):
        rate = f"{t['rate_hz']:8.2f} Hz" if t["rate_hz"] else "        –   "
        schema = p(t["schema"] or "(schemaless)")
        lines.append(f"  {topic:<{width}}  {t['messages']:>8} msgs  {rate}  {schema} "
                     f"[{p(t['encoding'])}]")
    names = ", ".join(p(a["name"]) for a in info["attachments"])
    lines.append(f"attachments: {names or '–'}")
    lines.append(f"metadata:    {', '.join(p(m) for m in info['metadata']) or '–'}")
    lines += _record_lines(info)
    if info["runbot_log"]:
        lines.append(f"outcome:     {p(info['outcome'] or '–')}")
        lines.append("faults:      " + ("\n             ".join(p(f) for f in info["faults"])
                                        or "none"))
    else:
        lines.append("runbot log:  no (no /runbot/tick topic): shown as an MCAP file")
    return lines


def _decoded(message: Any, warned: set[str]) -> tuple[str, Any]:
    """A message's data as JSON, or as base64 when it is not JSON (or nests too deeply to
    print as JSON: a warning says so, once per topic)."""
    from runbot_hw.recording.reader import json_message

    if message.encoding == "json":
        try:
            return "data", json_message(message.data)
        except ValueError as exc:
            if message.topic not in warned:
                warned.add(message.topic)
                log.warning(printable(f"{message.topic} message at log time "
                                      f"{message.log_ns}: {exc}: printed as data_base64 "
                                      "(and any more like it on this topic)"))
    return "data_base64", base64.b64encode(message.data).decode("ascii")


def cat_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import ScanState, messages, pick

    check_window(args)
    fields = _fields(args.fields)
    state = ScanState(limit=max_bytes(args))
    out = sys.stdout
    warned: set[str] = set()
    for m in messages(args.file, set(args.topics) if args.topics else None, args.start,
                      args.end, state, args.clock):
        key, data = _decoded(m, warned)
        if fields is not None and key == "data":
            data = pick(data, fields)
        out.write(strict_json({"topic": m.topic, "sequence": m.sequence,
                               "log_time": m.log_ns, "publish_time": m.publish_ns,
                               key: data}) + "\n")
    out.flush()  # a closed pipe (`| head`) raises here or above; main ends quietly
    return _problem(args.file, state.problem)


class CsvRows:
    """CSV rows written as they come, so memory does not grow with the log.

    Columns are in the order they first appear. The file starts with the first row's
    columns as its header; when a later row brings a new column (it goes last), the file is
    written again at the end with the whole header and the earlier rows padded. A runbot
    topic's columns never change, so that second pass is for other tools' logs."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: TextIO = path.open("x", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file)
        self.columns: dict[str, int] = {}
        self._header = 0
        self.rows = 0

    def add(self, row: dict[str, Any]) -> None:
        for key in row:
            self.columns.setdefault(key, len(self.columns))
        if self.rows == 0:
            self._header = len(self.columns)
            self._writer.writerow(list(self.columns))
        values: list[Any] = [""] * len(self.columns)
        for key, value in row.items():
            values[self.columns[key]] = value
        self._writer.writerow(values)
        self.rows += 1

    def finish(self) -> Path:
        """Close the file; the path of the finished CSV."""
        self._file.close()
        if len(self.columns) == self._header:
            return self.path
        whole = self.path.with_name(self.path.name + ".whole")
        width = len(self.columns)
        with self.path.open(newline="", encoding="utf-8") as src, \
                whole.open("x", newline="", encoding="utf-8") as dst:
            rows, writer = csv.reader(src), csv.writer(dst)
            next(rows)
            writer.writerow(list(self.columns))
            for values in rows:
                writer.writerow(values + [""] * (width - len(values)))
        return whole


def export_command(args: argparse.Namespace) -> int:
    from runbot_hw.output_files import replacing
    from runbot_hw.recording.reader import ScanState, require_complete

    check_window(args)
    check_output(args.out, "log export", args.file)
    state = ScanState(limit=max_bytes(args))
    with replacing(args.out) as partial:
        rows = CsvRows(partial)
        _export_rows(args, state, rows)
        require_complete(state, args.file)  # else no CSV: a part of a run passing for all
        if not rows.rows:
            raise ConfigError(f"{args.file}: no messages on {args.topic} in that time range")
        rows.finish().replace(partial)
    print(printable(f"{rows.rows} rows × {len(rows.columns)} columns: {args.out}"))
    return 0


def _export_rows(args: argparse.Namespace, state: Any, rows: CsvRows) -> None:
    from runbot_hw.recording.reader import flatten, json_message, messages, pick

    fields = _fields(args.fields)
    first = None
    for m in messages(args.file, {args.topic}, args.start, args.end, state, args.clock):
        try:
            data = json_message(m.data)
        except ValueError as exc:
            raise ConfigError(f"{args.file}: {args.topic} message at log time {m.log_ns} is "
                              f"not JSON ({m.encoding}: {exc}); `runbot log cat` prints it "
                              "as base64") from None
        t = m.publish_ns if args.clock == "publish" else m.log_ns
        first = t if first is None else first
        rows.add({"log_time_ns": m.log_ns, "publish_time_ns": m.publish_ns,
                  "t_s": (t - first) / 1e9,
                  **(pick(data, fields) if fields is not None else flatten(data))})


def _log_files(paths: list[Path], recursive: bool) -> list[Path]:
    """The logs the paths name (a folder: its *.mcap files), each once however often it is
    named (``logs logs/run.mcap`` lists run.mcap once)."""
    files: dict[Path, Path] = {}
    for path in paths or [Path("logs")]:
        if path.is_dir():
            found = sorted(path.rglob("*.mcap") if recursive else path.glob("*.mcap"))
        elif path.exists() or path.is_symlink():
            found = [path]
        else:
            raise ConfigError(f"{path}: no such folder or log")
        for file in found:
            files.setdefault(Path(os.path.realpath(file)), file)
    return list(files.values())


def list_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.catalog import catalog, parse_time, table

    since = parse_time(args.since, "--since") if args.since is not None else None
    until = parse_time(args.until, "--until", end=True) if args.until is not None else None
    if since is not None and until is not None and until < since:
        raise ConfigError(f"--until {args.until} is before --since {args.since}")
    rows, problems = catalog(_log_files(args.paths, args.recursive), dict(args.tag), since,
                             until, max_bytes(args))
    for problem in problems:
        log.error("%s", printable(problem))
    if args.json:
        for row in rows:
            print(strict_json(row.as_dict()))
    else:
        print("\n".join(table(rows)) if rows else "no logs match", flush=True)
    return EXIT_BOARD if problems else 0


def play_command(args: argparse.Namespace) -> int:
    from runbot_hw.live.playback import MAX_GAP_S, play, wait_for_client
    from runbot_hw.live.view import DEFAULT_ADDRESS, LiveView, parse_address
    from runbot_hw.progress import Progress
    from runbot_hw.recording.reader import check_mcap, summary_parts

    check_window(args)
    check_mcap(args.file)
    parts = summary_parts(args.file, max_bytes(args))
    total = (parts[1].message_end_time - parts[1].message_start_time) / 1e9 if parts else 0.0
    total = min(total, args.end or total) - (args.start or 0.0)
    view = LiveView(parse_address(DEFAULT_ADDRESS if args.live is None else args.live),
                    name=args.file.name)
    bar = Progress(f"playing {args.file.name}")
    try:
        address = view.url
        if not args.no_wait:
            wait_for_client(view, lambda: log.warning(
                f"serving {printable(args.file)} on {address}: waiting for a Foxglove client "
                "(Open connection)"))
        played, state = play(args.file, view, args.speed, args.start, args.end,
                             max_bytes(args),
                             lambda s: bar.update(round(s), max(round(total), 1), f"{s:.1f} s"))
        if not (played.sent or played.skipped or played.lost) and state.problem is None:
            window = (f" from {args.start or 0:g} s to "
                      f"{'its end' if args.end is None else f'{args.end:g} s'}")
            raise LogError(f"{printable(args.file)}: no message{window} to play (a window "
                           "past the log's end?)")
        print(f"played {played.log_s:.1f} s of log ({played.sent} messages) on {address}"
              + (f"; {played.skipped} skipped (topics the live view does not serve, or not "
                 "JSON)" if played.skipped else "")
              + (f"; {played.gaps} gaps longer than {MAX_GAP_S:g} s shortened to it"
                 if played.gaps else "")
              + (f"; {played.lost} the server could not take" if played.lost else ""))
        while args.hold:
            time.sleep(1.0)
    finally:
        view.close()
    return _problem(args.file, state.problem)


def plot_command(args: argparse.Namespace) -> int:
    from runbot_hw.offline.log_plot import plot_log
    from runbot_hw.provenance import begin_outputs
    from runbot_hw.recording.reader import check_mcap

    check_window(args)
    check_output(args.out, "log plot", args.file, png=True)
    check_mcap(args.file)  # a FIFO or device refused before anything reads it
    begin_outputs({"log": args.file})  # the PNG's provenance names the log it drew
    out, state = plot_log(args.file, args.out, args.start, args.end, max_bytes(args))
    print(f"plot: {printable(out)}")
    return _problem(args.file, state.problem)


def merge_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import merge

    result = merge(args.parts, args.out, force=args.force, limit=max_bytes(args))
    print(printable(f"{result.messages} messages from {len(args.parts)} part(s) into "
                    f"{args.out}"))
    return 0


def recover_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import recover

    out = args.out or args.file.with_suffix(".recovered.mcap")
    result = recover(args.file, out, max_bytes(args))
    print(printable(f"{result.messages} messages recovered into {out}"))
    for loss in result.losses:
        log.warning(printable(f"{args.file}: not read: {loss}"))
    if not result.losses:
        if result.status != "complete":
            log.warning(printable(f"{args.file}: {result.problem}; nothing in the file was "
                                  "lost"))
        return 0
    what = (f"{result.status}: {len(result.losses)} part(s) of the file could not be read "
            "(listed above)")
    if args.allow_loss:
        log.warning(printable(f"{args.file}: {what}; accepted (--allow-loss)"))
        return 0
    log.error(printable(f"{args.file}: {what}, their messages are lost; --allow-loss "
                        "accepts that"))
    return EXIT_FAULT
