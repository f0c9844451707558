"""What the daemon needs from its surroundings: systemd's notify protocol and the control
socket. Both run on the asyncio side; the control thread only sees queued commands.

sd_notify is a datagram to the Unix socket named by ``$NOTIFY_SOCKET`` (a leading ``@`` means
the abstract namespace); no C bindings needed. WATCHDOG=1 is sent only while the control loop's
heartbeat is fresh, so a hung loop lets systemd's watchdog fire.

The control socket speaks JSON lines: ``{"cmd": "status"}``, ``{"cmd": "set", "key": "w",
"value": 0.05}``, ``{"cmd": "set", "key": "gait", "value": "default"}``, and ``start``,
``stop``, ``estop``, ``reset``, ``heartbeat`` (with ``runbot run --heartbeat S`` a request
from a peer that may command must arrive at least every S seconds or the loop latches). Each
request gets one reply line, ``{"ok": true, "result": …}`` or ``{"ok": false, "error": "…",
"kind": K}`` where K says why: ``input`` (a malformed or invalid request: it never reaches the
loop), ``state`` (valid, but not now: start while latched), ``busy`` (the loop's command
queue is full, it did not answer in time, or every client slot is taken), ``permission``
(this peer may only ask ``status`` and send ``estop``: runbot_hw.daemon.socket_access).
``status`` is served from what the control thread publishes, never by the loop itself, so no
number of clients can take ticks from it; an ``estop`` is served past the client limit.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
import socket
import stat
import time
from pathlib import Path
from typing import Any

from runbot_hw.daemon.command_table import (
    BY_NAME,
    CommandNotNow,
    CommandRefused,
    LoopBusy,
    from_request,
)
from runbot_hw.daemon.control_loop import ControlLoop
from runbot_hw.daemon.socket_access import (
    OPEN_COMMANDS,
    Access,
    Peer,
    bind_socket,
    peer_of,
    prepare_socket_path,
    user_folder,
)
from runbot_hw.json_limits import check_depth

MAX_LINE = 32768
"""The longest request line: a note of the most characters ``check_note`` allows fits, even
with every character \\u-escaped as a surrogate pair (12 bytes)."""
STATUS_MAX_AGE_S = 0.05
"""A status reply is rebuilt at most this often; clients asking faster get the same one."""
REPLY_TIMEOUT_S = 2.0
MAX_CLIENTS = 64
"""Connections served at once. Past them, :data:`ESTOP_SLOTS` more are read for one request:
an ``estop`` is served, anything else told the daemon is busy; past those, busy at once."""
ESTOP_SLOTS = 16
ESTOP_WAIT_S = 2.0
"""How long a connection past :data:`MAX_CLIENTS` has to send its ``estop``."""
IDLE_TIMEOUT_S = 30.0
"""A connection that sends no request, or reads no reply, for this long is closed."""
REFUSAL_LOG_S = 1.0
"""Permission refusals are logged at most this often (with a count of those in between)."""

log = logging.getLogger(__name__)

class Notifier:
    """sd_notify over $NOTIFY_SOCKET; does nothing when not run by systemd."""

    def __init__(self, address: str | None = None) -> None:
        address = address if address is not None else os.environ.get("NOTIFY_SOCKET", "")
        self.address = "\0" + address[1:] if address.startswith("@") else address
        self._sock: socket.socket | None = None
        if self.address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            # a supervisor that stops reading must not stall the daemon: a message that
            # does not fit its queue is dropped (a WATCHDOG=1 missed is what it would see)
            self._sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def send(self, **fields: str) -> None:
        if self._sock is None:
            return
        message = "\n".join(f"{k}={v}" for k, v in fields.items())
        with contextlib.suppress(OSError):  # systemd went away: nothing to do about it here
            self._sock.sendto(message.encode(), self.address)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_interval_s() -> float | None:
    """Half of systemd's WatchdogSec (from $WATCHDOG_USEC), when the watchdog is on."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and int(pid) != os.getpid()):
        return None
    return int(usec) / 2e6


def status_line(status: dict[str, Any]) -> str:
    t = status["timing"]
    timing = (f"lateness p50/p99/max {t.get('lateness_p50_us', 0):.0f}/"
              f"{t.get('lateness_p99_us', 0):.0f}/{t.get('lateness_max_us', 0):.0f} µs"
              if t else "no ticks yet")
    fault = f" FAULT: {status['fault']}" if status["fault"] else ""
    log = status.get("log") or {}
    problem = f" LOG: {log['problem']}" if log.get("problem") else ""
    return (f"{status['state']} tick {status['tick']} missed {status['missed']} "
            f"w={status['w']:g} {timing}{fault}{problem}")


