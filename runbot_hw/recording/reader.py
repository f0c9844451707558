"""Reading MCAP logs: ticks, events and metadata, from finished, unfinished or damaged files.

Every reader scans linearly and checks every CRC (chunks and the data section): a file whose
writer never called ``finish()`` gives every complete chunk and says it is unfinished; a
damaged one (a CRC, a chunk that does not decompress, a record that does not parse) says
where. A file that does not start with the MCAP magic is refused outright.
"""

from __future__ import annotations

import contextlib
import fcntl
import multiprocessing
import os
import signal
import threading
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import orjson
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk

from runbot_hw.errors import LogError
from runbot_hw.output_files import output_problem, replacing, same_file
from runbot_hw.recording.schemas import TICK_TOPIC, unflatten_metadata

MAGIC = b"\x89MCAP0\r\n"

COMPLETE, UNFINISHED, DAMAGED = "complete", "unfinished", "damaged"


@dataclass
class ScanState:
    """How far a linear scan got: ``complete`` (footer reached, every CRC right),
    ``unfinished`` (the file ends mid-record: a writer that was killed, or a truncated copy)
    or ``damaged`` (a CRC that does not match, a chunk that does not decompress, a record that
    does not parse); ``problem`` says what and where."""

    status: str = COMPLETE
    problem: str | None = None
    chunks_skipped: int = 0
    chunks: list[tuple[str, int, int]] = field(default_factory=list)
    """Each chunk read: (compression, stored bytes, uncompressed bytes)."""

    def fail(self, status: str, problem: str) -> None:
        if self.status == COMPLETE:
            self.status, self.problem = status, problem


@dataclass
class LogContents:
    """Decoded messages per topic, in file order, and the metadata records."""

    messages: dict[str, list[Any]] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    status: str = COMPLETE
    problem: str | None = None

    @property
    def complete(self) -> bool:
        return self.status == COMPLETE

    def topic(self, name: str) -> list[Any]:
        return self.messages.get(name, [])


