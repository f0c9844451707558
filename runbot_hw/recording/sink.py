"""The MCAP log written by a child process: :class:`ProcessRecorder` has the
:class:`~runbot_hw.recording.writer.Recorder`'s interface, but the JSON encoding, the MCAP
chunking and the file writes happen in ``python -m runbot_hw.recording.sink``, which runs an
ordinary ``Recorder`` fed from a socket.

Why: the log is finished even when the process that runs the trial is killed (the child sees
the socket close), and the encoding's ≈ 55 µs of Python per tick leaves the interpreter lock
of the thread that simulates. What stays with the parent: the calling thread packs each tick
and ground-truth record into bytes with a layout learned from the topic's first record
(:mod:`runbot_hw.recording.packing`; a few µs, and nothing left for the collector to walk), and
a feed thread joins what came every :data:`FEED_PERIOD_S` into one socket write. Records that
have no layout (events, the first of each topic, any that do not fit it) are pickled on the
feed thread. The socket is a private pair between the two processes, so unpickling in the
child reads only what the parent wrote.

The control side never blocks: a full queue drops and counts, as the ``Recorder`` does. The
child never drops (it waits for its own writer), so a slow disk backs up into the parent's
queue. When the parent dies, even by SIGKILL, the child sees the socket close and finishes
the file with what it has; it ignores terminal signals (its own session).
"""

from __future__ import annotations

import contextlib
import pickle
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from runbot_hw.errors import LogError
from runbot_hw.recording.packing import Layout, spec_of
from runbot_hw.recording.schemas import EVENT_TOPIC, event_body
from runbot_hw.recording.writer import (
    Message,
    Recorder,
    Records,
    create_log_file,
    topic_message,
)

PROTOCOL = 5
FEED_PERIOD_S = 0.02
"""How often the feed thread takes what the queue holds."""
BATCH = 512
"""Records per frame at most: one socket write for all of them."""
STATUS_S = 0.25
START_TIMEOUT_S = 30.0
CLOSE_TIMEOUT_S = 60.0


_PICKLED = 0
"""A frame's record tag: a length (``_LENGTH``) and a pickle follow. Tags 1–255 are packed
records of the layout with that tag, announced by a pickled ``("layout", tag, spec, topic)``."""
_LENGTH = struct.Struct("<I")


def _pickled(message: Any) -> bytes:
    """One record of a frame, pickled. ``pickle``, not ``marshal``: marshal writes a numpy
    number as its raw bytes, silently."""
    data = pickle.dumps(message, PROTOCOL)
    return bytes((_PICKLED,)) + _LENGTH.pack(len(data)) + data


class FrameReader:
    """The child's side of the frames: the layouts announced so far, and for each a function
    from packed bytes to the :data:`~runbot_hw.recording.writer.Message` the log holds,
    generated on the layout's first packed record (:meth:`Layout.view`; a layout the view
    cannot compile is unpacked and turned into its message as a pickled record is)."""

    def __init__(self, views: bool = True) -> None:
        self.views = views
        """False: every packed record is unpacked, then made its message (the baseline of
        benchmarks/bench_writer_child.py)."""
        self.layouts: dict[int, tuple[Layout, str]] = {}
        self.readers: dict[int, Callable[[Any, int], Message]] = {}
        self.compiled = 0
        """Layouts read through a generated view (for tests and benchmarks)."""

    def messages(self, frame: bytes) -> list[Message]:
        """The messages of one frame, in order; learns the layouts it announces."""
        out: list[Message] = []
        view, offset = memoryview(frame), 0
        while offset < len(frame):
            tag = frame[offset]
            if tag == _PICKLED:
                (length,) = _LENGTH.unpack_from(frame, offset + 1)
                message = pickle.loads(view[offset + 5:offset + 5 + length])
                offset += 5 + length
                if message[0] == "layout":
                    self.layouts[message[1]] = (Layout(message[2], tag=message[1]), message[3])
                else:
                    item = message[1]
                    out.append(topic_message(item[0])(item))
                continue
            reader = self.readers.get(tag) or self._reader(tag, frame, offset)
            out.append(reader(frame, offset))
            offset += self.layouts[tag][0].size
        return out

    def _reader(self, tag: int, frame: bytes, offset: int) -> Callable[[Any, int], Message]:
        """The reader of a layout, made from its first packed record, at ``offset``."""
        layout, topic = self.layouts[tag]
        to_message = topic_message(topic)
        sample = frame[offset:offset + layout.size]
        reader = layout.view(to_message, sample) if self.views else None
        if reader is None:
            def reader(data: Any, offset: int) -> Message:
                return to_message(layout.unpack(data, offset))
        else:
            self.compiled += 1
        self.readers[tag] = reader
        return reader


