"""Text from files, made safe to print on a terminal.

A file name, a log's metadata or topic names may hold control characters: an escape sequence
printed as it is can move the cursor, retitle the window, hide lines or rewrite what is on the
screen. Every command prints text that came from a file through :func:`printable`.
"""

from __future__ import annotations

import re

_UNPRINTABLE = re.compile(
    "[\x00-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069\ud800-\udfff]")
"""C0 and C1 controls (ESC and CSI among them), DEL, the bidirectional overrides that
reorder what is shown, and lone surrogates (a file name's bytes that are not UTF-8, which a
UTF-8 terminal cannot be sent)."""


def _escape(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def printable(text: object) -> str:
    """``text`` with every control character written as an escape (``\\x1b``), so it
    prints as one inert line."""
    return _UNPRINTABLE.sub(_escape, str(text))
