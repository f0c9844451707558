"""One process at a time drives a board: an exclusive lock per device.

A lock file per device, ``flock``-ed for as long as the board is open and holding the owner's
pid, so that a second process can say who has the board ("board X is in use by pid N"). The
kernel drops the lock when the process dies, however it dies, so a lock file left behind
blocks nobody. The drivers lock the device itself too where the OS can: ``flock`` on a serial
device (pyserial's ``exclusive``), the claim of the USB-DUX's interface; those hold across
users and against programs that know nothing of the lock files.

The folder: ``$RUNBOT_LOCK_DIR`` if set; else ``/run/lock`` where it is a sticky folder
everyone may write (Debian's, Ubuntu's), so the service and a user at a shell see each
other's locks; else a private folder ``runbot-locks-UID`` in ``$XDG_RUNTIME_DIR`` or the temp
folder. Lock files are opened without following links and must be regular files.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import stat
import tempfile
from pathlib import Path

from firmware_io.errors import BoardBusyError, BoardError

LOCK_DIR_ENV = "RUNBOT_LOCK_DIR"
SHARED_LOCK_DIR = Path("/run/lock")


def lock_dir() -> Path:
    """Where lock files go (see the module's docstring)."""
    env = os.environ.get(LOCK_DIR_ENV)
    if env:
        return Path(env)
    with contextlib.suppress(OSError):
        st = os.stat(SHARED_LOCK_DIR)
        if stat.S_ISDIR(st.st_mode) and st.st_mode & stat.S_ISVTX and \
                os.access(SHARED_LOCK_DIR, os.W_OK | os.X_OK):
            return SHARED_LOCK_DIR
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    base = Path(runtime) if runtime and os.path.isdir(runtime) else Path(tempfile.gettempdir())
    return base / f"runbot-locks-{os.getuid()}"


def lock_name(key: str) -> str:
    """A file name for a device key (``/dev/ttyACM0`` → ``runbot-dev-ttyACM0.lock``)."""
    return "runbot-" + re.sub(r"[^A-Za-z0-9_.]+", "-", key).strip("-") + ".lock"


def _private_folder(folder: Path) -> None:
    """Create the private folder (0700), or refuse one that is not ours alone."""
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(folder)
    except OSError as exc:
        raise BoardError(f"lock folder {folder}: {exc.strerror}") from None
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise BoardError(f"lock folder {folder} is not a folder (a link?); remove it")
    if st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise BoardError(f"lock folder {folder} belongs to another user or is open to "
                         "others; remove it")


def holder(fd: int) -> str:
    """Who holds a lock, from its file: "pid N (its command line)", or "another process"."""
    text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    if not text.isdigit():
        return "another process"
    pid = int(text)
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").strip()
    except OSError:
        return f"pid {pid}"
    shown = cmdline.decode(errors="replace")
    shown = "".join(c if c.isprintable() else "?" for c in shown)
    return f"pid {pid} ({shown[:80]})"


class BoardLock:
    """The lock of one device; :meth:`acquire` raises :class:`BoardBusyError` naming the
    holder when another process has it."""

    def __init__(self, key: str, label: str, folder: Path | None = None) -> None:
        self.key = key
        self.label = label
        self.folder = folder
        self.path: Path | None = None
        self._fd: int | None = None

    def acquire(self) -> None:
        if self._fd is not None:
            return
        folder = self.folder or lock_dir()
        if folder != SHARED_LOCK_DIR and self.folder is None and \
                os.environ.get(LOCK_DIR_ENV) is None:
            _private_folder(folder)
        else:
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise BoardError(f"lock folder {folder}: {exc.strerror}") from None
        self.path = folder / lock_name(self.key)
        fd, writable = self._open(self.path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = holder(fd)
            os.close(fd)
            raise BoardBusyError(f"board {self.label} is in use by {who}; stop it first "
                                 f"(lock {self.path})") from None
        except OSError as exc:
            os.close(fd)
            raise BoardError(f"lock {self.path}: {exc.strerror}") from None
        if writable:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd

    @staticmethod
    def _open(path: Path) -> tuple[int, bool]:
        """The lock file, opened for writing (or, another user's, for reading: a lock is
        taken on either); never through a link, never anything but a regular file."""
        flags = os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK
        try:
            try:
                fd, writable = os.open(path, flags | os.O_RDWR | os.O_CREAT, 0o644), True
            except PermissionError:
                fd, writable = os.open(path, flags | os.O_RDONLY), False
        except OSError as exc:
            raise BoardError(f"lock {path}: cannot open it: {exc.strerror}") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise BoardError(f"lock {path} is not a regular file; remove it")
        return fd, writable

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)  # the next holder writes its own pid
            os.close(fd)  # closing drops the flock

    @property
    def held(self) -> bool:
        return self._fd is not None


def probe(key: str, folder: Path | None = None) -> str | None:
    """Who holds the lock of ``key`` now (see :func:`holder`), or None when it is free; for
    ``runbot doctor``, which must not keep it."""
    path = (folder or lock_dir()) / lock_name(key)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return holder(fd)
        return None
    finally:
        os.close(fd)
