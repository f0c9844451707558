"""A live view of a run in Foxglove: the log's topics served over the Foxglove WebSocket
protocol (``foxglove-sdk``), with the same JSON Schemas as the MCAP log.

The control thread pays nothing for it: the recorder's writer thread, which encodes every
message for the log anyway, hands the same bytes to the server (:meth:`LiveView.tap`). The
SDK queues them per client in Rust and drops a slow client's oldest messages past its backlog
(:data:`BACKLOG`), so no client can hold up the writer, let alone the loop. Only loopback is
served unless another address is given.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from typing import Any

from runbot_hw.errors import ConfigError
from runbot_hw.recording.schemas import TOPIC_SCHEMAS

DEFAULT_ADDRESS = "127.0.0.1:8765"
BACKLOG = 1024
"""Messages the SDK keeps per client; past that a slow client loses its oldest ones."""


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


def _listener() -> Any:
    """A ``foxglove.websocket.ServerListener`` that counts subscriptions."""
    from foxglove.websocket import ServerListener

    class Clients(ServerListener):
        def __init__(self) -> None:
            self.lock = threading.Lock()
            self.subscriptions = 0

        def on_subscribe(self, client: Any, channel: Any) -> None:
            with self.lock:
                self.subscriptions += 1

        def on_unsubscribe(self, client: Any, channel: Any) -> None:
            with self.lock:
                self.subscriptions = max(0, self.subscriptions - 1)

    return Clients()


class LiveView:
    """The Foxglove server of one run; :meth:`tap` feeds it (from the writer thread)."""

    def __init__(self, address: Address, name: str = "runbot") -> None:
        try:
            import foxglove
        except ImportError as exc:
            raise ConfigError(f"--live needs foxglove-sdk, which cannot be imported: {exc}") \
                from None
        self.address = address
        self._context = foxglove.Context()
        self._clients = _listener()
        self._channels = {
            topic: foxglove.Channel(
                topic, message_encoding="json", context=self._context,
                schema=foxglove.Schema(name=schema["title"], encoding="jsonschema",
                                       data=json.dumps(schema).encode()))
            for topic, schema in TOPIC_SCHEMAS.items()
        }
        try:
            self._server = foxglove.start_server(
                name=name, host=address.host, port=address.port, context=self._context,
                server_listener=self._clients, message_backlog_size=BACKLOG)
        except Exception as exc:  # the SDK's own error type for a taken or bad address
            raise ConfigError(f"--live {address}: cannot serve there: {exc}") from None
        self.port = self._server.port
        self.published = 0
        self.errors = 0

    def tap(self, topic: str, data: bytes, log_ns: int) -> None:
        """Forward one encoded message; never raises (the log must not suffer for it)."""
        channel = self._channels.get(topic)
        if channel is None or not channel.has_sinks():
            return
        try:
            channel.log(data, log_time=log_ns)
            self.published += 1
        except Exception:  # a view problem is never a log or loop problem
            self.errors += 1

    def status(self) -> dict[str, Any]:
        return {"address": f"{self.address.host}:{self.port}",
                "subscriptions": self._clients.subscriptions, "published": self.published,
                "errors": self.errors, "backlog_per_client": BACKLOG}

    def close(self) -> None:
        self._server.stop()
        for channel in self._channels.values():
            channel.close()
