"""Helpers for tests that start the program as a child process, signal it, confine it as a
unit would, or run a client as a second user."""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

NOBODY = 65534
"""An unprivileged uid (and gid) for a second user."""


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


SECCOMP_RET_ALLOW = 0x7FFF0000
SECCOMP_RET_ERRNO = 0x00050000
AUDIT_ARCH_X86_64 = 0xC000003E
NR_SOCKET_X86_64 = 41


def address_family_filter(families: list[str]) -> Callable[[], None] | None:
    """A ``preexec_fn`` that confines the child (and its children) to ``socket()`` of the
    named families as systemd's ``RestrictAddressFamilies=`` does: a seccomp filter on the
    first argument of socket(2), EAFNOSUPPORT for any other family. None where it cannot be
    built (not x86-64 Linux)."""
    import platform

    if platform.machine() != "x86_64" or sys.platform != "linux":
        return None
    numbers = [int(socket.AddressFamily[name]) for name in families]
    ld_abs, jeq, ret = 0x20, 0x15, 0x06
    deny = SECCOMP_RET_ERRNO | errno.EAFNOSUPPORT
    n = len(numbers)
    program = [(ld_abs, 0, 0, 4),  # the architecture
               (jeq, 0, n + 4, AUDIT_ARCH_X86_64),  # another ABI: not ours to judge
               (ld_abs, 0, 0, 0),  # the system call's number
               (jeq, 0, n + 2, NR_SOCKET_X86_64),  # any other call: allowed
               (ld_abs, 0, 0, 16),  # socket()'s first argument (low 32 bits)
               *((jeq, n - i, 0, family) for i, family in enumerate(numbers)),
               (ret, 0, 0, deny),
               (ret, 0, 0, SECCOMP_RET_ALLOW)]

    def confine() -> None:
        filters = (_SockFilter * len(program))(*(_SockFilter(*f) for f in program))
        fprog = _SockFprog(len(program), ctypes.cast(filters, ctypes.POINTER(_SockFilter)))
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_void_p, ctypes.c_ulong,
                               ctypes.c_ulong]
        if libc.prctl(38, 1, None, 0, 0) != 0 or \
                libc.prctl(22, 2, ctypes.addressof(fprog), 0, 0) != 0:  # NO_NEW_PRIVS, SECCOMP
            raise OSError(ctypes.get_errno(), "seccomp filter refused")

    return confine


class _SockFilter(ctypes.Structure):
    _fields_ = [("code", ctypes.c_ushort), ("jt", ctypes.c_ubyte), ("jf", ctypes.c_ubyte),
                ("k", ctypes.c_uint)]


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(_SockFilter))]


def as_user(uid: int, gid: int, groups: list[int], work: Callable[[], Any]) -> Any:
    """``work()``'s result (JSON) in a child process that runs as ``uid``/``gid``/``groups``;
    the test is skipped where this process cannot change its user."""
    if os.geteuid() != 0:
        pytest.skip("needs root to start a client as a second user (setuid)")
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: drop to the other user, run, report, leave at once
        os.close(read)
        try:
            os.setgroups(groups)
            os.setgid(gid)
            os.setuid(uid)
        except OSError as exc:
            data = json.dumps({"skip": f"cannot become uid {uid}: {exc}"}).encode()
        else:
            try:
                data = json.dumps({"result": work()}).encode()
            except BaseException as exc:
                data = json.dumps({"error": repr(exc)}).encode()
        with contextlib.suppress(BaseException):
            os.write(write, data)
        os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as pipe:
        data = pipe.read()
    os.waitpid(pid, 0)
    reply = json.loads(data)
    if "skip" in reply:
        pytest.skip(reply["skip"])
    assert "error" not in reply, reply["error"]
    return reply["result"]
