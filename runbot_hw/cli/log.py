"""``runbot log``: inspect, print, export, join and repair MCAP logs (ours or anyone's)."""

from __future__ import annotations

import argparse
import base64
import csv
import json
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import EXIT_BOARD, add_out, check_output, log, number
from runbot_hw.errors import ConfigError


def register(sub: Any) -> None:
    logp = sub.add_parser(
        "log", help="inspect, print, export, join or repair MCAP logs",
        description="Every action reads any valid MCAP file, not only runbot's, and checks "
        "its CRCs. Exit 3 for a file that is not MCAP, is damaged or (info) unfinished.")
    actions = logp.add_subparsers(dest="action", required=True, metavar="ACTION")

    info = actions.add_parser("info", help="what is in a log, as `mcap info`",
                              description="Size, time range, compression and chunking, per "
                              "topic count, rate and schema, attachments, metadata, and for a "
                              "runbot log the run's outcome and faults.")
    info.add_argument("file", type=Path, help="the MCAP file")
    info.add_argument("--json", action="store_true", help="one JSON object, for scripts")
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
                                "after the first exported message, of --clock).")
    export.add_argument("file", type=Path, help="the MCAP file")
    export.add_argument("-o", "--out", "--csv", dest="out", type=Path, required=True,
                        metavar="CSV", help="the CSV file to write")
    export.add_argument("--topic", default="/runbot/tick",
                        help="the topic to export (default /runbot/tick)")
    export.add_argument("--fields", metavar="A.B,C", help="only these columns")
    _window(export)
    export.set_defaults(func=export_command)

    merge = actions.add_parser("merge", help="join the parts of a rotated run, in order",
                               description="Writes one finished file with every message of "
                               "the parts in the order given (run-…mcap, run-…-001.mcap, …), "
                               "schemas and channels matched, metadata and attachments once.")
    merge.add_argument("parts", nargs="+", type=Path, metavar="PART",
                       help="the parts, first to last")
    add_out(merge, "the merged file", required=True, metavar="MCAP")
    merge.set_defaults(func=merge_command)

    recover = actions.add_parser("recover", help="rebuild an unfinished or damaged log",
                                 description="A linear scan keeps every message of every "
                                 "chunk whose CRC is right and writes a new, finished file. "
                                 "Exit 3 when damage (not only an unfinished end) cost "
                                 "messages.")
    recover.add_argument("file", type=Path, help="the MCAP file")
    add_out(recover, "output (default F.recovered.mcap)", metavar="MCAP")
    recover.set_defaults(func=recover_command)


def _window(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--start", type=number(0.0), metavar="S",
                        help="seconds after the first message of the chosen topics")
    parser.add_argument("--end", type=number(0.0), metavar="S",
                        help="seconds after the first message of the chosen topics")
    parser.add_argument("--clock", choices=("log", "publish"), default="log",
                        help="which time --start/--end count: log (when recorded, default) or "
                        "publish (a runbot log's board sample time: simulated time in a "
                        "lockstep sim log)")


def _selection(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="the MCAP file")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    _window(parser)


def _fields(text: str | None) -> list[list[str]] | None:
    if text is None:
        return None
    fields = [f.strip().split(".") for f in text.split(",") if f.strip()]
    if not fields:
        raise ConfigError(f"--fields {text!r} names no field")
    return fields


