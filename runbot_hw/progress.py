"""Progress of long work (training, experiments), drawn in place on a terminal only.

On anything else (a pipe, a log file, the journal) nothing is drawn: carriage-return bars run
together there, and the commands print their results anyway.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``update(done, total, detail)`` redraws one line, at most every ``every_s``."""

    def __init__(self, label: str, stream: TextIO | None = None, every_s: float = 0.2) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.enabled = self.stream.isatty()
        self._last = 0.0

    def update(self, done: int, total: int, detail: str = "") -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if done < total and now - self._last < self.every_s:
            return
        self._last = now
        width = 30
        filled = round(width * done / total) if total else width
        line = f"\r{self.label}: [{'#' * filled}{'.' * (width - filled)}] {done}/{total}"
        self.stream.write(line + (f" {detail}" if detail else "") + ("\n" if done >= total
                                                                       else ""))
        self.stream.flush()


_bars: dict[str, Progress] = {}


def progress_bar(label: str, done: int, total: int) -> None:
    """The experiments' callback: one bar per label."""
    bar = _bars.setdefault(label, Progress(label))
    bar.update(done, total)
    if done >= total:
        _bars.pop(label, None)
