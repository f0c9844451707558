"""Reading MCAP logs: ticks, events and metadata, from finished, unfinished or damaged files.

Every reader scans linearly and checks every CRC (chunks and the data section): a file whose
writer never called ``finish()`` gives every complete chunk and says it is unfinished; a
damaged one (a CRC, a chunk that does not decompress, a record that does not parse) says
where, and every part it could not read is listed. A file that does not start with the MCAP
magic is refused outright, and so is anything but a regular file (a FIFO would never end).

What a reader takes is bounded: no record, and no chunk once decompressed, bigger than
:data:`MAX_RECORD_BYTES` (or the ``limit`` a caller passes), judged by its declared size
before anything is allocated; decompression never runs past the size a chunk declares.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import multiprocessing
import os
import signal
import struct
import threading
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import orjson
from mcap import stream_reader as mcap_stream
from mcap.data_stream import ReadDataStream
from mcap.exceptions import (
    EndOfFile,
    McapError,
    RecordLengthLimitExceeded,
    UnsupportedCompressionError,
)
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader

from runbot_hw.errors import ConfigError, LogError
from runbot_hw.input_files import open_input
from runbot_hw.json_limits import NestedTooDeep, check_depth
from runbot_hw.output_files import create_new, output_problem, replacing, same_file
from runbot_hw.recording.schemas import TICK_TOPIC, unflatten_metadata

MAGIC = b"\x89MCAP0\r\n"

COMPLETE, UNFINISHED, DAMAGED = "complete", "unfinished", "damaged"

MAX_RECORD_BYTES = 64 << 20
"""The largest record, and the largest chunk once decompressed, that a reader takes: 64 MiB
(``--max-chunk-mb`` raises it). A runbot chunk is 64 KiB, other tools' a few MiB. A bigger
one is refused by its declared size before anything is decompressed or allocated: 33 KB of
zstd can declare, and expand to, a gigabyte."""


@dataclass(frozen=True)
class Loss:
    """Something a scan could not read: where it starts and why."""

    offset: int
    reason: str

    def __str__(self) -> str:
        return f"byte {self.offset}: {self.reason}"


@dataclass
class ScanState:
    """How far a linear scan got: ``complete`` (footer reached, every CRC right),
    ``unfinished`` (the file ends mid-record: a writer that was killed, or a truncated copy)
    or ``damaged`` (a CRC that does not match, a chunk that does not decompress or is bigger
    than ``limit``, a record that does not parse); ``problem`` says what and where, ``losses``
    lists everything that could not be read."""

    status: str = COMPLETE
    problem: str | None = None
    chunks_skipped: int = 0
    chunks: int = 0
    """Chunks read, and below their compressions and bytes stored and uncompressed (totals:
    a scan keeps nothing per chunk, so it does not grow with the file)."""
    compressions: set[str] = field(default_factory=set)
    chunk_bytes: int = 0
    uncompressed_bytes: int = 0
    limit: int = MAX_RECORD_BYTES
    """The largest record or decompressed chunk read (:data:`MAX_RECORD_BYTES`)."""
    losses: list[Loss] = field(default_factory=list)

    def fail(self, status: str, problem: str) -> None:
        if self.status == COMPLETE:
            self.status, self.problem = status, problem

    def lose(self, status: str, offset: int, reason: str, skipped: bool = False) -> None:
        """Record what could not be read; ``skipped``: a chunk passed over, the scan goes on."""
        self.losses.append(Loss(offset, reason))
        self.chunks_skipped += skipped
        self.fail(status, f"{status}: byte {offset}: {reason}" + (" (skipped)" if skipped
                                                                   else ""))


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


def mib(n: int) -> str:
    """A byte count in MiB, for the limit in messages."""
    return f"{n / 2**20:g} MiB"


def _open_log(path: Path) -> BinaryIO:
    """A log file opened for reading; a FIFO or device is refused (exit 2) before it is
    opened, a missing file or a directory is a :class:`LogError`."""
    try:
        return open_input(path, "MCAP log")
    except FileNotFoundError:
        raise LogError(f"{path}: no such log file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory, not an MCAP log") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None


def check_mcap(path: Path) -> int:
    """The file's size, or an error naming why it is no MCAP file at all."""
    with _open_log(path) as f:
        head = f.read(len(MAGIC))
        size = os.fstat(f.fileno()).st_size
    if not head:
        raise LogError(f"{path}: empty file, not an MCAP log")
    if head != MAGIC[:len(head)] or len(head) < len(MAGIC):
        raise LogError(f"{path}: not an MCAP file (it starts with {head!r})")
    return size