def _problem(path: Path, problem: str | None) -> int:
    if problem:
        log.error(f"{path}: {problem}")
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

    info = describe(args.file)
    if args.json:
        print(json.dumps(info, indent=1))
        return _problem(args.file, info["problem"])
    lines = [
        f"file:        {info['file']}",
        f"library:     {info.get('library') or '–'} (profile {info.get('profile') or '–'})",
        f"size:        {_bytes(info['bytes'])}",
        f"state:       {info['status']}" + (f" — {info['problem']}" if info["problem"] else ""),
        f"start:       {_when(info['start_ns'])}",
        f"end:         {_when(info['end_ns'])}",
        f"duration:    {info['duration_s']:.3f} s",
        f"chunks:      {info['chunks']}"
        + (f" ({', '.join(info['compression'])}; {_bytes(info['chunk_bytes'])} stored, "
           f"{_bytes(info['uncompressed_bytes'])} uncompressed)" if info["chunks"]
           else " (messages outside chunks)"),
        "topics:",
    ]
    width = max((len(t) for t in info["topics"]), default=5)
    for topic, t in sorted(info["topics"].items()):
        rate = f"{t['rate_hz']:8.2f} Hz" if t["rate_hz"] else "        –   "
        schema = t["schema"] or "(schemaless)"
        lines.append(f"  {topic:<{width}}  {t['messages']:>8} msgs  {rate}  {schema} "
                     f"[{t['encoding']}]")
    lines.append(f"attachments: {', '.join(a['name'] for a in info['attachments']) or '–'}")
    lines.append(f"metadata:    {', '.join(info['metadata']) or '–'}")
    if info["runbot_log"]:
        lines.append(f"outcome:     {info['outcome'] or '–'}")
        lines.append("faults:      " + ("\n             ".join(info["faults"]) or "none"))
    else:
        lines.append("runbot log:  no (no /runbot/tick topic): shown as an MCAP file")
    print("\n".join(lines))
    return _problem(args.file, info["problem"])


def _decoded(message: Any) -> tuple[str, Any]:
    if message.encoding == "json":
        try:
            return "data", json.loads(message.data)
        except ValueError:
            pass
    return "data_base64", base64.b64encode(message.data).decode("ascii")


def cat_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import ScanState, messages, pick

    fields = _fields(args.fields)
    state = ScanState()
    out = sys.stdout
    try:
        for m in messages(args.file, set(args.topics) if args.topics else None, args.start,
                          args.end, state, args.clock):
            key, data = _decoded(m)
            if fields is not None and key == "data":
                data = pick(data, fields)
            out.write(json.dumps({"topic": m.topic, "sequence": m.sequence,
                                  "log_time": m.log_ns, "publish_time": m.publish_ns,
                                  key: data}) + "\n")
        out.flush()
    except BrokenPipeError:  # `| head`: the reader has what it wanted
        sys.stdout = None  # type: ignore[assignment]
        return 0
    return _problem(args.file, state.problem)


def export_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import ScanState, flatten, messages, pick

    check_output(args.out, "log export", args.file)
    fields = _fields(args.fields)
    state = ScanState()
    rows: list[dict[str, Any]] = []
    columns: dict[str, None] = {}
    first = None
    for m in messages(args.file, {args.topic}, args.start, args.end, state, args.clock):
        try:
            data = json.loads(m.data)
        except ValueError:
            raise ConfigError(f"{args.file}: {args.topic} is not JSON ({m.encoding}); "
                              "`runbot log cat` prints it as base64") from None
        t = m.publish_ns if args.clock == "publish" else m.log_ns
        first = t if first is None else first
        row = {"log_time_ns": m.log_ns, "publish_time_ns": m.publish_ns, "t_s": (t - first) / 1e9,
               **(pick(data, fields) if fields is not None else flatten(data))}
        columns.update(dict.fromkeys(row))
        rows.append(row)
    if not rows:
        raise ConfigError(f"{args.file}: no messages on {args.topic} in that time range")
    with args.out.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns), restval="")
        writer.writeheader()
        writer.writerows(rows)
    print(f"{len(rows)} rows × {len(columns)} columns: {args.out}")
    return _problem(args.file, state.problem)


def merge_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import merge

    result = merge(args.parts, args.out)
    print(f"{result.messages} messages from {len(args.parts)} part(s) into {args.out}")
    return 0


def recover_command(args: argparse.Namespace) -> int:
    from runbot_hw.recording.reader import recover

    out = args.out or args.file.with_suffix(".recovered.mcap")
    result = recover(args.file, out)
    print(f"{result.messages} messages recovered into {out}")
    if result.status == "unfinished":
        log.warning(f"{args.file}: {result.problem}: the last, unfinished chunk is lost")
    elif result.status == "damaged":
        log.error(f"{args.file}: {result.problem}; {result.chunks_skipped} chunk(s) skipped, "
                  "their messages are lost")
        return EXIT_BOARD
    return 0
