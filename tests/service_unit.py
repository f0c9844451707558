"""Run the installed unit's own ExecStart= line as systemd would start it, as far as a test
can without systemd: the unit's RuntimeDirectory=, UMask=, WatchdogSec= and sd_notify socket,
and its RestrictAddressFamilies= enforced by a seccomp filter (processes.address_family_filter).
Only the config and log paths move into the test's folder."""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import socket
import subprocess
import threading
import time
from pathlib import Path

from processes import address_family_filter

UNIT = "etc/systemd/system/runbot.service"


def unit_settings(text: str) -> dict[str, list[str]]:
    """Each ``Key=value`` of a unit file, every value of a key in order."""
    settings: dict[str, list[str]] = {}
    for line in text.splitlines():
        if "=" in line and not line.startswith(("#", ";", "[")):
            key, _, value = line.partition("=")
            settings.setdefault(key.strip(), []).append(value.strip())
    return settings


class UnitRun:
    """The started command, its control socket and log folder, and what it told sd_notify
    (read all along on a thread, as systemd does)."""

    def __init__(self, proc: subprocess.Popen[str], sock: Path, log_dir: Path,
                 notify: socket.socket) -> None:
        self.proc, self.socket, self.log_dir, self.notify = proc, sock, log_dir, notify
        self.messages: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        self.notify.settimeout(0.2)
        while self.proc.poll() is None:
            with contextlib.suppress(TimeoutError):
                self.messages.append(self.notify.recv(4096).decode())

    def wait_ready(self, timeout_s: float = 120.0) -> list[str]:
        """The sd_notify messages up to READY=1; fails with the daemon's stderr if it ends."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(m.startswith("READY=1") for m in self.messages):
                return list(self.messages)
            if self.proc.poll() is not None:
                _out, err = self.proc.communicate()
                raise AssertionError(f"the unit's command ended ({self.proc.returncode}): {err}")
            time.sleep(0.05)
        raise AssertionError(f"no READY=1 within {timeout_s:g} s: {self.messages}")

    def stop(self, timeout_s: float = 60.0) -> tuple[int, str, str]:
        """SIGTERM, as systemctl stop sends it; the exit status and the output."""
        self.proc.terminate()
        out, err = self.proc.communicate(timeout=timeout_s)
        self._reader.join()
        self.notify.close()
        return self.proc.returncode, out, err

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def start_unit(root: Path, folder: Path, extra: list[str],
               families: list[str] | None = None) -> UnitRun:
    """The ExecStart= of the unit installed under ``root``, plus ``extra`` arguments;
    ``families`` replaces the unit's RestrictAddressFamilies= (to show what it forbids)."""
    settings = unit_settings((root / UNIT).read_text())
    swap = {"/etc/runbot/runbot.yaml": str(root / "etc/runbot/runbot.yaml"),
            "/var/log/runbot": str(root / "var/log/runbot")}
    argv = [swap.get(word, word) for word in shlex.split(settings["ExecStart"][-1])]
    runtime = folder / "run" / settings["RuntimeDirectory"][0]
    runtime.mkdir(parents=True)
    os.chmod(runtime, int(settings["RuntimeDirectoryMode"][0], 8))
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(folder / "notify.sock"))
    env = {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "RUNTIME_DIRECTORY": str(runtime),
           "NOTIFY_SOCKET": str(folder / "notify.sock"),
           "WATCHDOG_USEC": str(int(float(settings["WatchdogSec"][0]) * 1e6))}
    families = families or settings["RestrictAddressFamilies"][0].split()
    confine = address_family_filter(families)
    umask = int(settings["UMask"][0], 8)

    def preexec() -> None:
        os.umask(umask)
        if confine is not None:
            confine()

    proc = subprocess.Popen([*argv, *extra], env=env, preexec_fn=preexec, cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return UnitRun(proc, runtime / "control.sock", root / "var/log/runbot", notify)


def ctl_json(runbot: Path, sock: Path, *words: str) -> dict[str, object]:
    done = subprocess.run([str(runbot), "ctl", "--json", *words, "--socket", str(sock)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stdout)
    return result


FOXGLOVE_SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
"""What the Foxglove app offers: the WebSocket protocol's first name and foxglove-sdk's. The
SDK's server (0.30) accepts only the second, and answers HTTP 400 to a client offering only
the first."""


def foxglove_hello(address: str) -> tuple[str | None, list[dict[str, object]]]:
    """The subprotocol the server chose and the first two messages a Foxglove client gets:
    serverInfo, then advertise."""
    from websockets.sync.client import connect

    with connect(f"ws://{address}", subprotocols=FOXGLOVE_SUBPROTOCOLS,  # type: ignore[arg-type]
                 open_timeout=30, proxy=None) as ws:
        return ws.subprotocol, [json.loads(ws.recv(timeout=30)) for _ in range(2)]