def _records(path: Path, state: ScanState, skip_bad_chunks: bool = False) -> Iterator[Any]:
    """Every record in file order, chunks broken up with their CRCs checked. A problem ends
    the scan and is recorded in ``state``; with ``skip_bad_chunks`` a chunk that fails its
    CRC, does not decompress or is too big is skipped (and counted) instead, since its
    length is intact."""
    size = check_mcap(path)
    with _open_log(path) as stream:
        if not _header_follows(stream):
            state.fail(DAMAGED, NO_HEADER)
            return
        yield from _scan(stream, size, state, skip_bad_chunks)


NO_HEADER = "not an MCAP log: no Header record after the magic"


def _header_follows(stream: BinaryIO) -> bool:
    """False when the magic is followed by something other than a Header record (or the
    start of one: a file cut short there is unfinished, not foreign)."""
    stream.seek(len(MAGIC))
    opcode = stream.read(1)
    stream.seek(0)
    return not opcode or opcode[0] == Opcode.HEADER


def _scan(stream: BinaryIO, size: int, state: ScanState,
          skip_bad_chunks: bool) -> Iterator[Any]:
    reader = StreamReader(stream, skip_magic=False, emit_chunks=True, validate_crcs=True,
                          record_size_limit=min(size, state.limit))
    records = iter(reader.records)
    footer: Footer | None = None
    start = 0
    try:
        while (record := next(records, None)) is not None:
            if isinstance(record, Chunk):
                inner = _chunk_or_loss(record, start, state, skip_bad_chunks)
                if inner is None and not skip_bad_chunks:
                    return
                yield from inner or ()
            else:
                footer = record if isinstance(record, Footer) else footer
                yield record
            start = stream.tell()  # the reader reads exactly: here the next record starts
        _check_end(stream, footer, size, state)
    except Exception as exc:  # struct, CRC, magic or record-length errors
        _scan_failed(exc, stream, start, size, state)


def _chunk_or_loss(chunk: Chunk, offset: int, state: ScanState,
                   skip: bool) -> list[Any] | None:
    """The records of the chunk at ``offset``, or None (and a loss in ``state``)."""
    try:
        inner = chunk_records(chunk, state.limit)
    except Exception as exc:  # CRC, zstd/lz4, size and record errors alike
        state.lose(DAMAGED, offset, f"the chunk there: {_reason(exc)}", skipped=skip)
        return None
    state.chunks += 1
    state.compressions.add(chunk.compression)
    state.chunk_bytes += len(chunk.data)
    state.uncompressed_bytes += chunk.uncompressed_size
    return inner


def _check_end(stream: BinaryIO, footer: Footer | None, size: int, state: ScanState) -> None:
    if footer is not None and footer.summary_crc and footer.summary_start:
        problem = _summary_crc_problem(stream, footer, size)
        if problem:
            state.fail(DAMAGED, f"damaged: {problem}")
    if stream.read(1):
        at = stream.tell() - 1
        state.lose(DAMAGED, at, f"{size - at} bytes after the footer")


def _scan_failed(exc: Exception, stream: BinaryIO, start: int, size: int,
                 state: ScanState) -> None:
    """Classify what ended a scan at the record starting at ``start`` (0: the header)."""
    at = max(start, len(MAGIC))
    stream.seek(at)
    head = stream.read(9)
    length = struct.unpack("<Q", head[1:])[0] if len(head) == 9 else None
    if at >= size:  # the file ends right after a whole record: nothing is lost
        state.fail(UNFINISHED, f"unfinished: the file ends at byte {size} with no footer "
                               "(a writer that was killed, or a truncated copy)")
    elif length is None or at + 9 + length > size or isinstance(exc, EndOfFile | EOFError):
        state.lose(UNFINISHED, at, f"the file ends inside the record that starts there: its "
                                   f"last {size - at} bytes cannot be read (a writer that was "
                                   "killed, or a truncated copy)")
    elif start == 0:
        state.lose(DAMAGED, at, f"{NO_HEADER} that can be read ({_reason(exc)})")
    elif isinstance(exc, RecordLengthLimitExceeded):
        state.lose(DAMAGED, at, f"a record of {length} bytes, more than the limit of "
                                f"{mib(state.limit)} (--max-chunk-mb raises it); the "
                                f"{size - at} bytes from there are not read")
    else:
        state.lose(DAMAGED, at, f"{_reason(exc)}; the {size - at} bytes from there are not "
                                "read")


