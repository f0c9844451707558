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
            for _, channel, message in reader.iter_messages(log_time_order=False):
                if topics is None or channel.topic in topics:
                    out.messages.setdefault(channel.topic, []).append(json.loads(message.data))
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
                out.messages.setdefault(topic, []).append(json.loads(record.data))
    return out
