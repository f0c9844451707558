"""Opening input files: only regular files are read.

A FIFO given as an input would block the reader until someone writes to it (forever, in
practice), a device such as ``/dev/zero`` would never end, and opening some devices has side
effects (a serial port resets the board behind it). So the kind of file is checked before it
is opened, and again on the open file, whose opening cannot block. The one opener for the
board layer's files (a physics file) and, through ``runbot_hw.input_files``, every command's.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def special_kind(mode: int) -> str | None:
    """What kind of file a non-regular, non-directory ``st_mode`` is, or None."""
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def open_regular(path: Path, what: str, refused: Callable[[str], Exception]) -> BinaryIO:
    """``path`` opened for reading in binary mode. ``refused(message)`` is raised for a FIFO,
    device or socket, the message naming the path and the kind of file; OSError
    (FileNotFoundError, IsADirectoryError, …) as ``open`` raises it."""
    def refuse(mode: int) -> None:
        kind = special_kind(mode)
        if kind is not None:
            raise refused(f"{path}: is {kind}, not a {what}; pass a regular file")

    refuse(os.stat(path).st_mode)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # a FIFO swapped in: no wait
    try:
        mode = os.fstat(fd).st_mode
        refuse(mode)
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(21, "Is a directory", str(path))
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