def chunk_records(chunk: Chunk, limit: int = MAX_RECORD_BYTES) -> list[Any]:
    """The records of one chunk, decompressed to no more than its declared size, which may
    not pass ``limit``; McapError when it does, or when the data or its CRC do not match."""
    declared = chunk.uncompressed_size
    if declared > limit:
        raise McapError(f"it declares {declared} bytes uncompressed, more than the limit of "
                        f"{mib(limit)} (--max-chunk-mb raises it)")
    data = _decompressed(chunk, declared)
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError(f"its CRC does not match (stored {chunk.uncompressed_crc:#010x}, "
                        f"computed {zlib.crc32(data):#010x})")
    stream = ReadDataStream(io.BytesIO(data))
    records: list[Any] = []
    while stream.count < declared:
        opcode, length = stream.read1(), stream.read8()
        begin = stream.count
        if opcode == Opcode.MESSAGE:
            records.append(Message.read(stream, length))
        elif opcode == Opcode.CHANNEL:
            records.append(Channel.read(stream))
        elif opcode == Opcode.SCHEMA:
            records.append(Schema.read(stream))
        rest = length - (stream.count - begin)
        if rest < 0:
            raise McapError(f"a record inside runs {-rest} bytes past its length")
        stream.read(rest)  # padding, or a record type a chunk does not hold
    return records


