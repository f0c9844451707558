"""How deeply JSON read from outside may nest: log metadata and messages, the control socket's
request lines. Python's JSON parser and everything that walks a parsed value recurse once per
level, so a few kilobytes of ``[[[[…`` end in a RecursionError; a depth checked first, without
recursion, turns that into an error that says where.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

MAX_DEPTH = 64
"""Deepest nesting of arrays and objects accepted; the project's own JSON nests 5 levels."""

_TOKENS = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"?|[\[\]{}]')
"""A string literal (skipped whole, to the end of the text if it is unterminated), or a
bracket."""


class NestedTooDeep(ValueError):
    """JSON nested deeper than the limit (a ValueError, as any other malformed JSON)."""


def depth_problem(text: bytes | str, limit: int = MAX_DEPTH) -> str | None:
    """Why ``text`` nests too deeply, naming the byte (of its UTF-8) where it passes
    ``limit``; None when it does not. Brackets inside strings do not count; ``text`` need not
    be valid JSON."""
    if isinstance(text, str):
        text = text.encode("utf-8", "surrogatepass")
    if text.count(b"[") + text.count(b"{") <= limit:
        return None
    depth = 0
    for match in _TOKENS.finditer(text):
        token = match.group()
        if token in (b"[", b"{"):
            depth += 1
            if depth > limit:
                return f"nested deeper than {limit} levels at byte {match.start()}"
        elif len(token) == 1:
            depth = max(0, depth - 1)
    return None


def check_depth(text: bytes | str, where: str, limit: int = MAX_DEPTH) -> None:
    """:class:`NestedTooDeep` naming ``where`` when ``text`` nests deeper than ``limit``."""
    problem = depth_problem(text, limit)
    if problem:
        raise NestedTooDeep(f"{where}: {problem}")


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def strict_json(value: Any, **options: Any) -> str:
    """``value`` as standard JSON: a NaN or infinity read from a file (Python's parser takes
    them) is written as null, not as the ``NaN`` strict parsers refuse. Values nest at most
    :data:`MAX_DEPTH` deep (they were checked when read)."""
    try:
        return json.dumps(value, allow_nan=False, **options)
    except ValueError:
        return json.dumps(_finite(value), allow_nan=False, **options)


def section(record: Any, key: str) -> dict[str, Any]:
    """``record[key]`` when both are JSON objects, else an empty one: a log's metadata is read
    as it is, of whatever types a file holds."""
    value = record.get(key) if isinstance(record, dict) else None
    return value if isinstance(value, dict) else {}
