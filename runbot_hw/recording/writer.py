"""The MCAP recorder: the control thread only enqueues; a writer thread encodes and writes.

A full queue drops the record and counts it rather than blocking the control loop. Chunks are
small (64 KiB) so a crash loses little and no single ``add_message`` call stalls for long.

A full disk must not cost the log its end: the writer keeps :data:`RESERVE_BYTES` allocated past
the end of the file (``fallocate`` with ``FALLOC_FL_KEEP_SIZE``, Linux). When that reservation
can no longer be extended, the disk is full: the writer logs a ``disk_full`` event into the
reserve, drops ticks and ground truth from then on (counted), and still finishes the file.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import json
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO, Protocol

import orjson
from mcap.writer import CompressionType, Writer

from runbot_hw import __version__
from runbot_hw.controller.pipeline import TickRecord
from runbot_hw.errors import LogError
from runbot_hw.output_files import create_new
from runbot_hw.recording.schemas import (
    EVENT_TOPIC,
    IM_TOPIC,
    TICK_TOPIC,
    TOPIC_SCHEMAS,
    TRUTH_TOPIC,
    event_body,
    flat_metadata,
    tick_message,
)

CHUNK_SIZE = 64 * 1024
PROFILE = "runbot"
RESERVE_BYTES = 1 << 20
"""Disk space kept allocated past the end of the log, for its last events and summary."""

_FALLOC_FL_KEEP_SIZE = 1
_DISK_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}
_libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
_fallocate = getattr(_libc, "fallocate", None)
if _fallocate is not None:
    _fallocate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_longlong, ctypes.c_longlong]


def reserve_space(fd: int, offset: int, length: int) -> None:
    """Allocate disk blocks for ``[offset, offset + length)`` without growing the file.

    Raises OSError: ENOSPC/EDQUOT when the disk is full, EOPNOTSUPP where the filesystem (or
    the OS) cannot reserve."""
    if _fallocate is None:
        raise OSError(errno.EOPNOTSUPP, "fallocate is not available")
    if _fallocate(fd, _FALLOC_FL_KEEP_SIZE, offset, length) != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code))


class LogSink(Protocol):
    """What the control loop writes a log through (:class:`Recorder`, or a test's double)."""

    path: Path
    paths: list[Path]
    written: int
    problem: str | None

    @property
    def dropped(self) -> int: ...

    def tick(self, tick: int, record: TickRecord, timing: dict[str, float | int]) -> None: ...

    def event(self, kind: str, message: str, tick: int | None = None, level: str = "info",
              data: dict[str, Any] | None = None) -> None: ...

    def truth(self, tick: int, t_ns: int, body: dict[str, Any]) -> None: ...

    def im(self, tick: int, t_ns: int, hidden: Any, output: Any) -> None: ...

    def close(self) -> None: ...


SIM_EPOCH_NS = 946_684_800_000_000_000
"""2000-01-01T00:00:00Z: where a simulated run's log times start (its tick 0), so that two
simulated runs opened side by side in Foxglove line up."""
NO_TIMING: dict[str, float | int] = {"lateness_us": 0.0, "read_us": 0.0, "compute_us": 0.0,
                                     "write_us": 0.0, "record_us": 0.0, "missed": 0}
"""The tick's loop timing in a lockstep run, which has no deadline: nothing to measure."""


@dataclass(frozen=True)
class SimulatedTime:
    """A log in the simulated robot's own time: ``log_time`` and ``publish_time`` are the
    epoch plus the board's sample time (its tick times the control period), events are
    stamped with the latest tick's. ``wall_timing``: keep the loop's wall-clock timing of each
    tick (a run paced in real time); without it (lockstep) a tick's timing is zeros and two
    runs of the same seed give the same messages."""

    epoch_ns: int = SIM_EPOCH_NS
    wall_timing: bool = False

    def record(self) -> dict[str, Any]:
        """The log's ``time`` metadata record."""
        epoch = datetime.fromtimestamp(self.epoch_ns / 1e9, UTC).isoformat()
        return {"base": "simulated", "epoch_ns": self.epoch_ns, "epoch_utc": epoch,
                "loop_timing": "wall clock" if self.wall_timing else "none (lockstep)"}


HOST_TIME = {"base": "host", "epoch_ns": 0, "epoch_utc": "1970-01-01T00:00:00+00:00",
             "loop_timing": "wall clock"}
"""The ``time`` record of a log stamped with the host's clock (a board run)."""


class Records:
    """The calls that put records on a log's queue, as (topic, log ns, publish ns, seq,
    body, timing) tuples; ``_put`` decides what a full queue does. Times are the host's
    ``time.time_ns()`` when the call is made, or with ``simulated`` the simulated robot's
    (:class:`SimulatedTime`); the encoding happens wherever the queue goes. Also the counts
    every writer keeps for ``ctl status``."""

    def __init__(self, path: Path, simulated: SimulatedTime | None = None) -> None:
        self.path = path
        self.simulated = simulated
        self._sim_now = simulated.epoch_ns if simulated else 0
        self.paths: list[Path] = []
        """The files written so far (more than one once the log rotates)."""
        self.dropped_queue = 0
        """Records dropped because the writer fell behind (the caller's count)."""
        self.dropped_disk = 0
        """Records dropped because the disk was full (the writer's count)."""
        self.written = 0
        self.problem: str | None = None
        """Why records are being dropped (disk full, write error), for status reports."""

    @property
    def dropped(self) -> int:
        return self.dropped_queue + self.dropped_disk

    def _put(self, item: tuple[Any, ...]) -> None:
        raise NotImplementedError

    def now(self) -> int:
        """The log's time now: the host's clock, or the latest simulated tick's."""
        return self._sim_now if self.simulated else time.time_ns()

    def _stamps(self, t_ns: int) -> tuple[int, int]:
        """(log time, publish time) of a record of board sample time ``t_ns``."""
        if self.simulated is None:
            return time.time_ns(), t_ns
        stamp = self.simulated.epoch_ns + t_ns
        return stamp, stamp

    def tick(self, tick: int, record: TickRecord, timing: dict[str, float | int]) -> None:
        """Queue one tick (called on the control thread; never blocks)."""
        log_ns, pub_ns = self._stamps(record.raw.t_ns)
        if self.simulated is not None:
            self._sim_now = log_ns
            if not self.simulated.wall_timing:
                timing = NO_TIMING
        self._put((TICK_TOPIC, log_ns, pub_ns, tick, record, timing))

    def event(self, kind: str, message: str, tick: int | None = None, level: str = "info",
              data: dict[str, Any] | None = None) -> None:
        """Queue one event; ``data`` carries what replay needs of it (a new w, a gait)."""
        now = self.now()
        self._put((EVENT_TOPIC, now, now, tick or 0,
                   event_body(kind, message, tick, level, now, data), None))

    def truth(self, tick: int, t_ns: int, body: dict[str, Any]) -> None:
        self._put((TRUTH_TOPIC, *self._stamps(t_ns), tick, body, None))

    def im(self, tick: int, t_ns: int, hidden: Any, output: Any) -> None:
        """The IM's weights while it learns (tuples; encoded by the writer)."""
        self._put((IM_TOPIC, *self._stamps(t_ns), tick,
                   {"tick": tick, "hidden": hidden, "output": output}, None))


def create_log_file(path: Path) -> BinaryIO:
    """Create a new log file, and its folder but never the folder's parents. The file is made
    with ``O_CREAT|O_EXCL|O_NOFOLLOW``: a name that is taken already, by a file or by a link
    someone planted to have the log written elsewhere, is refused (FileExistsError), never
    written through."""
    try:
        path.parent.mkdir(exist_ok=True)
        return create_new(path)
    except FileExistsError:
        raise
    except FileNotFoundError:
        raise LogError(f"{path}: cannot create log: folder {path.parent.parent} does not "
                       "exist") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot create log: {exc.strerror}") from None


def new_log_file(path: Path) -> BinaryIO:
    """:func:`create_log_file`, with a taken name as a :class:`LogError`."""
    try:
        return create_log_file(path)
    except FileExistsError:
        raise LogError(f"{path}: cannot create log: the name is taken already (a file or a "
                       "link); it is neither overwritten nor followed") from None


PART_TRIES = 1000
"""Numbered names tried for a log's next part before the run's log gives up."""


def log_path(log_dir: Path, prefix: str = "run") -> Path:
    """A new file in ``log_dir`` named by the UTC start time."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    return log_dir / f"{prefix}-{stamp}.mcap"


class Recorder(Records):
    """Writes ticks, events and ground truth to MCAP from a background thread.

    With ``rotate_bytes`` or ``rotate_s`` the log continues in ``<stem>-001.mcap``, ``-002``…
    once a file is that big or old; each part is a finished, self-describing file. Every file
    is created new (:func:`create_log_file`): a part whose name is taken already goes to the
    next free number, and an event says so.

    ``metadata`` maps a record name (``config``, ``calibration``, ...) to a JSON-ready value,
    stored as MCAP metadata ``{"json": ...}``; ``attachments`` maps a file name to its bytes
    (the YAML files as they were), so a log explains itself; the ``time`` record says which
    clock stamped it (``simulated``: :class:`SimulatedTime`, else the host's).

    ``block``: a full queue waits for the writer instead of dropping (offline writers, such
    as ``replay --out``, that have no tick to keep).
    """

    def __init__(
        self,
        path: Path,
        metadata: Mapping[str, Any] | None = None,
        attachments: Mapping[str, bytes] | None = None,
        queue_size: int = 4096,
        rotate_bytes: int | None = None,
        rotate_s: float | None = None,
        taps: list[Callable[[str, bytes, int], None]] | None = None,
        block: bool = False,
        simulated: SimulatedTime | None = None,
    ) -> None:
        super().__init__(path, simulated)
        self.taps = list(taps or [])
        """Called on the writer thread with (topic, encoded message, log time ns) for each
        message written: the live view. They must not block or raise."""
        self._full = False
        self._closed = False
        self._block = block
        self.rotate_bytes = rotate_bytes
        self.rotate_s = rotate_s
        self._number = 0
        self._metadata = {**dict(metadata or {}),
                          "time": simulated.record() if simulated else HOST_TIME}
        self.result: dict[str, Any] | None = None
        """How the run ended, set by whoever runs it: written as the last metadata record,
        ``result``, at close (what ``log list`` shows without reading the messages)."""
        self._attachments = dict(attachments or {})
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue(maxsize=queue_size)
        self._open_file(path, new_log_file(path))
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def _open_file(self, path: Path, file: BinaryIO, taken: list[Path] | None = None) -> None:
        """Start a file: header, schemas, channels, metadata and attachments."""
        self._file = file
        self.paths.append(path)
        self._opened = time.monotonic()
        self._reserved_to = 0.0
        full = self._reserve()
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                              enable_data_crcs=True)  # the header, metadata and attachments
        self._writer.start(profile=PROFILE, library=f"runbot_hw {__version__}")
        self._channels = {topic: self._channel(topic, schema)
                          for topic, schema in TOPIC_SCHEMAS.items()}
        part = {"part": len(self.paths), "previous": str(self.paths[-2]) if len(self.paths) > 1
                else None}
        for name, value in {**self._metadata, "log_part": part}.items():
            self._writer.add_metadata(name, flat_metadata(value))
        now = self.now()
        for name, data in self._attachments.items():
            self._writer.add_attachment(now, now, name, "application/yaml", data)
        for other in taken or []:
            self._write_event("part_name_taken", f"{other}: the name is taken already (a file "
                              f"or a link), not written through; this part is {path}",
                              "warning")
        if full:
            self._disk_full_event()

    def _next_part(self) -> tuple[Path, BinaryIO, list[Path]]:
        """A new file for the next part: ``<stem>-NNN.mcap``, the next number whose name is
        free; the names found taken on the way."""
        taken: list[Path] = []
        for _ in range(PART_TRIES):
            self._number += 1
            path = self.path.with_name(f"{self.path.stem}-{self._number:03d}.mcap")
            try:
                return path, create_log_file(path), taken
            except FileExistsError:
                taken.append(path)
        raise LogError(f"{self.path}: no free name for the next part: the next {PART_TRIES} "
                       "are taken")

    def _reserve(self) -> bool:
        """Keep RESERVE_BYTES allocated past the end; True when the disk has just filled."""
        end = self._file.tell()
        try:
            reserve_space(self._file.fileno(), end, RESERVE_BYTES)
            self._reserved_to = end + RESERVE_BYTES
            return False
        except OSError as exc:
            self._reserved_to = math.inf  # full, or this filesystem cannot reserve
            if exc.errno not in _DISK_FULL:
                return False
            self._full = True
            self.problem = (f"disk full ({exc.strerror}) after {self.written} records; "
                            "ticks and ground truth are dropped and counted from now on")
            return True

    def _disk_full_event(self) -> None:
        self._write_event("disk_full", f"{self.paths[-1]}: {self.problem}", "error")

    def _write_event(self, kind: str, message: str, level: str) -> None:
        """An event written at once, from the writer's side (not through the queue)."""
        now = self.now()
        self._add(EVENT_TOPIC, now, now, 0, event_body(kind, message, None, level, now))

    def _add(self, topic: str, log_ns: int, pub_ns: int, seq: int, body: Any) -> None:
        data = orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY)  # a numpy number too
        self._writer.add_message(self._channels[topic], log_time=log_ns, data=data,
                                 publish_time=pub_ns, sequence=seq % 2**32)
        self.written += 1
        for tap in self.taps:
            tap(topic, data, log_ns)

    def _maybe_rotate(self) -> None:
        """Finish this file and continue in the next when it is big or old enough. When no
        next file can be made, the log goes on in this one and an event says why."""
        too_big = self.rotate_bytes is not None and self._file.tell() >= self.rotate_bytes
        too_old = self.rotate_s is not None and time.monotonic() - self._opened >= self.rotate_s
        if not (too_big or too_old) or self._full:
            return
        try:
            path, file, taken = self._next_part()
        except LogError as exc:
            self.rotate_bytes = self.rotate_s = None
            self._write_event("rotation_failed", f"{exc}; the log continues in "
                              f"{self.paths[-1]}", "error")
            return
        self._writer.finish()
        self._file.close()
        self._open_file(path, file, taken)

    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        schema_id = self._writer.register_schema(
            name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
        )
        return self._writer.register_channel(topic, "json", schema_id)

    def _put(self, item: tuple[Any, ...]) -> None:
        if self._error is not None:
            self.dropped_queue += 1
            return
        if self._block:
            self._put_final(item)
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped_queue += 1

    def _run(self) -> None:
        try:
            while (item := self._queue.get()) is not None:
                self._write(item)
        except BaseException as exc:  # the control thread learns of it in close()
            self._failed(exc)

    def _failed(self, exc: BaseException) -> None:
        self._error = exc
        self.problem = f"writing the log failed: {exc}"

    def _write(self, item: tuple[Any, ...]) -> None:
        """Encode and write one queued (topic, log ns, publish ns, seq, body, timing) record,
        on the writer thread; a tick's body becomes its message here."""
        topic, log_ns, pub_ns, seq, body = item[:5]
        if topic == TICK_TOPIC:
            body = tick_message(seq, body, item[5])
        if self._full and topic != EVENT_TOPIC:
            self.dropped_disk += 1
            return
        self._add(topic, log_ns, pub_ns, seq, body)
        if self._file.tell() > self._reserved_to - RESERVE_BYTES / 2 and self._reserve():
            self._disk_full_event()
        if self.rotate_bytes is not None or self.rotate_s is not None:
            self._maybe_rotate()

    def _put_final(self, item: tuple[Any, ...] | None) -> None:
        """Queue past the drop policy, without hanging if the writer thread has died."""
        while self._thread.is_alive():
            try:
                self._queue.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        """Drain the queue, write the summary and close the file. Idempotent."""
        if self._closed:  # not self._file.closed: that is briefly true while rotating
            return
        self._closed = True
        self._put_final(None)
        self._thread.join()
        if self.dropped and self._error is None:
            why = ", ".join(f"{n} {cause}" for n, cause in (
                (self.dropped_queue, "while the writer fell behind"),
                (self.dropped_disk, "on a full disk")) if n)
            self._write_event("dropped", f"{self.dropped} records dropped: {why}", "warning")
        try:
            if self._error is None:
                if self.result is not None:
                    self._writer.add_metadata("result", flat_metadata(self.result))
                self._writer.finish()
            self._file.truncate()  # give back the reservation past the end
            self._file.close()
        except OSError as exc:
            self._error = self._error or exc
        finally:
            if not self._file.closed:  # the buffer cannot be written: close without it
                with contextlib.suppress(OSError):
                    self._file.close()
        if self._error is not None:
            self.problem = f"writing the log failed: {self._error}"
            raise LogError(f"{self.paths[-1]}: writing the log failed: {self._error}; "
                           f"{self.written} records written, `runbot log recover` rebuilds "
                           "the file") from self._error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