def _decompressed(chunk: Chunk, declared: int) -> bytes:
    """The chunk's data decompressed, never to more than ``declared`` + 1 bytes (the one more
    shows that it would not stop there): a zstd frame's own size field is not trusted."""
    if chunk.compression == "zstd":
        zstd = _codec(mcap_stream.zstandard, "zstandard")
        with zstd.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as reader:
            parts: list[bytes] = []
            got = 0
            while got <= declared and (piece := reader.read(declared + 1 - got)):
                parts.append(piece)
                got += len(piece)
            data = b"".join(parts)
    elif chunk.compression == "lz4":
        lz4 = _codec(mcap_stream.lz4, "lz4")
        data = lz4.LZ4FrameDecompressor().decompress(chunk.data, max_length=declared + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unknown compression {chunk.compression!r}")
    if len(data) > declared:
        raise McapError(f"it decompresses to more than the {declared} bytes it declares")
    if len(data) < declared:
        raise McapError(f"it decompresses to {len(data)} bytes, not the {declared} it "
                        "declares")
    return data


def _codec(module: Any, name: str) -> Any:
    """The compression module the mcap library found (None when it is not installed)."""
    if module is None:
        raise UnsupportedCompressionError(name)
    return module


def _summary_crc_problem(stream: Any, footer: Footer, size: int) -> str | None:
    """The summary CRC covers the summary section up to the footer's summary_crc field, which
    StreamReader does not check (a flipped byte in a summary would pass unnoticed)."""
    end = size - len(MAGIC) - 4
    if not 0 < footer.summary_start <= end:
        return f"the footer's summary offset {footer.summary_start} lies outside the file"
    here = stream.tell()
    stream.seek(footer.summary_start)
    crc = 0
    for _ in range(footer.summary_start, end, 1 << 20):  # in pieces: a summary may be big
        crc = zlib.crc32(stream.read(min(1 << 20, end - stream.tell())), crc)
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


def _metadata_value(record: Metadata, path: Path) -> Any:
    """What the recorder stored (a flat map of JSON values, or older, the whole value as JSON
    under ``json``); a foreign file's metadata as its string map. Nesting past
    :data:`~runbot_hw.json_limits.MAX_DEPTH` is a :class:`LogError` naming the record."""
    try:
        return unflatten_metadata(dict(record.metadata))
    except NestedTooDeep as exc:
        raise LogError(f"{path}: metadata record {record.name!r}: {exc}") from None
    except (ValueError, TypeError, AttributeError):
        return dict(record.metadata)


def linear_messages(path: Path, topics: set[str] | None = None,
                     metadata: dict[str, Any] | None = None,
                     state: ScanState | None = None,
                     encodings: dict[str, str] | None = None) -> Iterator[tuple[str, bytes]]:
    """(topic, data) of every complete chunk's messages, in file order, by a linear scan;
    metadata records go into ``metadata`` when given (as they come: those before a message
    are there when it is yielded), how far the scan got into ``state``, each topic's
    message encoding into ``encodings``."""
    channels: dict[int, str] = {}
    for record in _linear(path, state):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
            if encodings is not None:
                encodings.setdefault(record.topic, record.message_encoding)
        elif isinstance(record, Metadata):
            if metadata is not None:
                metadata[record.name] = _metadata_value(record, path)
        else:
            topic = channels.get(record.channel_id, "?")
            if topics is None or topic in topics:
                yield topic, record.data


Decoder = Callable[[bytes], Any]


def json_message(data: bytes) -> Any:
    """A JSON message decoded, nesting limited (NestedTooDeep, a ValueError)."""
    check_depth(data, "the message")
    return orjson.loads(data)


def read_log(path: Path, topics: set[str] | None = None,
             decoders: Mapping[str, Decoder] | None = None, *,
             strict: bool = False, default: Decoder = json_message,
             limit: int = MAX_RECORD_BYTES) -> LogContents:
    """Read a whole log into memory, by a linear scan that checks every CRC (for a log too
    long to hold, :func:`messages` streams).

    Messages are decoded by ``decoders[topic]`` where given (e.g. a typed decoder that reads
    only the fields a caller needs), else by ``default`` (JSON) on JSON channels; messages of
    other encodings are kept as bytes. An unfinished or damaged file
    gives what was readable, with ``status`` and ``problem`` saying why it stopped; with
    ``strict`` it is a :class:`LogError` instead (replay and training need the whole run)."""
    decoding: dict[str, Decoder] = dict(decoders or {})
    out = LogContents()
    state = ScanState(limit=limit)
    encodings: dict[str, str] = {}
    for topic, data in linear_messages(path, topics, out.metadata, state, encodings):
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


def require_complete(log: LogContents | ScanState, path: Path) -> None:
    """:class:`LogError` unless the log was read whole with every CRC right."""
    if log.status != COMPLETE:
        raise LogError(f"{path}: {log.problem}; `runbot log recover {path}` rebuilds what is "
                       "readable")


def summary_parts(path: Path, limit: int = MAX_RECORD_BYTES, need_metadata: bool = True
                  ) -> tuple[dict[str, Any], Statistics, dict[int, str]] | None:
    """A finished log's metadata, statistics and channel topics, from its summary alone; None
    when the file is unfinished or its summary unusable (no statistics, damaged, past
    ``limit``; with ``need_metadata`` also no metadata index). The summary's records are read
    one at a time and only channels, statistics and metadata indexes kept: its chunk indexes
    grow with the log, and are not needed here."""
    size = check_mcap(path)
    try:
        with _open_log(path) as stream:
            footer = _footer(stream, size)
            if footer is None or not footer.summary_start:
                return None
            topics, stats, indexes = _summary_records(stream, footer, limit)
            if stats is None or (need_metadata and not indexes):  # unindexed: scan instead
                return None
            records = [_metadata_at(stream, index, limit) for index in indexes]
    except (LogError, ConfigError):
        raise
    except Exception:  # no usable summary: the caller scans the file instead
        return None
    return {m.name: _metadata_value(m, path) for m in records}, stats, topics


def read_summary(path: Path, limit: int = MAX_RECORD_BYTES
                 ) -> tuple[dict[str, Any], dict[str, int]] | None:
    """A finished log's metadata and message count per topic, from its summary (None as
    :func:`summary_parts`)."""
    parts = summary_parts(path, limit)
    if parts is None:
        return None
    metadata, stats, topics = parts
    counts: dict[str, int] = {}
    for channel_id, n in stats.channel_message_counts.items():
        if channel_id not in topics:  # channels not repeated in the summary
            return None
        counts[topics[channel_id]] = counts.get(topics[channel_id], 0) + n
    return metadata, counts


_FOOTER = struct.Struct("<BQQQI")


def _footer(stream: BinaryIO, size: int) -> Footer | None:
    """The footer record before the closing magic, or None (an unfinished file)."""
    if size < len(MAGIC) * 2 + _FOOTER.size:
        return None
    stream.seek(size - len(MAGIC) - _FOOTER.size)
    raw = stream.read(_FOOTER.size + len(MAGIC))
    opcode, length, start, offsets, crc = _FOOTER.unpack(raw[:_FOOTER.size])
    if opcode != Opcode.FOOTER or length != 20 or raw[_FOOTER.size:] != MAGIC:
        return None
    return Footer(summary_start=start, summary_offset_start=offsets, summary_crc=crc)


def _summary_records(stream: BinaryIO, footer: Footer, limit: int
                     ) -> tuple[dict[int, str], Statistics | None, list[MetadataIndex]]:
    """Channel topics, statistics and metadata indexes of the summary section. Chunks are
    taken as they are, never decompressed: a summary holds none, so one there is damage (or a
    forged file whose small chunk would expand past any limit)."""
    stream.seek(footer.summary_start)
    topics: dict[int, str] = {}
    stats: Statistics | None = None
    indexes: list[MetadataIndex] = []
    for record in StreamReader(stream, skip_magic=True, emit_chunks=True,
                               record_size_limit=limit).records:
        if isinstance(record, Chunk):
            raise McapError(f"a chunk in the summary section (byte {footer.summary_start} on)")
        if isinstance(record, Channel):
            topics[record.id] = record.topic
        elif isinstance(record, Statistics):
            stats = record
        elif isinstance(record, MetadataIndex):
            indexes.append(record)
    return topics, stats, indexes


def _metadata_at(stream: BinaryIO, index: MetadataIndex, limit: int) -> Metadata:
    if index.length > limit:
        raise McapError(f"metadata record {index.name!r} is {index.length} bytes")
    stream.seek(index.offset)
    raw = stream.read(index.length)
    if len(raw) < 9 or raw[0] != Opcode.METADATA:
        raise McapError(f"no metadata record at byte {index.offset}")
    return Metadata.read(ReadDataStream(io.BytesIO(raw[9:])))


PIPE_BYTES = 1 << 20
"""Pipe buffer asked for between the reader process and the replay: the reader can run this
far ahead while the replay computes (Linux's default of 64 KiB would stall it)."""


def _send_messages(path: Path, topics: list[str], conn: Any, batch: int, theirs: Any,
                   limit: int) -> None:
    """In the child: parse the log and send (topic, data) pairs in batches, then None.

    The parent owns Ctrl-C; a parent that stops reading closes the pipe, which ends this."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    theirs.close()  # the parent's end: else a parent that stops reading leaves a reader here
    with contextlib.suppress(OSError):  # F_SETPIPE_SZ: Linux; capped by fs/pipe-max-size
        fcntl.fcntl(conn.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    try:
        items: list[tuple[str, bytes]] = []
        state = ScanState(limit=limit)
        # File order, chunk by chunk: the seeking reader's iter_messages decompresses every
        # chunk before it yields the first message, which would leave nothing to overlap.
        for item in linear_messages(path, set(topics), state=state):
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


def prefetched_messages(path: Path, topics: set[str], batch: int = 64,
                        limit: int = MAX_RECORD_BYTES) -> Iterator[tuple[str, bytes]]:
    """(topic, data) of a finished log's messages in file order, parsed by a forked child.

    MCAP record parsing is pure Python and about a third of a replay; in a child process it
    runs on another core while the caller decodes and computes."""
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_send_messages,
                        args=(path, sorted(topics), send, batch, receive, limit),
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
    losses: list[Loss] = field(default_factory=list)
    """Everything that could not be read (each chunk skipped, an unreadable end)."""


def recover(path: Path, out: Path, limit: int = MAX_RECORD_BYTES) -> Recovered:
    """Rebuild a log by a linear scan: every message of every chunk whose CRC is right, the
    schemas, channels, metadata and attachments, into a new, finished file. For an unfinished
    file (the writer was killed) that loses only the last, unfinished record; for a damaged
    one the chunks that fail are skipped; each loss is listed in ``losses``.

    The output is written aside and renamed into place when finished; it may not be the
    input."""
    check_mcap(path)
    if same_file(path, out):
        raise LogError(f"{out}: is the input log; pass another output")
    with _open_log(path) as stream:
        if not _header_follows(stream):
            raise LogError(f"{path}: {NO_HEADER}; nothing to recover")
    state = ScanState(limit=limit)
    count = _copy([path], out, "runbot_hw log recover", [state], skip_bad_chunks=True)
    return Recovered(count, state.status, state.problem, out, state.chunks_skipped,
                     state.losses)


MAX_IDS = 0xFFFF
"""MCAP's schema and channel ids are 16 bits (0 is no schema): the most one file can hold."""


class _Copier:
    """Copies records into a writer: schemas and channels matched by content (so the parts
    of one run share them), metadata and attachments of each name once."""

    def __init__(self, writer: Any, out: Path) -> None:
        self.writer = writer
        self.out = out
        self.schema_ids: dict[tuple[str, str, bytes], int] = {}
        self.channel_ids: dict[tuple[str, str, int, tuple[tuple[str, str], ...]], int] = {}
        self.seen: set[tuple[str, str]] = set()
        self.messages = 0

    def _room(self, ids: dict[Any, int], what: str) -> None:
        if len(ids) >= MAX_IDS:
            raise ConfigError(f"{self.out}: the inputs have more than {MAX_IDS} distinct "
                              f"{what}, more than one MCAP file can hold (16-bit ids); merge "
                              "fewer files at a time")

    def _schema(self, r: Schema) -> int:
        key = (r.name, r.encoding, bytes(r.data))
        if key not in self.schema_ids:
            self._room(self.schema_ids, "schemas")
            self.schema_ids[key] = self.writer.register_schema(r.name, r.encoding, r.data)
        return self.schema_ids[key]

    def _channel(self, r: Channel, schema: int) -> int:
        key = (r.topic, r.message_encoding, schema, tuple(sorted(r.metadata.items())))
        if key not in self.channel_ids:
            self._room(self.channel_ids, "channels")
            self.channel_ids[key] = self.writer.register_channel(r.topic, r.message_encoding,
                                                                 schema, r.metadata)
        return self.channel_ids[key]

    def copy(self, records: Iterator[Any]) -> None:
        w = self.writer
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for r in records:
            if isinstance(r, Message):
                if r.channel_id in channels:
                    w.add_message(channels[r.channel_id], r.log_time, r.data, r.publish_time,
                                  r.sequence)
                    self.messages += 1
            elif isinstance(r, Schema):
                schemas[r.id] = self._schema(r)
            elif isinstance(r, Channel) and r.id not in channels:
                channels[r.id] = self._channel(r, schemas.get(r.schema_id, 0))
            elif isinstance(r, Metadata) and r.name != "log_part" and \
                    ("metadata", r.name) not in self.seen:
                self.seen.add(("metadata", r.name))
                w.add_metadata(r.name, r.metadata)
            elif isinstance(r, Attachment) and ("attachment", r.name) not in self.seen:
                self.seen.add(("attachment", r.name))
                w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)


