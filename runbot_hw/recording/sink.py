"""The MCAP log written by a child process: :class:`ProcessRecorder` has the
:class:`~runbot_hw.recording.writer.Recorder`'s interface, but the JSON encoding, the MCAP
chunking and the file writes happen in ``python -m runbot_hw.recording.sink``, which runs an
ordinary ``Recorder`` fed from a socket.

Why: the log is finished even when the process that runs the trial is killed (the child sees
the socket close), and the encoding's ≈ 55 µs of Python per tick leaves the interpreter lock
of the thread that simulates. The parent's share is the queue put on the calling thread and,
on a feed thread, turning records into builtins
(:func:`~runbot_hw.recording.schemas.tick_fields`) and one ``pickle`` per batch. Measured on
a 2-core VM it is no faster than the writer thread (docs/benchmarks.md): producing the records
costs the simulating thread as much as the encoding did. The socket is a private pair
between the two processes, so unpickling in the child reads only what the parent wrote.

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
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from runbot_hw.errors import LogError
from runbot_hw.recording.schemas import (
    EVENT_TOPIC,
    TICK_TOPIC,
    event_body,
    tick_fields,
    tick_from_fields,
)
from runbot_hw.recording.writer import Recorder, Records, create_log_file

PROTOCOL = 5
FEED_PERIOD_S = 0.02
"""How often the feed thread takes what the queue holds."""
BATCH = 512
"""Records per frame at most: one pickle and one socket write for all of them."""
STATUS_S = 0.25
START_TIMEOUT_S = 30.0
CLOSE_TIMEOUT_S = 60.0


def _frame(items: list[tuple[Any, ...]]) -> bytes:
    """One batch for the socket. ``pickle``, not ``marshal``: marshal writes a numpy number
    as its raw bytes, silently."""
    return pickle.dumps([(topic, log_ns, pub_ns, seq,
                          tick_fields(body) if topic == TICK_TOPIC else body, timing)
                         for topic, log_ns, pub_ns, seq, body, timing in items], PROTOCOL)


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
        # The child's start (≈ 0.15 s of imports) overlaps the run: records wait in the queue,
        # a deque (append and popleft need no lock; the feed thread polls it on a clock).
        self._pending: deque[tuple[Any, ...]] = deque()
        self._limit = queue_size
        self._thread = threading.Thread(target=self._feed, name="mcap-feed", daemon=True)
        self._thread.start()

    # -- the calling thread: the Recorder's calls ------------------------------------------

    def _put(self, item: tuple[Any, ...]) -> None:
        if self._error is not None or self._closed or len(self._pending) >= self._limit:
            self.dropped_queue += 1
            return
        self._pending.append(item)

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
                self.problem = newest.get("problem", self.problem)
                self.paths = [Path(p) for p in newest.get("paths", self.paths)]
                if (until and until in newest) or "error" in newest:
                    return newest
        except (EOFError, OSError):
            return None
        return newest

    def _feed(self) -> None:
        next_status = 0.0
        try:
            first = self._status(START_TIMEOUT_S, until="ready")
            if first is None or "error" in first:
                raise LogError(first["error"] if first else
                               f"{self.path}: the log writer process did not start")
            pending = self._pending
            while True:
                # Wake on a clock, not per record: a wake-up per put would hand the
                # interpreter lock back and forth with the thread that puts.
                closing = self._closing.wait(FEED_PERIOD_S)
                while pending:
                    batch = [pending.popleft() for _ in range(min(len(pending), BATCH))]
                    self._conn.send_bytes(_frame(batch))
                if closing:
                    self._conn.send_bytes(pickle.dumps(None, PROTOCOL))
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
        self.problem = self._error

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
                            rotate_s=setup["rotate_s"])
    except LogError as exc:
        conn.send_bytes(pickle.dumps({"error": str(exc)}))
        return 1

    def status(**extra: Any) -> bytes:
        return pickle.dumps({"written": recorder.written, "dropped_disk": recorder.dropped_disk,
                              "problem": recorder.problem,
                              "paths": [str(p) for p in recorder.paths], **extra})

    conn.send_bytes(status(ready=True))
    next_status = time.monotonic() + STATUS_S
    while True:
        try:
            frame = pickle.loads(conn.recv_bytes())
        except (EOFError, OSError):
            frame = None  # the parent is gone: finish the file with what came
        if frame is None:
            break
        for topic, log_ns, pub_ns, seq, body, timing in frame:
            if topic == TICK_TOPIC:
                body = tick_from_fields(body)
            recorder.put_waiting((topic, log_ns, pub_ns, seq, body, timing))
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
