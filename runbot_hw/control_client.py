"""The control socket's client side: one JSON-line request to a running daemon and its
one-line reply (``runbot ctl`` and the live view's console use it)."""

from __future__ import annotations

import json
import socket
from pathlib import Path
from typing import Any


def request(path: Path, line: dict[str, Any], timeout: float = 5.0) -> dict[str, Any]:
    """One request to a running daemon (the `runbot ctl` client). A daemon that refuses a
    connection at once (every slot taken) writes its reply and closes before reading: the
    request then cannot be sent, but the reply is still there to read."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout)
        sock.connect(str(path))
        unsent: OSError | None = None
        try:
            sock.sendall(json.dumps(line, ensure_ascii=False).encode() + b"\n")  # UTF-8: short
        except (BrokenPipeError, ConnectionResetError) as exc:
            unsent = exc
        data = b""
        while not data.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
    if unsent is not None and not data:
        raise unsent
    return json.loads(data)