class ProcessRecorder(Records):
    """A :class:`~runbot_hw.recording.writer.Recorder` in a child process; same calls, same
    file. ``written``, ``dropped_disk``, ``problem`` and ``paths`` are the child's, as of its
    last status (at most :data:`STATUS_S` old, exact after :meth:`close`)."""

    def __init__(
        self,
        path: Path,
        metadata: Mapping[str, Any] | None = None,
        attachments: Mapping[str, bytes] | None = None,
        queue_size: int = 16384,
        rotate_bytes: int | None = None,
        rotate_s: float | None = None,
    ) -> None:
        super().__init__(path)
        self.paths = [path]
        self._closed = False
        self._closing = threading.Event()
        self._error: str | None = None
        create_log_file(path).close()  # a path that cannot be a log is refused here, at once
        mine, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "runbot_hw.recording.sink", str(child.fileno())],
                pass_fds=[child.fileno()], stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            child.close()
        self._conn = Connection(mine.detach())
        self._conn.send_bytes(pickle.dumps({
            "path": str(path), "metadata": dict(metadata or {}),
            "attachments": dict(attachments or {}), "queue_size": queue_size,
            "rotate_bytes": rotate_bytes, "rotate_s": rotate_s}, PROTOCOL))
        # A deque: append and popleft need no lock; the feed thread polls it on a clock.
        self._pending: deque[tuple[Any, ...] | bytes] = deque()
        self._limit = queue_size
        self._layouts: dict[str, Layout] = {}
        """A layout per topic, made by the feed thread from the topic's first record; the
        calling thread packs every later record of that shape itself."""
        self._unlaid: set[str] = set()
        self._unloggable = 0  # the feed thread's count: records pickle refused
        self._refused: str | None = None  # and why, the last time
        self._early: list[bytes] | None = []
        """Frames made before the child is ready: its start (≈ 0.5 s of imports) overlaps
        the run, and the topics get their layouts from their first records meanwhile."""
        self.unpacked = 0
        """Records sent pickled (the first of each topic, events, any that did not fit)."""
        self._thread = threading.Thread(target=self._feed, name="mcap-feed", daemon=True)
        self._thread.start()

    @property
    def dropped(self) -> int:
        return self.dropped_queue + self.dropped_disk + self._unloggable

    # -- the calling thread: the Recorder's calls ------------------------------------------

    def _put(self, item: tuple[Any, ...]) -> None:
        if self._error is not None or self._closed or len(self._pending) >= self._limit:
            self.dropped_queue += 1
            return
        layout = self._layouts.get(item[0])
        if layout is not None:
            packed = layout.pack(item)
            if packed is not None:
                self._pending.append(packed)
                return
        self._pending.append(item)  # the feed thread pickles it

    # -- the feed thread -----------------------------------------------------------------

    def _status(self, timeout: float = 0.0, until: str | None = None) -> dict[str, Any] | None:
        """Take the child's status messages, waiting up to ``timeout`` for the first, or with
        ``until`` for one with that key (``ready``, ``closed``; an ``error`` ends the wait
        too); the newest, or None when the child is gone."""
        newest: dict[str, Any] | None = {}
        deadline = time.monotonic() + timeout
        try:
            while self._conn.poll(max(0.0, deadline - time.monotonic())):
                if until is None:
                    deadline = 0.0
                newest = pickle.loads(self._conn.recv_bytes())
                assert newest is not None
                self.written = newest.get("written", self.written)
                self.dropped_disk = newest.get("dropped_disk", self.dropped_disk)
                self.problem = newest.get("problem", self.problem) or self._refused
                self.paths = [Path(p) for p in newest.get("paths", self.paths)]
                if (until and until in newest) or "error" in newest:
                    return newest
        except (EOFError, OSError):
            return None
        return newest

    def _feed(self) -> None:
        next_status = 0.0
        started = time.monotonic()
        try:
            pending = self._pending
            while True:
                # Wake on a clock, not per record: a wake-up per put would hand the
                # interpreter lock back and forth with the thread that puts.
                closing = self._closing.wait(FEED_PERIOD_S)
                while pending:
                    batch = [pending.popleft() for _ in range(min(len(pending), BATCH))]
                    frame = b"".join([record if isinstance(record, bytes)
                                      else self._encode(record) for record in batch])
                    if self._early is None:
                        self._conn.send_bytes(frame)
                    else:
                        self._early.append(frame)
                if self._early is not None:
                    left = started + START_TIMEOUT_S - time.monotonic()
                    first = self._status(max(0.0, left) if closing else 0.0, until="ready")
                    if first is None or "error" in first:
                        raise LogError(first["error"] if first else
                                       f"{self.path}: the log writer process did not start")
                    if "ready" not in first:
                        if closing or left <= 0:
                            raise LogError(f"{self.path}: the log writer process did not "
                                           f"start within {START_TIMEOUT_S:g} s")
                        continue
                    for frame in self._early:
                        self._conn.send_bytes(frame)
                    self._early = None
                if closing:
                    self._conn.send_bytes(b"")  # the end
                    return
                now = time.monotonic()
                if now >= next_status:
                    next_status = now + STATUS_S
                    if self._status() is None:
                        raise LogError(self._broken("the log writer process ended"))
        except LogError as exc:  # its message names the file
            self._error = str(exc)
        except (OSError, ValueError) as exc:
            self._error = self._broken(str(exc))
        self.problem = self._error or self._refused

    def _encode(self, item: tuple[Any, ...]) -> bytes:
        """A record that came as an object: pickled, and the first of its topic also gives
        the topic its layout (announced before any record packed with it). One that cannot
        be pickled is counted, and a ``dropped`` event takes its place in the log."""
        self.unpacked += 1
        try:
            data = _pickled(("item", item))
        except (pickle.PicklingError, TypeError, AttributeError, RecursionError) as exc:
            self._unloggable += 1
            self.problem = self._refused = (f"{self.path}: a {item[0]} record cannot be "
                                            f"logged: {exc}")
            now = time.time_ns()
            return _pickled(("item", (EVENT_TOPIC, now, now, item[3], event_body(
                "dropped", self._refused, None, "warning", now), None)))
        topic = item[0]
        if topic in self._layouts or topic in self._unlaid or len(self._layouts) >= 255:
            return data
        spec = spec_of(item)
        if spec is None:
            self._unlaid.add(topic)
            return data
        layout = Layout(spec, tag=len(self._layouts) + 1)
        data += _pickled(("layout", layout.tag, spec, topic))
        self._layouts[topic] = layout  # from here on the calling thread packs this topic
        return data

    def _broken(self, why: str) -> str:
        return (f"{self.paths[-1]}: writing the log failed: {why}; {self.written} records "
                "written, `runbot log recover` rebuilds the file")

    def close(self) -> None:
        """Drain the queue, let the child finish the file, and wait for it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.dropped_queue:
            now = time.time_ns()
            self._pending.append((EVENT_TOPIC, now, now, 0, event_body(
                "dropped", f"{self.dropped_queue} records dropped while the writer process "
                "fell behind", None, "warning", now), None))
        self._closing.set()
        self._thread.join()
        final = self._status(CLOSE_TIMEOUT_S, until="closed") if self._error is None else None
        self._conn.close()
        try:
            code = self._process.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._process.kill()
            code = self._process.wait()
        if final is not None and "error" in final:
            self._error = final["error"]
        elif self._error is None and (final is None or "closed" not in final):
            self._error = self._broken(f"the log writer process ended with status {code}")
        if self._error is not None:
            self.problem = self._error
            raise LogError(self._error)

    def __enter__(self) -> ProcessRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- the child process ----------------------------------------------------------------------

def serve(conn: Connection) -> int:
    """Run a Recorder fed from ``conn`` until the parent says so or goes away."""
    setup = pickle.loads(conn.recv_bytes())
    try:
        recorder = Recorder(Path(setup["path"]), setup["metadata"], setup["attachments"],
                            queue_size=setup["queue_size"], rotate_bytes=setup["rotate_bytes"],
                            rotate_s=setup["rotate_s"], thread=False)
    except LogError as exc:
        conn.send_bytes(pickle.dumps({"error": str(exc)}))
        return 1

    def status(**extra: Any) -> bytes:
        return pickle.dumps({"written": recorder.written, "dropped_disk": recorder.dropped_disk,
                              "problem": recorder.problem,
                              "paths": [str(p) for p in recorder.paths], **extra})

    frames = FrameReader()
    conn.send_bytes(status(ready=True))
    next_status = time.monotonic() + STATUS_S
    while True:
        try:
            frame = conn.recv_bytes()
        except (EOFError, OSError):
            frame = b""  # the parent is gone: finish the file with what came
        if not frame:
            break
        for message in frames.messages(frame):
            recorder.put_message(message)
        if time.monotonic() >= next_status:
            next_status = time.monotonic() + STATUS_S
            with contextlib.suppress(OSError):
                conn.send_bytes(status())
    try:
        recorder.close()
    except LogError as exc:
        with contextlib.suppress(OSError):
            conn.send_bytes(status(error=str(exc)))
        return 1
    with contextlib.suppress(OSError):
        conn.send_bytes(status(closed=True))
    return 0


def main() -> int:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)  # the parent decides; its death is the socket's EOF
    if len(sys.argv) != 2 or not sys.argv[1].isdigit():
        print("usage: python -m runbot_hw.recording.sink FD (started by ProcessRecorder, "
              "with its socket's descriptor)", file=sys.stderr)
        return 2
    return serve(Connection(int(sys.argv[1])))


if __name__ == "__main__":
    sys.exit(main())
