"""What the daemon needs from its surroundings: systemd's notify protocol and the control
socket. Both run on the asyncio side; the control thread only sees queued commands.

sd_notify is a datagram to the Unix socket named by ``$NOTIFY_SOCKET`` (a leading ``@`` means
the abstract namespace); no C bindings needed. WATCHDOG=1 is sent only while the control loop's
heartbeat is fresh, so a hung loop lets systemd's watchdog fire.

The control socket speaks JSON lines: ``{"cmd": "status"}``, ``{"cmd": "set", "key": "w",
"value": 0.05}``, ``{"cmd": "set", "key": "gait", "value": "default"}``, and ``start``,
``stop``, ``estop``, ``reset``, ``heartbeat`` (with ``runbot run --heartbeat S`` any request
must arrive at least every S seconds or the loop latches). Each request gets one reply line,
``{"ok": true, "result": …}`` or ``{"ok": false, "error": "…", "kind": K}`` where K says why:
``input`` (a malformed or invalid request: it never reaches the loop), ``state`` (valid, but
not now: start while latched), ``busy`` (the loop's command queue is full, or it did not
answer in time). ``status`` is served from what the control thread publishes, never by the
loop itself, so no number of clients can take ticks from it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from runbot_hw.daemon.command_table import CommandNotNow, CommandRefused, LoopBusy, from_request
from runbot_hw.daemon.control_loop import ControlLoop
from runbot_hw.errors import ConfigError

MAX_LINE = 4096
STATUS_MAX_AGE_S = 0.05
"""A status reply is rebuilt at most this often; clients asking faster get the same one."""
REPLY_TIMEOUT_S = 2.0
MAX_CLIENTS = 64
"""Connections served at once; more are told the daemon is busy and closed."""



class Notifier:
    """sd_notify over $NOTIFY_SOCKET; does nothing when not run by systemd."""

    def __init__(self, address: str | None = None) -> None:
        address = address if address is not None else os.environ.get("NOTIFY_SOCKET", "")
        self.address = "\0" + address[1:] if address.startswith("@") else address
        self._sock: socket.socket | None = None
        if self.address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)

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
    """The Unix control socket (mode 0660)."""

    def __init__(self, loop: ControlLoop, path: Path) -> None:
        self.loop = loop
        self.path = path
        self._server: asyncio.AbstractServer | None = None
        self._status: tuple[float, dict[str, Any], bytes] = (-1.0, {}, b"")
        self._clients = 0

    async def start(self) -> None:
        prepare_socket_path(self.path)
        self._server = await asyncio.start_unix_server(self._client, str(self.path),
                                                       limit=MAX_LINE)
        os.chmod(self.path, 0o660)

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        self.path.unlink(missing_ok=True)

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self._clients >= MAX_CLIENTS:
            with contextlib.suppress(ConnectionError):
                await self._reply(writer, {"ok": False, "kind": "busy", "error":
                                           f"{MAX_CLIENTS} clients connected already"})
            writer.close()
            return
        self._clients += 1
        try:
            while True:
                try:
                    line = await reader.readline()
                except (ValueError, asyncio.LimitOverrunError):
                    await self._reply(writer, {"ok": False, "kind": "input",
                                               "error": "request line too long"})
                    break
                if not line:
                    break
                if line.strip() == b'{"cmd": "status"}':  # what `ctl status` and pollers send
                    self.loop.client_seen_ns = time.monotonic_ns()
                    writer.write(self.status_reply())
                    await writer.drain()
                    continue
                await self._reply(writer, await self.handle(line))
        except ConnectionError:
            pass
        finally:
            self._clients -= 1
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

    async def handle(self, line: bytes) -> dict[str, Any]:
        self.loop.client_seen_ns = time.monotonic_ns()  # any request is a heartbeat
        try:
            cmd, arg = parse_request(line)
        except ValueError as exc:
            return {"ok": False, "error": str(exc), "kind": "input"}
        if cmd == "status":
            return {"ok": True, "result": self.status()}
        try:
            future = asyncio.wrap_future(self.loop.submit(cmd, arg))
            result = await asyncio.wait_for(future, REPLY_TIMEOUT_S)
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

    @staticmethod
    async def _reply(writer: asyncio.StreamWriter, reply: dict[str, Any]) -> None:
        writer.write(json.dumps(reply).encode() + b"\n")
        await writer.drain()


def default_socket_path() -> Path:
    runtime = os.environ.get("RUNTIME_DIRECTORY")
    if runtime:
        return Path(runtime.split(":")[0]) / "control.sock"
    return Path(f"/tmp/runbot-{os.getuid()}") / "control.sock"


def prepare_socket_path(path: Path) -> None:
    """Make ``path`` free for a new control socket, or refuse (:class:`ConfigError`): a path
    that exists and is not a socket is never removed, and a socket that a running daemon
    answers on means another daemon is running. A dead socket is removed. Only the default
    folder (/tmp/runbot-UID, mode 0700) is created; any other folder must exist."""
    default_dir = Path(f"/tmp/runbot-{os.getuid()}")
    if path.parent == default_dir and not os.environ.get("RUNTIME_DIRECTORY"):
        default_dir.mkdir(mode=0o700, exist_ok=True)
    if not path.parent.is_dir():
        raise ConfigError(f"{path}: control socket folder {path.parent} does not exist")
    if path.is_socket():
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
            probe.settimeout(0.5)
            try:
                probe.connect(str(path))
            except OSError:
                path.unlink()  # nobody listens: left over from a daemon that was killed
                return
        raise ConfigError(f"{path}: another daemon is running (it answers on this socket); "
                          "stop it or pass another --socket")
    if path.exists() or path.is_symlink():
        raise ConfigError(f"{path}: exists and is not a socket; refusing to replace it")


def request(path: Path, line: dict[str, Any], timeout: float = 5.0) -> dict[str, Any]:
    """One request to a running daemon (the `runbot ctl` client)."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout)
        sock.connect(str(path))
        sock.sendall(json.dumps(line).encode() + b"\n")
        data = b""
        while not data.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
    return json.loads(data)