def check_mcap(path: Path) -> int:
    """The file's size, or :class:`LogError` naming why it is no MCAP file at all."""
    try:
        if path.is_dir():
            raise LogError(f"{path}: is a directory, not an MCAP log")
        with path.open("rb") as f:
            head = f.read(len(MAGIC))
            size = os.fstat(f.fileno()).st_size
    except FileNotFoundError:
        raise LogError(f"{path}: no such log file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None
    if not head:
        raise LogError(f"{path}: empty file, not an MCAP log")
    if head != MAGIC[:len(head)] or len(head) < len(MAGIC):
        raise LogError(f"{path}: not an MCAP file (it starts with {head!r})")
    return size


def _records(path: Path, state: ScanState, skip_bad_chunks: bool = False) -> Iterator[Any]:
    """Every record in file order, chunks broken up with their CRCs checked. A problem ends
    the scan and is recorded in ``state``; with ``skip_bad_chunks`` a chunk that fails its
    CRC or does not decompress is skipped (and counted) instead, since its length is intact."""
    size = check_mcap(path)
    footer: Footer | None = None
    first = True
    with path.open("rb") as stream:
        stream.seek(len(MAGIC))
        opcode = stream.read(1)
        stream.seek(0)
        if opcode and opcode[0] != Opcode.HEADER:
            state.fail(DAMAGED, "not an MCAP log: no Header record after the magic")
            return
        reader = StreamReader(stream, skip_magic=False, emit_chunks=True, validate_crcs=True,
                              record_size_limit=size)
        try:
            for record in reader.records:
                first = False  # the opcode check above made it the Header
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as exc:  # CRC, zstd/lz4 and record errors alike
                        where = f"a chunk ending near byte {stream.tell()}"
                        if not skip_bad_chunks:
                            state.fail(DAMAGED, f"damaged: {where}: {_reason(exc)}")
                            return
                        state.chunks_skipped += 1
                        state.fail(DAMAGED, f"damaged: {where}: {_reason(exc)} (skipped)")
                        continue
                    state.chunks.append((record.compression, len(record.data),
                                         record.uncompressed_size))
                    yield from inner
                else:
                    if isinstance(record, Footer):
                        footer = record
                    yield record
            if footer is not None and footer.summary_crc and footer.summary_start:
                problem = _summary_crc_problem(stream, footer, size)
                if problem:
                    state.fail(DAMAGED, f"damaged: {problem}")
            if stream.read(1):
                state.fail(DAMAGED, f"damaged: bytes after the footer at byte "
                                    f"{stream.tell() - 1}")
        except Exception as exc:  # struct, CRC, magic or record-length errors
            if isinstance(exc, EndOfFile | EOFError | RecordLengthLimitExceeded) or \
                    stream.tell() >= size:  # a record that runs past the end of the file
                state.fail(UNFINISHED, f"unfinished: the file ends mid-record at byte {size} "
                                       "(a writer that was killed, or a truncated copy)")
            elif first:
                state.fail(DAMAGED, "not an MCAP log: no Header record after the magic")
            else:
                state.fail(DAMAGED, f"damaged near byte {stream.tell()}: {_reason(exc)}")


def _summary_crc_problem(stream: Any, footer: Footer, size: int) -> str | None:
    """The summary CRC covers the summary section up to the footer's summary_crc field, which
    StreamReader does not check (a flipped byte in a summary would pass unnoticed)."""
    end = size - len(MAGIC) - 4
    if not 0 < footer.summary_start <= end:
        return f"the footer's summary offset {footer.summary_start} lies outside the file"
    here = stream.tell()
    stream.seek(footer.summary_start)
    crc = zlib.crc32(stream.read(end - footer.summary_start))
    stream.seek(here)
    if crc != footer.summary_crc:
        return (f"the summary section fails its CRC (stored {footer.summary_crc:#010x}, "
                f"computed {crc:#010x})")
    return None


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text if isinstance(exc, McapError) else f"{type(exc).__name__}: {text}"


def _linear(path: Path, state: ScanState | None = None
            ) -> Iterator[Channel | Message | Metadata]:
    yield from (r for r in _records(path, state or ScanState())
                if isinstance(r, Channel | Message | Metadata))


def _metadata_value(record: Metadata) -> Any:
    """What the recorder stored (a flat map of JSON values, or older, the whole value as JSON
    under ``json``); a foreign file's metadata as its string map."""
    try:
        return unflatten_metadata(dict(record.metadata))
    except (ValueError, TypeError, AttributeError):
        return dict(record.metadata)


def _linear_messages(path: Path, topics: set[str] | None = None,
                     metadata: dict[str, Any] | None = None,
                     state: ScanState | None = None,
                     encodings: dict[str, str] | None = None) -> Iterator[tuple[str, bytes]]:
    """(topic, data) of every complete chunk's messages, in file order, by a linear scan;
    metadata records go into ``metadata`` when given, how far the scan got into ``state``,
    each topic's message encoding into ``encodings``."""
    channels: dict[int, str] = {}
    for record in _linear(path, state):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
            if encodings is not None:
                encodings.setdefault(record.topic, record.message_encoding)
        elif isinstance(record, Metadata):
            if metadata is not None:
                metadata[record.name] = _metadata_value(record)
        else:
            topic = channels.get(record.channel_id, "?")
            if topics is None or topic in topics:
                yield topic, record.data


Decoder = Callable[[bytes], Any]


def read_log(path: Path, topics: set[str] | None = None,
             decoders: Mapping[str, Decoder] | None = None, *,
             strict: bool = False, default: Decoder = orjson.loads) -> LogContents:
    """Read a whole log into memory (the logs of this project are minutes, not hours), by a
    linear scan that checks every CRC.

    Messages are decoded by ``decoders[topic]`` where given (e.g. a typed decoder that reads
    only the fields a caller needs), else by ``default`` (JSON) on JSON channels; messages of
    other encodings are kept as bytes. An unfinished or damaged file
    gives what was readable, with ``status`` and ``problem`` saying why it stopped; with
    ``strict`` it is a :class:`LogError` instead (replay and training need the whole run)."""
    decoding: dict[str, Decoder] = dict(decoders or {})
    out = LogContents()
    state = ScanState()
    encodings: dict[str, str] = {}
    for topic, data in _linear_messages(path, topics, out.metadata, state, encodings):
        decode = decoding.get(topic) or (default if encodings.get(topic) == "json" else bytes)
        try:
            out.messages.setdefault(topic, []).append(decode(data))
        except Exception as exc:  # foreign or damaged content: say which message
            n = len(out.messages[topic])
            raise LogError(f"{path}: message {n} on {topic} cannot be decoded: "
                           f"{_reason(exc)}") from None
    out.status, out.problem = state.status, state.problem
    if strict:
        require_complete(out, path)
    return out


def require_complete(log: LogContents, path: Path) -> None:
    """:class:`LogError` unless the log was read whole with every CRC right."""
    if not log.complete:
        raise LogError(f"{path}: {log.problem}; `runbot log recover {path}` rebuilds what is "
                       "readable")


def read_summary(path: Path) -> tuple[dict[str, Any], dict[str, int]] | None:
    """A finished log's metadata and message count per topic, from its summary; None when
    the file is unfinished (or has no statistics)."""
    try:
        check_mcap(path)
        with path.open("rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            counts: dict[str, int] = {}
            for channel_id, n in summary.statistics.channel_message_counts.items():
                topic = summary.channels[channel_id].topic
                counts[topic] = counts.get(topic, 0) + n
            if not summary.metadata_indexes:  # metadata may be there, unindexed: scan instead
                return None
            metadata = {m.name: _metadata_value(m) for m in reader.iter_metadata()}
            return metadata, counts
    except LogError:
        raise
    except Exception:  # no usable summary: the caller scans the file instead
        return None


PIPE_BYTES = 1 << 20
"""Pipe buffer asked for between the reader process and the replay: the reader can run this
far ahead while the replay computes (Linux's default of 64 KiB would stall it)."""


def _send_messages(path: Path, topics: list[str], conn: Any, batch: int, theirs: Any) -> None:
    """In the child: parse the log and send (topic, data) pairs in batches, then None.

    The parent owns Ctrl-C; a parent that stops reading closes the pipe, which ends this."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    theirs.close()  # the parent's end: else a parent that stops reading leaves a reader here
    with contextlib.suppress(OSError):  # F_SETPIPE_SZ: Linux; capped by fs/pipe-max-size
        fcntl.fcntl(conn.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    try:
        items: list[tuple[str, bytes]] = []
        state = ScanState()
        # File order, chunk by chunk: the seeking reader's iter_messages decompresses every
        # chunk before it yields the first message, which would leave nothing to overlap.
        for item in _linear_messages(path, set(topics), state=state):
            items.append(item)
            if len(items) >= batch:
                conn.send(items)
                items = []
        conn.send(items)
        if state.status != COMPLETE:
            conn.send(f"{path}: {state.problem}; `runbot log recover {path}` rebuilds what "
                      "is readable")
        conn.send(None)
    except OSError:  # the parent closed the pipe: nobody is reading any more
        pass
    except Exception as exc:  # the parent raises it
        with contextlib.suppress(OSError):
            conn.send(f"{path}: reading the log failed: {exc}")
    finally:
        conn.close()


def can_prefetch() -> bool:
    """Forking is safe only while this process runs a single thread (a CLI, not a daemon)."""
    return threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods()


def prefetched_messages(path: Path, topics: set[str],
                        batch: int = 64) -> Iterator[tuple[str, bytes]]:
    """(topic, data) of a finished log's messages in file order, parsed by a forked child.

    MCAP record parsing is pure Python and about a third of a replay; in a child process it
    runs on another core while the caller decodes and computes."""
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_send_messages, args=(path, sorted(topics), send, batch, receive),
                        name="mcap-reader", daemon=True)
    child.start()
    send.close()
    try:
        while True:
            try:
                items = receive.recv()
            except EOFError:
                raise LogError(f"{path}: the log reader process ended early") from None
            if items is None:
                return
            if isinstance(items, str):
                raise LogError(items)
            yield from items
    finally:
        receive.close()
        child.join(5.0)
        if child.is_alive():
            child.kill()
            child.join()


@dataclass
class Recovered:
    messages: int
    status: str
    problem: str | None
    out: Path
    chunks_skipped: int = 0


def recover(path: Path, out: Path) -> Recovered:
    """Rebuild a log by a linear scan: every message of every chunk whose CRC is right, the
    schemas, channels, metadata and attachments, into a new, finished file. For an unfinished
    file (the writer was killed) that loses only the last, unfinished chunk; for a damaged one
    the chunks that fail their CRC are skipped and counted.

    The output is written beside ``out`` and renamed into place when finished; it may not be
    the input."""
    check_mcap(path)
    if same_file(path, out):
        raise LogError(f"{out}: is the input log; pass another output")
    state = ScanState()
    count = _copy([path], out, "runbot_hw log recover", [state], skip_bad_chunks=True)
    return Recovered(count, state.status, state.problem, out, state.chunks_skipped)


class _Copier:
    """Copies records into a writer: schemas and channels matched by content (so the parts
    of one run share them), metadata and attachments of each name once."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.schema_ids: dict[tuple[str, str, bytes], int] = {}
        self.channel_ids: dict[tuple[str, str, int, tuple[tuple[str, str], ...]], int] = {}
        self.seen: set[tuple[str, str]] = set()
        self.messages = 0

    def copy(self, records: Iterator[Any]) -> None:
        w = self.writer
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for r in records:
            if isinstance(r, Schema):
                key = (r.name, r.encoding, bytes(r.data))
                if key not in self.schema_ids:
                    self.schema_ids[key] = w.register_schema(r.name, r.encoding, r.data)
                schemas[r.id] = self.schema_ids[key]
            elif isinstance(r, Channel) and r.id not in channels:
                ckey = (r.topic, r.message_encoding, schemas.get(r.schema_id, 0),
                        tuple(sorted(r.metadata.items())))
                if ckey not in self.channel_ids:
                    self.channel_ids[ckey] = w.register_channel(r.topic, r.message_encoding,
                                                                ckey[2], r.metadata)
                channels[r.id] = self.channel_ids[ckey]
            elif isinstance(r, Message) and r.channel_id in channels:
                w.add_message(channels[r.channel_id], r.log_time, r.data, r.publish_time,
                              r.sequence)
                self.messages += 1
            elif isinstance(r, Metadata) and r.name != "log_part" and \
                    ("metadata", r.name) not in self.seen:
                self.seen.add(("metadata", r.name))
                w.add_metadata(r.name, r.metadata)
            elif isinstance(r, Attachment) and ("attachment", r.name) not in self.seen:
                self.seen.add(("attachment", r.name))
                w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)


def _copy(sources: list[Path], out: Path, library: str, states: list[ScanState],
          skip_bad_chunks: bool = False, require_complete: bool = False) -> int:
    """Copy every readable record of ``sources`` into a new file ``out``, written beside it
    and renamed into place when finished; the message count."""
    from mcap.writer import CompressionType, Writer

    problem = output_problem(out)
    if problem:
        raise LogError(f"{out}: {problem}")
    try:
        with replacing(out) as partial, partial.open("wb") as dst:
            writer = Writer(dst, compression=CompressionType.ZSTD, enable_data_crcs=True)
            writer.start(profile="runbot", library=library)
            copier = _Copier(writer)
            for source, state in zip(sources, states):
                copier.copy(_records(source, state, skip_bad_chunks=skip_bad_chunks))
                if require_complete and state.status != COMPLETE:
                    raise LogError(f"{source}: {state.problem}; recover it first "
                                   f"(`runbot log recover {source}`)")
            writer.finish()
    except LogError:  # an OSError too: it already says what is wrong
        raise
    except OSError as exc:
        raise LogError(f"{out}: cannot write: {exc.strerror}") from None
    return copier.messages


# -- log tools: info, cat, export, merge ----------------------------------------------------

EVENT_TOPIC = "/runbot/events"


def describe(path: Path) -> dict[str, Any]:
    """What ``runbot log info`` shows, from one linear scan: size, time range, compression
    and chunking, per topic its count, rate, schema and encoding, attachments, metadata, and
    for a runbot log the run's outcome and faults. Times are integer nanoseconds."""
    state = ScanState()
    size = check_mcap(path)
    header: dict[str, str] = {}
    schemas: dict[int, tuple[str, str]] = {}
    channels: dict[int, dict[str, Any]] = {}
    attachments: list[dict[str, Any]] = []
    metadata: list[str] = []
    events: list[dict[str, Any]] = []
    first = last = None
    for r in _records(path, state):
        if isinstance(r, Header):
            header = {"profile": r.profile, "library": r.library}
        elif isinstance(r, Schema):
            schemas[r.id] = (r.name, r.encoding)
        elif isinstance(r, Channel) and r.id not in channels:
            name, encoding = schemas.get(r.schema_id, ("", ""))
            channels[r.id] = {"topic": r.topic, "encoding": r.message_encoding,
                              "schema": name or None, "schema_encoding": encoding or None,
                              "messages": 0, "first_ns": None, "last_ns": None}
        elif isinstance(r, Message):
            c = channels.get(r.channel_id)
            if c is None:
                state.fail(DAMAGED, f"damaged: a message on channel {r.channel_id}, which no "
                                    "Channel record defines")
                continue
            c["messages"] += 1
            c["first_ns"] = r.log_time if c["first_ns"] is None else min(c["first_ns"],
                                                                         r.log_time)
            c["last_ns"] = r.log_time if c["last_ns"] is None else max(c["last_ns"],
                                                                       r.log_time)
            first = r.log_time if first is None else min(first, r.log_time)
            last = r.log_time if last is None else max(last, r.log_time)
            if c["topic"] == EVENT_TOPIC:
                with contextlib.suppress(ValueError):
                    event = orjson.loads(r.data)
                    if isinstance(event, dict):
                        events.append(event)
        elif isinstance(r, Attachment):
            attachments.append({"name": r.name, "media_type": r.media_type,
                                "bytes": len(r.data)})
        elif isinstance(r, Metadata):
            metadata.append(r.name)
    topics: dict[str, dict[str, Any]] = {}
    for c in channels.values():
        t = topics.setdefault(c["topic"], {**c, "messages": 0, "first_ns": None,
                                           "last_ns": None})
        t["messages"] += c["messages"]
        for key, pick in (("first_ns", min), ("last_ns", max)):
            if c[key] is not None:
                t[key] = c[key] if t[key] is None else pick(t[key], c[key])
    for t in topics.values():
        span = (t["last_ns"] - t["first_ns"]) / 1e9 if t["messages"] > 1 else 0.0
        t["rate_hz"] = (t["messages"] - 1) / span if span > 0 else None
    compressions = sorted({c for c, _, _ in state.chunks} or {""})
    faults = [e for e in events if e.get("kind") in ("fault", "safe_off_failed", "disk_full")]
    outcome = next((e.get("message") for e in reversed(events)
                    if e.get("kind") in ("outcome", "stop")), None)
    return {
        "file": str(path), "bytes": size, **header,
        "status": state.status, "problem": state.problem,
        "runbot_log": TICK_TOPIC in topics,
        "start_ns": first, "end_ns": last,
        "duration_s": (last - first) / 1e9 if first is not None and last is not None else 0.0,
        "chunks": len(state.chunks),
        "compression": [c or "none" for c in compressions] if state.chunks else [],
        "chunk_bytes": sum(n for _, n, _ in state.chunks),
        "uncompressed_bytes": sum(n for _, _, n in state.chunks),
        "topics": topics,
        "attachments": attachments,
        "metadata": metadata,
        "outcome": outcome,
        "faults": [f"{e.get('kind')}@{e.get('tick')}: {e.get('message')}" for e in faults],
    }


@dataclass(frozen=True)
class LoggedMessage:
    topic: str
    log_ns: int
    publish_ns: int
    sequence: int
    data: bytes
    encoding: str


def messages(path: Path, topics: set[str] | None = None, start_s: float | None = None,
             end_s: float | None = None, state: ScanState | None = None,
             clock: str = "log") -> Iterator[LoggedMessage]:
    """Every message in file order, of ``topics``, with ``start_s <= t < end_s`` where given:
    seconds after the first message of those topics, of its ``log`` time (when it was
    recorded) or its ``publish`` time (in a runbot log: the board's sample time, simulated
    time for a lockstep simulator); how far the scan got goes into ``state``."""
    publish = clock == "publish"
    channels: dict[int, tuple[str, str]] = {}
    origin: int | None = None
    lo = hi = None
    for r in _records(path, state or ScanState()):
        if isinstance(r, Channel):
            channels.setdefault(r.id, (r.topic, r.message_encoding))
        elif isinstance(r, Message):
            topic, encoding = channels.get(r.channel_id, ("?", ""))
            if topics is not None and topic not in topics:
                continue
            t = r.publish_time if publish else r.log_time
            if origin is None:
                origin = t
                lo = None if start_s is None else origin + round(start_s * 1e9)
                hi = None if end_s is None else origin + round(end_s * 1e9)
            if (lo is not None and t < lo) or (hi is not None and t >= hi):
                continue
            yield LoggedMessage(topic, r.log_time, r.publish_time, r.sequence, r.data,
                                encoding)


def merge(parts: list[Path], out: Path) -> Recovered:
    """Join the parts of a rotated run (or any MCAP files) into one, in the order given:
    schemas and channels matched by content, every message, the metadata and attachments of
    each name once (the first part's). ``out`` may not be one of the parts."""
    if not parts:
        raise LogError("log merge needs at least one part")
    for part in parts:
        check_mcap(part)
        if same_file(part, out):
            raise LogError(f"{out}: is one of the parts being merged; pass another output")
    count = _copy(parts, out, "runbot_hw log merge", [ScanState() for _ in parts],
                  require_complete=True)
    return Recovered(count, COMPLETE, None, out)


def pick(value: Any, fields: list[list[str]]) -> dict[str, Any]:
    """The named fields of a decoded message (``a.b`` for nested keys), None where absent."""
    out: dict[str, Any] = {}
    for path in fields:
        v = value
        for key in path:
            v = v.get(key) if isinstance(v, dict) else None
        out[".".join(path)] = v
    return out


def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """A decoded message as ``{"a.b": leaf}`` columns (lists indexed ``a.0``)."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(flatten(v, f"{prefix}{k}."))
        return out
    if isinstance(value, list):
        out = {}
        for i, v in enumerate(value):
            out.update(flatten(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1] or "value": value}