def _copy(sources: list[Path], out: Path, library: str, states: list[ScanState],
          skip_bad_chunks: bool = False, require_whole: bool = False) -> int:
    """Copy every readable record of ``sources`` into a new file ``out``, written in a
    private folder and renamed into place when finished; the message count."""
    from mcap.writer import CompressionType, Writer

    problem = output_problem(out)
    if problem:
        raise LogError(f"{out}: {problem}")
    try:
        with replacing(out) as partial, create_new(partial) as dst:
            writer = Writer(dst, compression=CompressionType.ZSTD, enable_data_crcs=True)
            writer.start(profile="runbot", library=library)
            copier = _Copier(writer, out)
            for source, state in zip(sources, states):
                copier.copy(_records(source, state, skip_bad_chunks=skip_bad_chunks))
                if require_whole and state.status != COMPLETE:
                    raise LogError(f"{source}: {state.problem}; recover it first "
                                   f"(`runbot log recover {source}`)")
            writer.finish()
    except (LogError, ConfigError):  # an OSError too: it already says what is wrong
        raise
    except OSError as exc:
        raise LogError(f"{out}: cannot write: {exc.strerror}") from None
    return copier.messages


# -- log tools: info, cat, export, merge ----------------------------------------------------

EVENT_TOPIC = "/runbot/events"
FAULT_KINDS = ("fault", "safe_off_failed", "disk_full", "rotation_failed")


