"""The log list: one row per log of a folder (start, duration, board, track, w, outcome, tags,
note), read from each file's summary and metadata only, never its messages, so that a folder
of a thousand runs lists in a moment. A log without a usable summary (unfinished) is listed
from its start metadata, without duration or outcome.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from runbot_hw.errors import ConfigError, LogError
from runbot_hw.json_limits import section
from runbot_hw.recording.reader import (
    DAMAGED,
    MAX_RECORD_BYTES,
    ScanState,
    start_metadata,
    summary_parts,
)
from runbot_hw.terminal import printable


@dataclass
class Entry:
    """One log as the list shows it."""

    path: str
    start: str | None
    """When the run began (UTC, ISO 8601), from its provenance."""
    duration_s: float | None
    board: str | None
    track: str | None
    w: float | None
    outcome: str | None
    tags: dict[str, str] = field(default_factory=dict)
    note: str | None = None
    complete: bool = True

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _text(value: Any) -> str | None:
    return None if value is None else str(value)


def _number(value: Any) -> float | None:
    """A finite number, else None (a log's JSON is not trusted: a bool, a string, an integer
    too big for a float, NaN)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _moment(value: Any) -> datetime | None:
    """An ISO 8601 time as an aware UTC datetime (one without a zone is taken as UTC), else
    None."""
    if not isinstance(value, str):
        return None
    try:
        moment = datetime.fromisoformat(value)
        return (moment if moment.tzinfo else moment.replace(tzinfo=UTC)).astimezone(UTC)
    except (ValueError, OverflowError):  # OverflowError: a zone that moves it past year 1 or 9999
        return None


def _start_only(path: Path, limit: int) -> dict[str, Any]:
    """The start metadata of a log without a usable summary; LogError when the scan to its
    first message finds damage (an unfinished end is what such a log is expected to have)."""
    state = ScanState(limit=limit)
    metadata = start_metadata(path, limit, state)
    if state.status == DAMAGED:
        raise LogError(f"{path}: {state.problem}")
    return metadata


def entry(path: Path, limit: int = MAX_RECORD_BYTES) -> Entry:
    """One log's row; LogError for a file that is not a readable log."""
    summary = summary_parts(path, limit, need_metadata=False)
    if summary is not None:
        metadata, stats = summary[0] or _start_only(path, limit), summary[1]
    else:
        metadata, stats = _start_only(path, limit), None

    board, trial, result, run, provenance = (
        section(metadata, key) for key in ("board", "trial", "result", "run", "provenance"))
    duration = None
    if stats is not None and stats.message_count:
        duration = (stats.message_end_time - stats.message_start_time) / 1e9
    tags = section(run, "tags")
    start = _moment(provenance.get("created_utc"))
    return Entry(
        path=str(path), start=start.isoformat() if start else None, duration_s=duration,
        board=_text(board.get("scheme")), track=_text(trial.get("track") or board.get("track")),
        w=_number(section(metadata, "controller").get("w")),
        outcome=_text(result.get("outcome")), tags={str(k): str(v) for k, v in tags.items()},
        note=_text(run.get("note")), complete=summary is not None)


def matches(e: Entry, tags: Mapping[str, str], since: datetime | None,
            until: datetime | None) -> bool:
    """Whether a row has every tag and started inside [since, until] (a row whose start is
    unknown is outside every time filter)."""
    if any(e.tags.get(k) != v for k, v in tags.items()):
        return False
    if since is None and until is None:
        return True
    start = _moment(e.start)
    if start is None:
        return False
    return (since is None or start >= since) and (until is None or start <= until)


def catalog(paths: Iterable[Path], tags: Mapping[str, str] | None = None,
            since: datetime | None = None, until: datetime | None = None,
            limit: int = MAX_RECORD_BYTES) -> tuple[list[Entry], list[str]]:
    """The rows of the logs that match, by start time, and one line for each file that
    could not be read (listed, not fatal)."""
    rows, problems = [], []
    for path in paths:
        try:
            row = entry(path, limit)
        except (LogError, ConfigError, OSError, ValueError) as exc:
            text = str(exc)
            problems.append(text if text.startswith(str(path)) else f"{path}: {text}")
            continue
        if matches(row, tags or {}, since, until):
            rows.append(row)
    rows.sort(key=lambda r: (r.start or "", r.path))
    return rows, problems


_PRECISION = re.compile(r"\d{4}-\d{2}-\d{2}(?:[T ](\d{2})(?::(\d{2})(?::(\d{2})([.,]\d+)?)?)?)?")
"""A date, and the hours, minutes, seconds and fraction it goes on to give."""


def _end_of(text: str, moment: datetime) -> datetime:
    """The last instant of the day, hour, minute or second ``text`` names (itself when it
    gives a fraction of a second or is in a form this does not know)."""
    given = _PRECISION.match(text)
    if given is None or given.group(4) or not re.fullmatch(r"(Z|[+-]\d{2}(:?\d{2})?)?",
                                                           text[given.end():]):
        return moment
    span = (timedelta(days=1), timedelta(hours=1), timedelta(minutes=1),
            timedelta(seconds=1))[sum(g is not None for g in given.groups()[:3])]
    try:
        return moment + span - timedelta(microseconds=1)
    except OverflowError:
        return datetime.max.replace(tzinfo=UTC)


def parse_time(text: str, option: str, end: bool = False) -> datetime:
    """An ISO date or date and time (UTC unless it says otherwise), for --since/--until. With
    ``end`` (--until) the moment is the end of what the text names: a date the last instant
    of that day, a time to the minute the last instant of that minute, so that ``--since D
    --until D`` is the whole of day D."""
    moment = _moment(text)
    if moment is None:
        raise ConfigError(f"{option} {text!r}: want a date or date and time, e.g. 2026-12-22 "
                          "or 2026-12-22T14:30")
    if end:
        moment = _end_of(text, moment)
    return moment


def table(rows: Sequence[Entry]) -> list[str]:
    """The rows as aligned lines a person reads."""
    lines, p = [], printable
    for r in rows:
        start = (r.start or "?")[:19].replace("T", " ")
        length = "?" if r.duration_s is None else f"{r.duration_s:7.1f} s"
        where = (r.board or "?") + (f":{r.track}" if r.track else "")
        w = "w ?" if r.w is None else f"w {r.w:g}"
        tags = " ".join(f"{k}={v}" for k, v in sorted(r.tags.items()))
        outcome = r.outcome or ("unfinished" if not r.complete else "?")
        parts = [p(start), length, p(where), w, p(outcome), p(tags),
                 f'"{p(r.note)}"' if r.note else "", p(Path(r.path).name)]
        lines.append("  ".join(p for p in parts if p))
    return lines
