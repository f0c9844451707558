"""Who can reach the control socket, and what each peer may send on it.

Reaching it: the socket lives in a folder that only the daemon's user can write. The per-user
default folder (``/tmp/runbot-UID``) is created with mode 0700; every socket folder (that one,
the service's ``RuntimeDirectory``, one given with ``--socket``) is refused when it is a
symbolic link, is owned by another user, or grants more than its mode allows (0700 for the
per-user folder; 0750 for any other: its group may enter, and so connect, nobody else), or
when a folder above it can be written by another user and is not sticky (as ``/tmp`` is). The
socket is bound with mode 0600 (set on the socket before ``bind``, so there is no moment at
which anyone else could connect), checked, then given its folder's group and mode 0660.

Sending: each connection's peer credentials (``SO_PEERCRED``, and ``SO_PEERGROUPS`` for the
peer's supplementary groups) decide. The daemon's user, root and the members of the config's
``control_group`` may send every command; anyone else who can connect may send only the
:data:`OPEN_COMMANDS` (``status`` and ``estop``).
"""

from __future__ import annotations

import contextlib
import errno
import grp
import os
import pwd
import socket
import stat
import struct
from dataclasses import dataclass
from pathlib import Path

from runbot_hw.errors import ConfigError, RunbotError

PRIVATE_MODE = 0o700
"""The per-user socket folder: nobody else enters it."""
SHARED_MODE = 0o750
"""Any other socket folder: at most its group may enter (and so connect)."""
BIND_MODE = 0o600
SOCKET_MODE = 0o660
OPEN_COMMANDS = frozenset({"status", "estop"})
"""What any peer that can connect may send (the loop's command names)."""
SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59)
"""Linux >= 4.13; Python names SO_PEERCRED but not this one."""


class SocketRefused(RunbotError):
    """The control socket's folder or file is not safe to use (another owner, a wider mode,
    a symbolic link); exit status 3."""


def user_folder() -> Path:
    """The per-user socket folder, the default when not run by systemd."""
    return Path(f"/tmp/runbot-{os.geteuid()}")


def user_name(uid: int) -> str:
    try:
        return f"{pwd.getpwuid(uid).pw_name} (uid {uid})"
    except KeyError:
        return f"uid {uid}"


def check_folder(folder: Path, max_mode: int) -> None:
    """Refuse (:class:`SocketRefused`) a socket folder that someone else could change."""
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        raise ConfigError(f"{folder}: control socket folder does not exist") from None
    if stat.S_ISLNK(st.st_mode):
        raise SocketRefused(f"{folder}: control socket folder is a symbolic link; refusing "
                            "to follow it (remove it, or pass another --socket)")
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{folder}: control socket folder is not a folder")
    if st.st_uid != os.geteuid():
        raise SocketRefused(
            f"{folder}: control socket folder is owned by {user_name(st.st_uid)}, not by "
            f"{user_name(os.geteuid())}; someone else made it first: remove it, or pass "
            "another --socket")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o777 & ~max_mode:
        raise SocketRefused(f"{folder}: control socket folder has mode {mode:04o}, which lets "
                            f"other users in; at most {max_mode:04o} is accepted "
                            f"(chmod {max_mode:o} {folder})")
    check_ancestors(folder)


def check_ancestors(folder: Path) -> None:
    """Refuse a socket folder inside one that another user could rename it out of: every
    folder above it (symbolic links resolved) is owned by root or this user and, when others
    may write to it, sticky."""
    me = os.geteuid()
    resolved = Path(os.path.realpath(folder.parent))
    for above in (*reversed(resolved.parents), resolved):
        st = os.stat(above)
        writable = st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX
        if st.st_uid not in (0, me) or writable:
            raise SocketRefused(
                f"{folder}: the folder above it, {above} (owner {user_name(st.st_uid)}, mode "
                f"{stat.S_IMODE(st.st_mode):04o}), lets another user replace the control "
                "socket's folder; pass a --socket in a folder of your own")


def folder_mode_for(path: Path) -> int:
    """The widest mode accepted for ``path``'s folder."""
    return PRIVATE_MODE if path.parent == user_folder() else SHARED_MODE


def make_user_folder() -> None:
    """Create the per-user folder (mode 0700) if it is not there; never follows a link."""
    with contextlib.suppress(FileExistsError):
        os.mkdir(user_folder(), PRIVATE_MODE)


