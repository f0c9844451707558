"""The live view's server process: serves the log's topics to Foxglove with ``foxglove-sdk``.

It runs apart from the daemon (started by :class:`runbot_hw.live.view.LiveView`) so that the SDK's
threads, its per-client queues and the Python logging its Rust core calls back into never
take the daemon's interpreter lock. It reads one message per packet from a ``SOCK_SEQPACKET``
socket (:data:`HEADER`, then the encoded bytes), and sends back small JSON status packets: the
first says ``ready`` (with the port) or ``error``; later ones count subscriptions, messages
published and each time a client's outbox overflowed. It ends when the daemon closes its end.

    python -m runbot_hw.live.server FD HOST PORT NAME [CONTROL_SOCKET [console|view]]
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import re
import signal
import socket
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

from runbot_hw.live.console import Console, request_schema
from runbot_hw.recording.schemas import TOPIC_SCHEMAS
from runbot_hw.terminal import printable

HEADER = struct.Struct("<BQ")
"""Topic index into :data:`TOPICS`, log time in integer nanoseconds."""
TOPICS = tuple(TOPIC_SCHEMAS)
MAX_PACKET = 1 << 20
BACKLOG = 1024
"""Messages the SDK keeps per client; past that a slow client loses messages."""
STATUS_PERIOD_S = 0.25
OVERFLOW_LOGGER = "foxglove.websocket.connected_client.send_lossy"
"""The SDK logs here (at INFO) when a client's outbox is full and it starts dropping."""


class _Counters(logging.Handler):
    """What the status packets report: messages published, messages that failed, and the
    SDK's outbox-full reports (counted from its log; it names no counts of its own)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.overflows = 0
        self.published = 0
        self.errors = 0

    def emit(self, record: logging.LogRecord) -> None:
        if "full" in record.getMessage():
            self.overflows += 1


REPEAT_WINDOW_S = 10.0
"""A message the SDK logs again and again (one per channel a client names) is printed once per
this many seconds, with the count of those not printed."""


class _Repeats(logging.Filter):
    """Lets the first of each kind of message through (its numbers do not count: a client
    port, a channel id) and counts the rest for REPEAT_WINDOW_S: a client that subscribes to
    thousands of channels makes one line on the daemon's stderr, not thousands."""

    def __init__(self, clock: Any = time.monotonic) -> None:
        super().__init__()
        self.clock = clock
        self.kinds: dict[str, tuple[float, int]] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        kind = re.sub(r"\d+", "N", text)
        now = self.clock()
        since, hidden = self.kinds.get(kind, (-math.inf, 0))
        if now - since < REPEAT_WINDOW_S:
            self.kinds[kind] = (since, hidden + 1)
            return False
        self.kinds[kind] = (now, 0)
        if hidden:
            record.msg, record.args = f"{text} (and {hidden} more like it before)", None
        return True

    def leftover(self) -> list[str]:
        """What was counted and not printed yet, one line per kind."""
        return [f"{hidden} more like: {kind}" for kind, (_, hidden) in self.kinds.items()
                if hidden]


def _listener(changed: threading.Event, console: Console | None) -> Any:
    from foxglove.websocket import Parameter, ServerListener

    def parameters(names: list[str] | None = None) -> list[Any]:
        assert console is not None
        return [Parameter(name, value=value) for name, value in console.values().items()
                if not names or name in names]

    class Clients(ServerListener):
        def __init__(self) -> None:
            self.lock = threading.Lock()
            self.subscriptions = 0

        def on_get_parameters(self, client: Any, param_names: list[str],
                              request_id: str | None = None) -> list[Any]:
            return parameters(param_names) if console else []

        def on_set_parameters(self, client: Any, params: list[Any],
                              request_id: str | None = None) -> list[Any]:
            if console is None:
                return []
            for param in params:
                problem = console.set(param.name, param.get_value())
                if problem:
                    logging.getLogger(__name__).warning(printable(f"{param.name}: {problem}"))
            return parameters()

        def on_subscribe(self, client: Any, channel: Any) -> None:
            with self.lock:
                self.subscriptions += 1
            changed.set()

        def on_unsubscribe(self, client: Any, channel: Any) -> None:
            with self.lock:
                self.subscriptions = max(0, self.subscriptions - 1)
            changed.set()

    return Clients()


def _send(sock: socket.socket, message: dict[str, Any]) -> None:
    with contextlib.suppress(OSError):  # the daemon is not reading just now, or has gone
        sock.send(json.dumps(message).encode(), socket.MSG_DONTWAIT)


