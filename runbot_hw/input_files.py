"""Opening input files for every command: only regular files are read
(:func:`firmware_io.input_files.open_regular` says why), a FIFO, device or socket is bad
input (exit status 2)."""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

from firmware_io.input_files import open_regular
from runbot_hw.errors import ConfigError


class NotRegularFile(ConfigError):
    """An input that is a FIFO, a device or a socket (bad input: exit status 2)."""


def open_input(path: Path, what: str) -> BinaryIO:
    """``path`` opened for reading in binary mode. :class:`NotRegularFile` for a FIFO, device
    or socket; OSError (FileNotFoundError, IsADirectoryError, …) as ``open`` raises it."""
    return open_regular(path, what, NotRegularFile)