def check_socket_file(path: Path) -> None:
    """Refuse a just-bound socket that is not the daemon's own (a race lost to someone who
    could write in the folder after all)."""
    st = os.lstat(path)
    mode = stat.S_IMODE(st.st_mode)
    if not stat.S_ISSOCK(st.st_mode) or st.st_uid != os.geteuid() or mode & ~SOCKET_MODE:
        raise SocketRefused(f"{path}: after binding it is not this daemon's socket (owner "
                            f"{user_name(st.st_uid)}, mode {mode:04o}); refusing to serve it")


def bind_socket(path: Path) -> socket.socket:
    """A listening control socket at ``path`` (free, its folder checked): bound as 0600,
    checked, then given its folder's group and mode 0660."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        os.fchmod(sock.fileno(), BIND_MODE)  # Linux: bind() creates the file with this mode
        sock.bind(str(path))
        try:
            check_socket_file(path)
            check_folder(path.parent, folder_mode_for(path))
            group = os.lstat(path.parent).st_gid
            if os.lstat(path).st_gid != group:
                os.chown(path, -1, group, follow_symlinks=False)
            os.chmod(path, SOCKET_MODE, follow_symlinks=False)
        except BaseException:
            if os.lstat(path).st_uid == os.geteuid():
                path.unlink()
            raise
        sock.listen(128)
    except BaseException:
        sock.close()
        raise
    return sock


@dataclass(frozen=True)
class Peer:
    """Who is at the other end of a connection, as the kernel saw it at connect()."""

    pid: int
    uid: int
    gid: int
    groups: tuple[int, ...]

    def __str__(self) -> str:
        return f"{user_name(self.uid)}, pid {self.pid}"


def peer_of(sock: socket.socket) -> Peer:
    """The peer credentials of a connected Unix socket."""
    pid, uid, gid = struct.unpack("3i", sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                                        struct.calcsize("3i")))
    return Peer(pid, uid, gid, peer_groups(sock, uid, gid))


def peer_groups(sock: socket.socket, uid: int, gid: int) -> tuple[int, ...]:
    """The peer's supplementary groups: from the kernel where it tells them, else the group
    database's members of ``uid``'s groups."""
    size = 256 * 4
    while size <= 65536 * 4:
        try:
            raw = sock.getsockopt(socket.SOL_SOCKET, SO_PEERGROUPS, size)
        except OSError as exc:
            if exc.errno == errno.ERANGE:  # more groups than the buffer holds
                size *= 16
                continue
            break
        return struct.unpack(f"{len(raw) // 4}I", raw[:len(raw) // 4 * 4])
    try:
        name = pwd.getpwuid(uid).pw_name
    except KeyError:
        return ()
    return tuple(g.gr_gid for g in grp.getgrall() if name in g.gr_mem)


@dataclass(frozen=True)
class Access:
    """What each peer may send: every command for the daemon's user, root and the members of
    ``group``; only :data:`OPEN_COMMANDS` for anyone else."""

    uid: int
    group: str | None = None
    gid: int | None = None

    @classmethod
    def for_daemon(cls, group: str | None) -> Access:
        """This process's access rules; :class:`ConfigError` when ``group`` does not exist."""
        if group is None:
            return cls(os.geteuid())
        try:
            gid = grp.getgrnam(group).gr_gid
        except KeyError:
            raise ConfigError(f"control_group: no group named {group!r} on this machine "
                              f"(getent group {group})") from None
        return cls(os.geteuid(), group, gid)

    def may_command(self, peer: Peer) -> bool:
        if peer.uid in (0, self.uid):
            return True
        return self.gid is not None and (peer.gid == self.gid or self.gid in peer.groups)

    def who(self) -> str:
        """Who may send every command, for a refusal's message."""
        who = ["root"] + ([user_name(self.uid)] if self.uid != 0 else []) + (
            [f"members of group {self.group}"] if self.group else [])
        return ", ".join(who[:-1]) + f" and {who[-1]}" if len(who) > 1 else who[0]


def prepare_socket_path(path: Path) -> None:
    """Make ``path`` free for a new control socket, or refuse: a folder someone else could
    change (:class:`SocketRefused`, see :func:`check_folder`), a path that exists and is not
    a socket (never removed), a socket that a running daemon answers on (another daemon is
    running) (:class:`ConfigError`). A dead socket of this user is removed. Only the per-user
    folder is created; any other folder must exist."""
    if path.parent == user_folder():
        make_user_folder()
    check_folder(path.parent, folder_mode_for(path))
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise ConfigError(f"{path}: exists and is not a socket; refusing to replace it")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.5)
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink()  # nobody listens: left over from a daemon that was killed
            return
    raise ConfigError(f"{path}: another daemon is running (it answers on this socket); "
                      "stop it or pass another --socket")