class _Description:
    """What :func:`describe` gathers record by record."""

    def __init__(self) -> None:
        self.header: dict[str, str] = {}
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, dict[str, Any]] = {}
        self.attachments: list[dict[str, Any]] = []
        self.metadata: list[str] = []
        self.events: list[dict[str, Any]] = []
        self.first: int | None = None
        self.last: int | None = None
        self.records: dict[str, Metadata] = {}

    def add(self, r: Any, state: ScanState) -> None:
        if isinstance(r, Message):
            self._message(r, state)
        elif isinstance(r, Header):
            self.header = {"profile": r.profile, "library": r.library}
        elif isinstance(r, Schema):
            self.schemas[r.id] = (r.name, r.encoding)
        elif isinstance(r, Channel) and r.id not in self.channels:
            name, encoding = self.schemas.get(r.schema_id, ("", ""))
            self.channels[r.id] = {"topic": r.topic, "encoding": r.message_encoding,
                                   "schema": name or None, "schema_encoding": encoding or None,
                                   "messages": 0, "first_ns": None, "last_ns": None}
        elif isinstance(r, Attachment):
            self.attachments.append({"name": r.name, "media_type": r.media_type,
                                     "bytes": len(r.data)})
        elif isinstance(r, Metadata):
            self.metadata.append(r.name)
            if r.name in SHOWN_RECORDS:
                self.records[r.name] = r

    def _message(self, r: Message, state: ScanState) -> None:
        c = self.channels.get(r.channel_id)
        if c is None:
            state.fail(DAMAGED, f"damaged: a message on channel {r.channel_id}, which no "
                                "Channel record defines")
            return
        c["messages"] += 1
        t = r.log_time
        c["first_ns"] = t if c["first_ns"] is None else min(c["first_ns"], t)
        c["last_ns"] = t if c["last_ns"] is None else max(c["last_ns"], t)
        self.first = t if self.first is None else min(self.first, t)
        self.last = t if self.last is None else max(self.last, t)
        if c["topic"] == EVENT_TOPIC:
            with contextlib.suppress(ValueError):
                event = orjson.loads(r.data)
                if isinstance(event, dict):
                    self.events.append(event)

    def topics(self) -> dict[str, dict[str, Any]]:
        """Per topic (channels of one topic summed): count, time range, rate."""
        topics: dict[str, dict[str, Any]] = {}
        for c in self.channels.values():
            t = topics.setdefault(c["topic"], {**c, "messages": 0, "first_ns": None,
                                               "last_ns": None})
            t["messages"] += c["messages"]
            for key, pick_one in (("first_ns", min), ("last_ns", max)):
                if c[key] is not None:
                    t[key] = c[key] if t[key] is None else pick_one(t[key], c[key])
        for t in topics.values():
            span = (t["last_ns"] - t["first_ns"]) / 1e9 if t["messages"] > 1 else 0.0
            t["rate_hz"] = (t["messages"] - 1) / span if span > 0 else None
        return topics


