"""Helpers for tests that drive a command through a pseudo-terminal, keys in and screen out,
as a person at a keyboard would."""

from __future__ import annotations

import os
import pty
import re
import select
import signal
import time
from collections.abc import Mapping, Sequence
from pathlib import Path


class PtyProgram:
    """A child process whose controlling terminal is a pty: :meth:`expect` waits for text on
    its screen, :meth:`send` types keys."""

    def __init__(self, argv: Sequence[str], cwd: Path, env: Mapping[str, str] | None = None,
                 columns: int = 100) -> None:
        environment = {**(env or os.environ), "COLUMNS": str(columns), "TERM": "xterm"}
        pid, fd = pty.fork()
        if pid == 0:  # the child: the pty is its terminal
            try:
                os.chdir(cwd)
                for number in (signal.SIGINT, signal.SIGQUIT):  # as a terminal's shell leaves
                    signal.signal(number, signal.SIG_DFL)  # them, even under `make test &`
                os.execve(argv[0], list(argv), environment)
            finally:
                os._exit(127)
        self.pid, self.fd = pid, fd
        self.raw = ""
        self.seen = 0
        self.status: int | None = None

    def _read(self, timeout_s: float) -> bool:
        """What the child wrote within the timeout; False once it closed the terminal."""
        if self.fd < 0:
            return False
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return True
        try:
            data = os.read(self.fd, 65536)
        except OSError:  # EIO: the child is gone
            return False
        self.raw += data.decode("utf-8", "replace")
        return bool(data)

    def expect(self, pattern: str, timeout_s: float = 120.0) -> re.Match[str]:
        """Wait until ``pattern`` (a regex) appears after what the last expect matched; a
        child that ends first, or a pattern that never comes, fails with the screen so far."""
        deadline = time.monotonic() + timeout_s
        regex = re.compile(pattern)
        while True:
            found = regex.search(self.raw, self.seen)
            if found:
                self.seen = found.end()
                return found
            if time.monotonic() > deadline or not self._read(0.2):
                raise AssertionError(f"no {pattern!r} on the screen:\n{render(self.raw)[-3000:]}")

    def send(self, keys: str | bytes) -> None:
        """Type ``keys`` (a str is typed as UTF-8)."""
        os.write(self.fd, keys.encode() if isinstance(keys, str) else keys)

    def hang_up(self) -> None:
        """Close the terminal, as when its window is closed: the child gets SIGHUP."""
        os.close(self.fd)
        self.fd = -1

    def wait(self, timeout_s: float = 120.0) -> int:
        """The exit status, once the child has ended (what it still wrote is kept)."""
        deadline = time.monotonic() + timeout_s
        while self._read(0.2) and time.monotonic() < deadline:
            pass
        while self.status is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.status = os.waitstatus_to_exitcode(status)
            elif time.monotonic() > deadline:
                self.kill()
                raise AssertionError(f"still running:\n{render(self.raw)[-3000:]}")
            else:
                time.sleep(0.05)
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
        return self.status

    def kill(self) -> None:
        if self.status is None:
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
            self.status = -signal.SIGKILL

    def screen(self) -> str:
        return render(self.raw)


def render(raw: str) -> str:
    """What a terminal shows of ``raw``: carriage returns go back to the line's start, ESC [ K
    erases to its end, so a line redrawn in place shows its last state."""
    lines: list[str] = []
    line: list[str] = []
    col = i = 0
    while i < len(raw):
        if raw.startswith("\x1b[K", i):
            del line[col:]
            i += 3
            continue
        c = raw[i]
        if c == "\r":
            col = 0
        elif c == "\n":
            lines.append("".join(line).rstrip())
            line, col = [], 0
        elif c >= " ":
            line[col:col + 1] = [c]
            col += 1
        i += 1
    lines.append("".join(line).rstrip())
    return "\n".join(lines)
