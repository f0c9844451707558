"""Reading runbot logs: ticks, events and metadata, from finished or unfinished files.

A file whose writer never called ``finish()`` has no summary; the seeking reader cannot open
it, so this falls back to a linear scan that yields every complete chunk.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import multiprocessing
import signal
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import orjson
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk

from runbot_hw.errors import LogError


@dataclass
class LogContents:
    """Decoded messages per topic, in file order, and the metadata records."""

    messages: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    complete: bool = True

    def topic(self, name: str) -> list[dict[str, Any]]:
        return self.messages.get(name, [])


def _linear(path: Path) -> Iterator[Channel | Message | Metadata]:
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    yield from (r for r in breakup_chunk(record)
                                if isinstance(r, Channel | Message))
                elif isinstance(record, Channel | Message | Metadata):
                    yield record
        except (McapError, EOFError, ValueError):
            return


def _metadata_value(record: Metadata) -> Any:
    """What the recorder stored: the value as JSON under the key ``json``."""
    return json.loads(record.metadata.get("json", "null"))


def _linear_messages(path: Path, topics: set[str] | None = None,
                     metadata: dict[str, Any] | None = None) -> Iterator[tuple[str, bytes]]:
    """(topic, data) of every complete chunk's messages, in file order, by a linear scan;
    metadata records go into ``metadata`` when given."""
    channels: dict[int, str] = {}
    for record in _linear(path):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Metadata):
            if metadata is not None:
                metadata[record.name] = _metadata_value(record)
        else:
            topic = channels.get(record.channel_id, "?")
            if topics is None or topic in topics:
                yield topic, record.data


Decoder = Callable[[bytes], Any]


def read_log(path: Path, topics: set[str] | None = None,
             decoders: Mapping[str, Decoder] | None = None) -> LogContents:
    """Read a whole log into memory (the logs of this project are minutes, not hours).

    Messages are decoded by ``decoders[topic]`` where given (e.g. a typed decoder that reads
    only the fields a caller needs), else into dicts."""
    if not path.exists():
        raise LogError(f"{path}: no such log file")
    decoding: dict[str, Decoder] = dict(decoders or {})
    out = LogContents()
    try:
        with path.open("rb") as stream:
            reader = make_reader(stream)
            for _, channel, message in reader.iter_messages(
                topics=sorted(topics) if topics is not None else None, log_time_order=False
            ):
                if topics is None or channel.topic in topics:
                    decode = decoding.get(channel.topic, orjson.loads)
                    out.messages.setdefault(channel.topic, []).append(decode(message.data))
            for meta in reader.iter_metadata():
                out.metadata[meta.name] = _metadata_value(meta)
        return out
    except (McapError, EOFError, ValueError, MemoryError):
        pass
    out = LogContents(complete=False)
    for topic, data in _linear_messages(path, topics, out.metadata):
        decode = decoding.get(topic, orjson.loads)
        out.messages.setdefault(topic, []).append(decode(data))
    return out


def read_summary(path: Path) -> tuple[dict[str, Any], dict[str, int]] | None:
    """A finished log's metadata and message count per topic, from its summary; None when
    the file is unfinished (or has no statistics)."""
    try:
        with path.open("rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            counts: dict[str, int] = {}
            for channel_id, n in summary.statistics.channel_message_counts.items():
                topic = summary.channels[channel_id].topic
                counts[topic] = counts.get(topic, 0) + n
            metadata = {m.name: _metadata_value(m) for m in reader.iter_metadata()}
            return metadata, counts
    except (McapError, EOFError, ValueError, MemoryError):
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
        # File order, chunk by chunk: the seeking reader's iter_messages decompresses every
        # chunk before it yields the first message, which would leave nothing to overlap.
        for item in _linear_messages(path, set(topics)):
            items.append(item)
            if len(items) >= batch:
                conn.send(items)
                items = []
        conn.send(items)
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
    chunks_lost: bool
    out: Path


def recover(path: Path, out: Path) -> Recovered:
    """Rebuild an unfinished log (the writer died before ``finish()``) by a linear scan:
    every complete chunk's messages, the schemas, channels, metadata and attachments that were
    written, into a new, finished file."""
    from mcap.records import Attachment, Schema
    from mcap.writer import CompressionType, Writer

    if not path.exists():
        raise LogError(f"{path}: no such log file")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    count = 0
    truncated = False
    with path.open("rb") as src, out.open("wb") as dst:
        writer = Writer(dst, compression=CompressionType.ZSTD)
        writer.start(profile="runbot", library="runbot_hw log recover")
        records = StreamReader(src, skip_magic=False, emit_chunks=True).records
        pending: list[Any] = []
        try:
            for record in records:
                pending.extend(breakup_chunk(record) if isinstance(record, Chunk) else [record])
                for r in pending:
                    if isinstance(r, Schema) and r.id not in schemas:
                        schemas[r.id] = writer.register_schema(r.name, r.encoding, r.data)
                    elif isinstance(r, Channel) and r.id not in channels:
                        channels[r.id] = writer.register_channel(
                            r.topic, r.message_encoding, schemas.get(r.schema_id, 0), r.metadata)
                    elif isinstance(r, Message) and r.channel_id in channels:
                        writer.add_message(channels[r.channel_id], r.log_time, r.data,
                                           r.publish_time, r.sequence)
                        count += 1
                    elif isinstance(r, Metadata):
                        writer.add_metadata(r.name, r.metadata)
                    elif isinstance(r, Attachment):
                        writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type,
                                              r.data)
                pending.clear()
        except (McapError, EOFError, ValueError):
            truncated = True
        writer.finish()
    return Recovered(count, truncated, out)


def summarise(path: Path) -> dict[str, Any]:
    """What ``runbot log info`` prints: topics, ticks, time span, events, metadata."""
    log = read_log(path)
    ticks = log.topic("/runbot/tick")
    events = log.topic("/runbot/events")
    span = (ticks[-1]["t_ns"] - ticks[0]["t_ns"]) / 1e9 if len(ticks) > 1 else 0.0
    missed = sum(int(t.get("timing", {}).get("missed", 0) or 0) for t in ticks)
    return {
        "file": str(path),
        "complete": log.complete,
        "topics": {topic: len(msgs) for topic, msgs in log.messages.items()},
        "ticks": len(ticks),
        "span_s": span,
        "missed_ticks": missed,
        "metadata": sorted(log.metadata),
        "events": [f"{e.get('kind')}@{e.get('tick')}: {e.get('message')}" for e in events],
    }
