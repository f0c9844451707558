"""Foxglove as the lab's console: the live view's parameters and services, each forwarded to
the daemon's control socket, the same bounded path `runbot ctl` takes, so a change from
Foxglove's parameter panel reaches the control thread between ticks, is logged as an event at
the tick it took effect on, and replays bit for bit.

Parameters: ``w`` (eq. 2's weight), ``gait`` (the profile's name), ``im_learning_rate`` (only
while the IM learns). Services, JSON in and out: ``start``, ``stop``, ``estop``, ``reset``
(no request fields) and ``note`` (``{"text": "..."}``); each answers the daemon's reply.

The WebSocket has no notion of users: anyone who reaches its port (on loopback, every local
user) is a client. So a console that moves the robot is opt-in (``runbot run --console``);
without it the parameters are shown but refuse changes, and the one service is ``estop``,
which the control socket serves to anyone allowed to connect too.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from runbot_hw.control_client import request

PARAMETERS = {"w": ("w", float), "gait": ("gait", str), "im_learning_rate": ("im_rate", float)}
"""Foxglove's parameter name -> (the control socket's set key, its type)."""
SERVICES = ("start", "stop", "estop", "reset", "note")
VIEW_SERVICES = ("estop",)
"""What a console that may not move the robot offers."""
REQUEST_TIMEOUT_S = 2.0
READ_ONLY = ("this live view only watches: start the run with --console to change it "
             "from Foxglove (anyone who can reach the port can then)")


class Console:
    """The parameters and services of one daemon, reached through its control socket."""

    def __init__(self, socket_path: Path, control: bool = False) -> None:
        """``control``: parameters may be set and every service called; else read-only and
        estop alone."""
        self.socket_path = socket_path
        self.control = control

    @property
    def services(self) -> tuple[str, ...]:
        return SERVICES if self.control else VIEW_SERVICES

    def _ask(self, line: dict[str, Any]) -> dict[str, Any]:
        try:
            return request(self.socket_path, line, REQUEST_TIMEOUT_S)
        except (OSError, ValueError) as exc:
            return {"ok": False, "error": f"the daemon did not answer: {exc}", "kind": "busy"}

    def values(self) -> dict[str, Any]:
        """The parameters' present values, by Foxglove name (a parameter the run does not have
        is left out: im_learning_rate without --learn-im)."""
        reply = self._ask({"cmd": "status"})
        status = (reply.get("result") or {}) if reply.get("ok") else {}
        values = {name: status.get(key) for name, (key, _) in PARAMETERS.items()}
        return {name: value for name, value in values.items() if value is not None}

    def set(self, name: str, value: Any) -> str | None:
        """Set one parameter; None when done, else why not (the daemon's reason)."""
        if name not in PARAMETERS:
            return f"unknown parameter {name!r}; parameters: {', '.join(PARAMETERS)}"
        if not self.control:
            return READ_ONLY
        key, kind = PARAMETERS[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        reply = self._ask({"cmd": "set", "key": key, "value": value})
        return None if reply.get("ok") else str(reply.get("error"))

    def call(self, service: str, payload: bytes) -> bytes:
        """One service call: the daemon's reply as JSON. Raises ValueError (which the SDK
        returns to the client as the call's error) for a bad request or a refusal."""
        if service not in SERVICES:
            raise ValueError(f"unknown service {service!r}")
        if service not in self.services:
            raise ValueError(READ_ONLY)
        line: dict[str, Any] = {"cmd": service}
        if service == "note":
            try:
                body = json.loads(payload or b"{}")
            except ValueError:
                raise ValueError('note wants a JSON request like {"text": "..."}') from None
            line["text"] = body.get("text") if isinstance(body, dict) else None
        reply = self._ask(line)
        if not reply.get("ok"):
            raise ValueError(str(reply.get("error")))
        return json.dumps(reply.get("result")).encode()


def request_schema(service: str) -> dict[str, Any]:
    """The JSON Schema of a service's request, as Foxglove shows it."""
    if service == "note":
        return {"type": "object", "properties": {"text": {"type": "string"}},
                "required": ["text"], "title": "runbot.NoteRequest"}
    return {"type": "object", "properties": {}, "title": f"runbot.{service.title()}Request"}