async def supervise(loop: ControlLoop, notifier: Notifier, period_s: float, done: asyncio.Event,
                    heartbeat_timeout_s: float = 0.5) -> None:
    """Send STATUS once a second and WATCHDOG while the loop's heartbeat is fresh."""
    interval = watchdog_interval_s()
    last_status = 0.0
    while not done.is_set():
        now = time.monotonic()
        fresh = time.monotonic_ns() - loop.heartbeat_ns < heartbeat_timeout_s * 1e9
        if interval is not None and fresh:
            notifier.send(WATCHDOG="1")
        if now - last_status >= 1.0:
            last_status = now
            notifier.send(STATUS=status_line(loop.status()))
        wait = min(period_s, interval) if interval else period_s
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(done.wait(), wait)


def parse_request(line: bytes) -> tuple[str, Any]:
    """A request line to (command, argument); ValueError with a reason when it is not one."""
    check_depth(line, "not a request")
    try:
        request = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not a JSON line: {exc}") from None
    except RecursionError:
        raise ValueError("not a request: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise ValueError(f"not a request: {exc}") from None
    return from_request(request)


class ControlServer:
    """The Unix control socket (mode 0660 in a folder only the daemon's user can change; see
    runbot_hw.daemon.socket_access), serving at most :data:`MAX_CLIENTS` connections plus
    :data:`ESTOP_SLOTS` that may only send ``estop``."""

    def __init__(self, loop: ControlLoop, path: Path, access: Access | None = None) -> None:
        self.loop = loop
        self.path = path
        self.access = access or Access.for_daemon(None)
        self._server: asyncio.AbstractServer | None = None
        self._status: tuple[float, dict[str, Any], bytes] = (-1.0, {}, b"")
        self._clients = 0
        self._estop_clients = 0
        self._inode: int | None = None
        self._refusals = Refusals(loop)

    async def start(self) -> None:
        prepare_socket_path(self.path)
        sock = bind_socket(self.path)
        self._inode = os.lstat(self.path).st_ino
        self._server = await asyncio.start_unix_server(self._client, sock=sock, limit=MAX_LINE)

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        self._refusals.flush()
        with contextlib.suppress(FileNotFoundError):
            if os.lstat(self.path).st_ino == self._inode:  # never another daemon's socket
                self.path.unlink()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            peer = peer_of(writer.get_extra_info("socket"))
        except OSError:
            writer.close()
            return
        if self._clients >= MAX_CLIENTS:
            await self._estop_only(reader, writer, peer)
            return
        self._clients += 1
        try:
            await self._serve(reader, writer, peer)
        except (ConnectionError, TimeoutError):
            pass
        finally:
            self._clients -= 1
            writer.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                     peer: Peer) -> None:
        """Requests of one connection until it closes, idles :data:`IDLE_TIMEOUT_S` or sends
        a line too long."""
        commander = self.access.may_command(peer)
        while True:
            try:
                line = await asyncio.wait_for(reader.readline(), IDLE_TIMEOUT_S)
            except (ValueError, asyncio.LimitOverrunError):
                await _send(writer, {"ok": False, "kind": "input",
                                     "error": "request line too long"})
                return
            if not line:
                return
            if line.strip() == b'{"cmd": "status"}':  # what `ctl status` and pollers send
                if commander:  # a heartbeat only from whoever may command
                    self.loop.client_seen_ns = time.monotonic_ns()
                await _send_bytes(writer, self.status_reply())
                continue
            await _send(writer, await self.handle(line, peer))

    async def _estop_only(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                          peer: Peer) -> None:
        """A connection past :data:`MAX_CLIENTS`: one request within :data:`ESTOP_WAIT_S`,
        served if it is ``estop``; anything else is told the daemon is busy."""
        busy = {"ok": False, "kind": "busy", "error": f"{MAX_CLIENTS} clients connected "
                "already; only estop is served beyond that"}
        try:
            if self._estop_clients >= ESTOP_SLOTS:
                await _send(writer, busy)
                return
            self._estop_clients += 1
            try:
                line = await asyncio.wait_for(reader.readline(), ESTOP_WAIT_S)
                try:
                    cmd, _ = parse_request(line)
                except ValueError:
                    cmd = None
                await _send(writer, await self.handle(line, peer) if cmd == "estop" else busy)
            finally:
                self._estop_clients -= 1
        except (ConnectionError, TimeoutError, ValueError, asyncio.LimitOverrunError):
            pass
        finally:
            writer.close()

    def status(self) -> dict[str, Any]:
        """The loop's published status, rebuilt at most every STATUS_MAX_AGE_S."""
        now = time.monotonic()
        built, status, _ = self._status
        if now - built >= STATUS_MAX_AGE_S:
            status = self.loop.status()
            self._status = (now, status, b"")
        return status

    def status_reply(self) -> bytes:
        """The whole reply line to ``status``, encoded once per rebuild."""
        status = self.status()
        line = self._status[2]
        if not line:
            line = json.dumps({"ok": True, "result": status}).encode() + b"\n"
            self._status = (self._status[0], status, line)
        return line

    async def handle(self, line: bytes, peer: Peer | None = None) -> dict[str, Any]:
        """The reply to one request line from ``peer`` (None: this process, trusted)."""
        try:
            cmd, arg = parse_request(line)
        except ValueError as exc:
            return {"ok": False, "error": str(exc), "kind": "input"}
        if peer is not None and not self.access.may_command(peer):
            if cmd not in OPEN_COMMANDS:
                return self._refusals.refuse(peer, BY_NAME[cmd].words, self.access)
        else:
            self.loop.client_seen_ns = time.monotonic_ns()  # any request is a heartbeat
        if cmd == "status":
            return {"ok": True, "result": self.status()}
        try:
            result = await submit(self.loop, cmd, arg)
        except TimeoutError:
            return {"ok": False, "kind": "busy",
                    "error": f"the control loop did not answer within {REPLY_TIMEOUT_S:g} s"}
        except LoopBusy as exc:
            return {"ok": False, "error": str(exc), "kind": "busy"}
        except CommandNotNow as exc:
            return {"ok": False, "error": str(exc), "kind": "state"}
        except CommandRefused as exc:
            return {"ok": False, "error": str(exc), "kind": "input"}
        self._status = (-1.0, {}, b"")  # the next status shows what this command changed
        return {"ok": True, "result": result}


