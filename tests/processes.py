"""Helpers for tests that start the program as a child process and signal it."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path


def wait_for_log(folder: Path, pattern: str, proc: subprocess.Popen[str] | subprocess.Popen[bytes],
                 timeout_s: float = 60.0) -> Path:
    """The log ``pattern`` the child starts in ``folder``, once it exists: a loaded machine
    takes longer to import and start, so a test waits for the start rather than a fixed time.
    A child that exits first, or a log that never appears, fails the test with its stderr."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = sorted(folder.glob(pattern))
        if found:
            return found[0]
        if proc.poll() is not None:
            _out, err = proc.communicate()
            raise AssertionError(f"the child exited ({proc.returncode}) before its log: {err!r}")
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"no {pattern} in {folder} after {timeout_s:g} s")