def _services(console: Console) -> list[Any]:
    """The console's services, JSON in and out."""
    import foxglove
    from foxglove.websocket import MessageSchema, Service, ServiceSchema

    def schema(name: str, body: dict[str, Any]) -> Any:
        return MessageSchema(encoding="json", schema=foxglove.Schema(
            name=name, encoding="jsonschema", data=json.dumps(body).encode()))

    def handler(service: str) -> Any:
        return lambda request: console.call(service, request.payload)

    return [Service(name, schema=ServiceSchema(
        f"runbot.{name}", request=schema(f"runbot.{name}.request", request_schema(name)),
        response=schema(f"runbot.{name}.response", {"type": "object"})),
        handler=handler(name)) for name in console.services]


def _start(host: str, port: int, name: str, changed: threading.Event,
           console: Console | None) -> tuple[Any, ...]:
    """The SDK's server with one channel per topic, its listener, and the context they share
    (held by the caller: a context that is collected takes the channels with it); with a
    ``console``, the run's parameters and services too."""
    import foxglove
    from foxglove.websocket import Capability

    foxglove.set_log_level("INFO")
    context = foxglove.Context()
    clients = _listener(changed, console)
    channels = [
        foxglove.Channel(topic, message_encoding="json", context=context,
                         schema=foxglove.Schema(name=TOPIC_SCHEMAS[topic]["title"],
                                                encoding="jsonschema",
                                                data=json.dumps(TOPIC_SCHEMAS[topic])
                                                .encode()))
        for topic in TOPICS]
    extra: dict[str, Any] = {} if console is None else {
        "capabilities": [Capability.Parameters, Capability.Services],
        "services": _services(console)}
    server = foxglove.start_server(name=name, host=host, port=port, context=context,
                                   server_listener=clients, message_backlog_size=BACKLOG,
                                   **extra)
    return server, clients, channels, context


def serve(sock: socket.socket, host: str, port: int, name: str,
          control: Path | None = None, console: bool = False) -> int:
    """Serve until the daemon closes its end of ``sock``; with the daemon's ``control``
    socket, Foxglove's parameters and services reach the run through it (changes only with
    ``console``)."""
    printed = logging.StreamHandler()
    printed.setLevel(logging.WARNING)
    printed.setFormatter(logging.Formatter("runbot live view: %(message)s"))
    repeats = _Repeats()
    printed.addFilter(repeats)
    logging.getLogger().addHandler(printed)
    counters = _Counters()
    logging.getLogger(OVERFLOW_LOGGER).addHandler(counters)
    logging.getLogger("foxglove").setLevel(logging.INFO)
    changed = threading.Event()
    try:
        server, clients, channels, _context = _start(
            host, port, name, changed, Console(control, console) if control else None)
    except Exception as exc:  # ImportError, or the SDK's own error for a taken address
        _send(sock, {"error": str(exc) or type(exc).__name__})
        return 1
    _send(sock, {"ready": server.port})
    done = threading.Event()

    def report() -> None:
        while not done.is_set():
            changed.wait(STATUS_PERIOD_S)
            changed.clear()
            _send(sock, {"subscriptions": clients.subscriptions,
                         "published": counters.published, "errors": counters.errors,
                         "client_overflows": counters.overflows})

    reporter = threading.Thread(target=report, name="live-status", daemon=True)
    reporter.start()
    try:
        _forward(sock, channels, counters)
    finally:
        done.set()
        changed.set()
        reporter.join(1)
        server.stop()
        for channel in channels:
            channel.close()
        for line in repeats.leftover():
            print(f"runbot live view: {line}", file=sys.stderr)
    return 0


def _forward(sock: socket.socket, channels: list[Any], counters: _Counters) -> None:
    """Publish each packet from the daemon on its channel, until the daemon closes."""
    try:
        while packet := sock.recv(MAX_PACKET):
            try:
                index, log_ns = HEADER.unpack_from(packet)
                channels[index].log(packet[HEADER.size:], log_time=log_ns)
                counters.published += 1
            except Exception:  # a bad packet or an SDK error loses that message only
                counters.errors += 1
    except OSError:
        pass


def main(argv: list[str]) -> int:
    for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(number, signal.SIG_IGN)  # the daemon ends us by closing the socket
    fd, host, port, name, *control = argv
    path = Path(control[0]) if control and control[0] != "-" else None
    console = len(control) > 1 and control[1] == "console"
    return serve(socket.socket(fileno=int(fd)), host, int(port), name, path, console)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