async def submit(loop: ControlLoop, cmd: str, arg: Any = None) -> Any:
    """A command's result from the control loop, within :data:`REPLY_TIMEOUT_S`. An
    ``estop`` that finds the command queue full is queued again every millisecond until it
    is taken: no number of waiting commands keeps it out."""
    deadline = time.monotonic() + REPLY_TIMEOUT_S
    while True:
        future = loop.submit(cmd, arg)
        busy = future.done() and isinstance(future.exception(), LoopBusy)
        if not busy or cmd != "estop" or time.monotonic() >= deadline:
            break
        await asyncio.sleep(0.001)
    left = max(deadline - time.monotonic(), 0.0)
    return await asyncio.wait_for(asyncio.wrap_future(future), left)


class Refusals:
    """Commands refused for lack of permission: each is answered; they are logged as
    ``permission`` events at most once per :data:`REFUSAL_LOG_S`, with a count of the rest,
    so that a client cannot flood the log."""

    def __init__(self, loop: ControlLoop) -> None:
        self.loop = loop
        self.unlogged = 0
        self.last: str | None = None
        self.logged_at = -math.inf

    def refuse(self, peer: Peer, words: str, access: Access) -> dict[str, Any]:
        self.unlogged += 1
        self.last = f"refused {words!r} from {peer}"
        if time.monotonic() - self.logged_at >= REFUSAL_LOG_S:
            self.flush()
        return {"ok": False, "kind": "permission",
                "error": f"{peer} may not send {words!r}: only {access.who()} may; anyone who "
                         "can connect may send status and estop"}

    def flush(self) -> None:
        if not self.unlogged or self.last is None:
            return
        more = f" ({self.unlogged - 1} more refused since the last report)" \
            if self.unlogged > 1 else ""
        log.warning(f"control socket: {self.last}{more}")
        if self.loop.recorder:
            self.loop.recorder.event("permission", self.last + more, level="warning")
        self.unlogged, self.logged_at = 0, time.monotonic()


async def _send(writer: asyncio.StreamWriter, reply: dict[str, Any]) -> None:
    await _send_bytes(writer, json.dumps(reply).encode() + b"\n")


async def _send_bytes(writer: asyncio.StreamWriter, data: bytes) -> None:
    """Write a reply; a client that stops reading for :data:`IDLE_TIMEOUT_S` is dropped."""
    writer.write(data)
    await asyncio.wait_for(writer.drain(), IDLE_TIMEOUT_S)


SERVICE_SOCKET = Path("/run/runbot/control.sock")
"""Where the service's daemon listens: ``RuntimeDirectory=runbot`` of runbot.service."""


def default_socket_path() -> Path:
    """The socket ``runbot run`` serves by default: in ``$RUNTIME_DIRECTORY`` (set by systemd
    from the unit's ``RuntimeDirectory=``), else in the per-user folder."""
    runtime = os.environ.get("RUNTIME_DIRECTORY")
    if runtime:
        return Path(runtime.split(":")[0]) / "control.sock"
    return user_folder() / "control.sock"


def find_socket(service: Path = SERVICE_SOCKET, own: Path | None = None) -> Path:
    """The socket ``runbot ctl`` talks to by default: the service's when it is there, else
    this user's own daemon's; the service's again when its folder exists but this user may
    not look inside (so that the error names the service's socket)."""
    own = own or default_socket_path()
    try:
        if stat.S_ISSOCK(os.stat(service).st_mode):
            return service
    except PermissionError:
        return own if _is_socket(own) else service
    except OSError:
        pass
    return own


def _is_socket(path: Path) -> bool:
    try:
        return stat.S_ISSOCK(os.stat(path).st_mode)
    except OSError:
        return False