SHOWN_RECORDS = ("provenance", "run", "time", "result")
"""The metadata records ``log info`` shows in full (the others by name)."""


def describe(path: Path, limit: int = MAX_RECORD_BYTES) -> dict[str, Any]:
    """What ``runbot log info`` shows, from one linear scan: size, time range, compression
    and chunking, per topic its count, rate, schema and encoding, attachments, metadata, and
    for a runbot log the run's outcome and faults. Times are integer nanoseconds."""
    state = ScanState(limit=limit)
    size = check_mcap(path)
    d = _Description()
    for r in _records(path, state):
        d.add(r, state)
    topics = d.topics()
    compressions = sorted(state.compressions)
    faults = [e for e in d.events if e.get("kind") in FAULT_KINDS]
    outcome = next((e.get("message") for e in reversed(d.events)
                    if e.get("kind") in ("outcome", "stop")), None)
    first, last = d.first, d.last
    return {
        "file": str(path), "bytes": size, **d.header,
        "status": state.status, "problem": state.problem,
        "runbot_log": TICK_TOPIC in topics,
        "start_ns": first, "end_ns": last,
        "duration_s": (last - first) / 1e9 if first is not None and last is not None else 0.0,
        "chunks": state.chunks,
        "compression": [c or "none" for c in compressions],
        "chunk_bytes": state.chunk_bytes,
        "uncompressed_bytes": state.uncompressed_bytes,
        "topics": topics,
        "attachments": d.attachments,
        "metadata": d.metadata,
        **{name: _metadata_value(r, path) for name, r in d.records.items()},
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
    time for a lockstep simulator); how far the scan got goes into ``state``. One message at
    a time: memory does not grow with the log."""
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


def start_metadata(path: Path, limit: int = MAX_RECORD_BYTES,
                   state: ScanState | None = None) -> dict[str, Any]:
    """The metadata records written before the first message or chunk (where every writer
    of this project puts them), read without scanning the rest of the file; what the scan
    met on the way goes into ``state``."""
    out: dict[str, Any] = {}
    for r in _records(path, state or ScanState(limit=limit)):
        if isinstance(r, Message):
            break
        if isinstance(r, Metadata):
            out[r.name] = _metadata_value(r, path)
    return out


def log_metadata(path: Path, limit: int = MAX_RECORD_BYTES) -> dict[str, Any]:
    """A log's metadata without reading its messages: from the summary of a finished log,
    else the records before its first message."""
    summary = read_summary(path, limit)
    return summary[0] if summary is not None else start_metadata(path, limit)


def logged_rate_hz(metadata: dict[str, Any], source: Path | str) -> float:
    """The control rate a runbot log was recorded at (its ``config`` record's ``rate_hz``);
    a :class:`LogError` naming the log when it has none that makes sense."""
    config = metadata.get("config")
    rate = config.get("rate_hz") if isinstance(config, dict) else None
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 < rate <= 1e6:
        raise LogError(f"{source}: no tick rate in its metadata (config.rate_hz is "
                       f"{rate!r}); not a runbot log, or one too old to train or replay on")
    return float(rate)


def run_identity(metadata: dict[str, Any]) -> str:
    """What tells one run from another: its provenance's run id, or for a log without one,
    its start metadata (every part of a rotated run carries the same)."""
    provenance = metadata.get("provenance")
    if isinstance(provenance, dict) and isinstance(provenance.get("run_id"), str):
        return f"run id {provenance['run_id']}"
    rest = {k: v for k, v in metadata.items() if k != "log_part"}
    text = json.dumps(rest, sort_keys=True, default=str).encode()
    return f"start metadata {hashlib.sha256(text).hexdigest()[:12]} (no run id)"


def merge(parts: list[Path], out: Path, *, force: bool = False,
          limit: int = MAX_RECORD_BYTES) -> Recovered:
    """Join the parts of a rotated run (or any MCAP files) into one, in the order given:
    schemas and channels matched by content, every message, the metadata and attachments of
    each name once (the first part's). ``out`` may not be one of the parts, nor a part be
    given twice; parts of different runs (:func:`run_identity`) are refused unless
    ``force``."""
    if not parts:
        raise LogError("log merge needs at least one part")
    for n, part in enumerate(parts):
        check_mcap(part)
        if same_file(part, out):
            raise ConfigError(f"{out}: is one of the parts being merged; pass another output")
        twice = next((p for p in parts[:n] if same_file(p, part)), None)
        if twice is not None:
            raise ConfigError(f"{part}: given twice (also as {twice}); each part once")
    if not force:
        runs = [run_identity(start_metadata(part, limit)) for part in parts]
        other = next((i for i, run in enumerate(runs) if run != runs[0]), None)
        if other is not None:
            raise ConfigError(f"{parts[other]}: is not of the run of {parts[0]} ({runs[other]}"
                              f", not {runs[0]}); --force merges them anyway")
    count = _copy(parts, out, "runbot_hw log merge", [ScanState(limit=limit) for _ in parts],
                  require_whole=True)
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
