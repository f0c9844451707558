"""A live view of a run in Foxglove: the log's topics served over the Foxglove WebSocket
protocol (``foxglove-sdk``), with the same JSON Schemas as the MCAP log.

The control thread pays nothing for it: the recorder's writer thread, which encodes every
message for the log anyway, hands the same bytes to the server (:meth:`LiveView.tap`), which
runs in its own process (runbot_hw.live.server) so that the SDK never holds the daemon's
interpreter lock. Nothing waits on the way: a message the server process cannot take at once
is dropped and counted, and the SDK drops a slow client's messages past its backlog
(:data:`BACKLOG`) and the server counts each time that happens. Only loopback is served
unless another address is given.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import select
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runbot_hw.errors import ConfigError
from runbot_hw.live.server import BACKLOG, HEADER, MAX_PACKET, TOPICS

DEFAULT_ADDRESS = "127.0.0.1:8765"
SEND_BUFFER = 1 << 20
"""Bytes queued toward the server process before messages are dropped (≈ 2 s of ticks)."""
STATUS_BYTES = 4096
POLL_S = 0.1
START_TIMEOUT_S = 20.0
CLOSE_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class Address:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


def parse_address(text: str) -> Address:
    """``[HOST:]PORT``; the host defaults to loopback (never another interface unless given)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    host = host.strip("[]") or "127.0.0.1"
    try:
        number = int(port)
    except ValueError:
        raise ConfigError(f"--live {text!r}: expected [HOST:]PORT, e.g. 8765 or "
                          "127.0.0.1:8765") from None
    if not 0 <= number <= 65535:
        raise ConfigError(f"--live {text!r}: port must be in 0–65535")
    return Address(host, number)


class LiveView:
    """The Foxglove server of one run, in its own process; :meth:`tap` feeds it.

    ``tap`` is called by the log's writer thread. It sends each message as one packet,
    without waiting: when the server process is behind and the socket's buffer is full, the
    message is dropped and counted (``dropped``), and the writer goes on.
    """

    def __init__(self, address: Address, name: str = "runbot",
                 control: Path | None = None, console: bool = False) -> None:
        """``control``: the daemon's control socket, through which Foxglove's parameters and
        services reach the run (runbot_hw.live.console); None: a view only. ``console``: they
        may change it (else parameters are read-only and estop the one service)."""
        if importlib.util.find_spec("foxglove") is None:
            raise ConfigError("--live needs foxglove-sdk, which is not installed "
                              "(pip install foxglove-sdk)")
        self.address = address
        self._sock, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "runbot_hw.live.server", str(theirs.fileno()),
                 address.host, str(address.port), name, str(control) if control else "-",
                 "console" if console else "view"],
                pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            theirs.close()
        self._topics = {topic: i for i, topic in enumerate(TOPICS)}
        self._lock = threading.Lock()
        self._server: dict[str, Any] = {}
        self._next_poll = 0.0
        self.sent = 0
        self.dropped = 0
        """Messages the server could not take: it was behind, or one would not fit a packet."""
        self.errors = 0
        self._gone = False
        first = self._first_status()
        if "ready" not in first:
            self.close()
            raise ConfigError(f"--live {address}: cannot serve there: "
                              f"{first.get('error', 'the live view process ended')}")
        self.port = int(first["ready"])

    def _first_status(self) -> dict[str, Any]:
        self._sock.settimeout(START_TIMEOUT_S)
        try:
            packet = self._sock.recv(STATUS_BYTES)
        except OSError:
            packet = b""
        finally:
            self._sock.setblocking(False)
        return json.loads(packet) if packet else {}

    def _poll(self) -> None:
        """Take the server process's newest status packets; never waits, not even for the
        lock (whoever holds it is doing the same)."""
        if not self._lock.acquire(blocking=False):
            return
        try:
            while True:
                try:
                    packet = self._sock.recv(STATUS_BYTES)
                except BlockingIOError:
                    return
                except OSError:
                    packet = b""
                if not packet:
                    self._gone = True
                    return
                self._server = json.loads(packet)
        finally:
            self._lock.release()

    def tap(self, topic: str, data: bytes, log_ns: int) -> None:
        """Forward one encoded message; never blocks nor raises (the log must not suffer)."""
        now = time.monotonic()
        if now >= self._next_poll:
            self._next_poll = now + POLL_S
            self._poll()
        index = self._topics.get(topic)
        if index is None or self._gone or not self._server.get("subscriptions"):
            return
        if len(data) + HEADER.size > MAX_PACKET:
            self.dropped += 1
            return
        try:
            self._sock.send(HEADER.pack(index, log_ns) + data)
            self.sent += 1
        except BlockingIOError:
            self.dropped += 1
        except OSError:  # the server process is gone
            self._gone = True
            self.errors += 1

    @property
    def url(self) -> str:
        """Where a Foxglove client connects (an IPv6 host in brackets)."""
        host = self.address.host
        return f"ws://[{host}]:{self.port}" if ":" in host else f"ws://{host}:{self.port}"

    def send(self, topic: str, data: bytes, log_ns: int, timeout_s: float = 1.0) -> bool:
        """Forward one message, waiting up to ``timeout_s`` for room toward the server: for
        a playback, where no control thread waits behind the caller (a run uses :meth:`tap`).
        False when the message was not taken (a topic the view does not serve, no room)."""
        index = self._topics.get(topic)
        if index is None or self._gone or len(data) + HEADER.size > MAX_PACKET:
            return False
        _read, writable, _error = select.select([], [self._sock], [], timeout_s)
        try:
            if not writable:
                raise BlockingIOError
            self._sock.send(HEADER.pack(index, log_ns) + data)
        except BlockingIOError:
            self.dropped += 1
            return False
        except OSError:
            self._gone = True
            self.errors += 1
            return False
        self.sent += 1
        return True

    def status(self) -> dict[str, Any]:
        """What ``ctl status`` shows: what was sent, dropped, and the server's own counts."""
        self._poll()
        server = self._server
        return {"address": f"{self.address.host}:{self.port}",
                "running": not self._gone and self._process.poll() is None,
                "subscriptions": server.get("subscriptions", 0), "sent": self.sent,
                "dropped": self.dropped,
                "published": server.get("published", 0),
                "errors": self.errors + server.get("errors", 0),
                "client_overflows": server.get("client_overflows", 0),
                "backlog_per_client": BACKLOG}

    def close(self) -> None:
        """End the server process: close our end, then wait for it (kill if it hangs)."""
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        try:
            self._process.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
