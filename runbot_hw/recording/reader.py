"""Reading runbot logs: ticks, events and metadata, from finished or unfinished files.

A file whose writer never called ``finish()`` has no summary; the seeking reader cannot open
it, so this falls back to a linear scan that yields every complete chunk.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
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


def read_log(path: Path, topics: set[str] | None = None) -> LogContents:
    """Read a whole log into memory (the logs of this project are minutes, not hours)."""
    if not path.exists():
        raise LogError(f"{path}: no such log file")
    out = LogContents()
    try:
        with path.open("rb") as stream:
            reader = make_reader(stream)
            for _, channel, message in reader.iter_messages(
                topics=sorted(topics) if topics is not None else None, log_time_order=False
            ):
                if topics is None or channel.topic in topics:
                    out.messages.setdefault(channel.topic, []).append(orjson.loads(message.data))
            for meta in reader.iter_metadata():
                out.metadata[meta.name] = json.loads(meta.metadata.get("json", "null"))
        return out
    except (McapError, EOFError, ValueError, MemoryError):
        pass
    out = LogContents(complete=False)
    channels: dict[int, str] = {}
    for record in _linear(path):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Metadata):
            out.metadata[record.name] = json.loads(record.metadata.get("json", "null"))
        else:
            topic = channels.get(record.channel_id, "?")
            if topics is None or topic in topics:
                out.messages.setdefault(topic, []).append(orjson.loads(record.data))
    return out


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
