"""Opening input files for every command: only regular files are read.

A FIFO given as an input would block the reader until someone writes to it (forever, in
practice), a device such as ``/dev/zero`` would never end, and opening some devices has side
effects (a serial port resets the board behind it). So the kind of file is checked before it
is opened, and again on the open file, whose opening cannot block.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

from runbot_hw.errors import ConfigError

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def special_kind(mode: int) -> str | None:
    """What kind of file a non-regular, non-directory ``st_mode`` is, or None."""
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


class NotRegularFile(ConfigError):
    """An input that is a FIFO, a device or a socket (bad input: exit status 2)."""


def refuse_special(path: Path, what: str, mode: int) -> None:
    kind = special_kind(mode)
    if kind is not None:
        raise NotRegularFile(f"{path}: is {kind}, not a {what}; pass a regular file")


def open_input(path: Path, what: str) -> BinaryIO:
    """``path`` opened for reading in binary mode. :class:`NotRegularFile` for a FIFO, device
    or socket; OSError (FileNotFoundError, IsADirectoryError, …) as ``open`` raises it."""
    refuse_special(path, what, os.stat(path).st_mode)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # a FIFO swapped in: no wait
    try:
        mode = os.fstat(fd).st_mode
        refuse_special(path, what, mode)
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(21, "Is a directory", str(path))
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
