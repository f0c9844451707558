"""Hostile suite, the control socket as another user on the machine would attack it: a socket
folder made first by someone else, opened wide or planted as a link; commands from a second
uid; every client slot taken by idle connections. Each case ends in one clear line with the
documented exit status, or in the documented refusal on the socket; the robot can always be
stopped."""

from __future__ import annotations

import asyncio
import grp
import json
import os
import re
import shutil
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from hostile import one_error_line, run_cli
from processes import NOBODY, as_user

from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.control_client import request
from runbot_hw.daemon import control_socket, socket_access
from runbot_hw.daemon.control_socket import find_socket
from runbot_hw.daemon.process import run_daemon
from runbot_hw.daemon.signals import RunSignals
from runbot_hw.daemon.socket_access import SocketRefused, bind_socket, check_socket_file
from runbot_hw.errors import ConfigError
from runbot_hw.recording.reader import read_log

MOCK = SHIPPED / "config" / "mock.yaml"


class Daemon:
    """The daemon on a thread, serving ``sock`` until :meth:`stop` (as SIGTERM would end it):
    its run lasts as long as the test needs, however loaded the machine."""

    def __init__(self, config: Any, sock: Path, **options: Any) -> None:
        self.signals = RunSignals()  # off the main thread: delivered by hand
        self.box: dict[str, Any] = {}
        self.thread = threading.Thread(target=self._run, args=(config, sock, options))
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self._serving(sock) and "error" not in self.box \
                and time.monotonic() < deadline:
            time.sleep(0.02)
        assert "error" not in self.box, self.box

    @staticmethod
    def _serving(sock: Path) -> bool:
        """Listening, not only bound: the daemon binds at 0600, checks the file, opens it to
        its group and only then listens. The probe waits until the daemon has closed it too,
        which it does after giving back the probe's slot: a test that then takes every slot
        finds them all free."""
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
            try:
                probe.connect(str(sock))
            except OSError:
                return False
            probe.shutdown(socket.SHUT_WR)
            probe.settimeout(30.0)
            assert probe.recv(1) == b""
        return True

    def _run(self, config: Any, sock: Path, options: dict[str, Any]) -> None:
        try:
            self.box["result"] = asyncio.run(run_daemon(config, None, socket_path=sock,
                                                        signals=self.signals, **options))
        except BaseException as exc:
            self.box["error"] = exc

    def stop(self) -> Any:
        """End the run; its RunResult."""
        self.signals.deliver(signal.SIGTERM)
        self.thread.join(60)
        assert "result" in self.box, self.box
        return self.box["result"]


@pytest.fixture
def user_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The per-user default folder, moved into the test's own folder."""
    folder = tmp_path / "runbot-u"
    monkeypatch.setattr(socket_access, "user_folder", lambda: folder)
    monkeypatch.setattr(control_socket, "user_folder", lambda: folder)
    return folder


def run_default(capsys: Any, tmp_path: Path) -> tuple[int, str]:
    return run_cli(capsys, "run", "--config", str(MOCK), "--duration", "0.2",
                   "--log-dir", str(tmp_path))


def test_the_per_user_folder_is_made_private(capsys, tmp_path, user_folder):
    code, err = run_default(capsys, tmp_path)
    assert code == 0, err
    assert user_folder.stat().st_mode & 0o7777 == 0o700
    assert user_folder.stat().st_uid == os.geteuid()


@pytest.mark.parametrize("case", ["other owner", "mode 0755", "mode 0750", "mode 0777",
                                  "symlink", "symlink to other's"])
def test_a_per_user_folder_someone_could_change_is_refused(capsys, tmp_path, user_folder,
                                                           case):
    target = tmp_path / "elsewhere"
    target.mkdir(mode=0o700)
    if case.startswith("symlink"):
        user_folder.symlink_to(target)
        if case == "symlink to other's":
            os.chown(target, NOBODY, NOBODY)
    else:
        user_folder.mkdir(mode=0o700)
        if case == "other owner":
            os.chown(user_folder, NOBODY, NOBODY)
        else:
            os.chmod(user_folder, int(case.split()[1], 8))
    before = sorted(p.name for p in tmp_path.rglob("*"))
    code, err = run_default(capsys, tmp_path)
    line = one_error_line(err)
    assert code == 3, err
    assert str(user_folder) in line
    expected = {"other owner": "owned by nobody (uid 65534)", "symlink": "symbolic link",
                "symlink to other's": "symbolic link"}.get(case, f"mode 0{case[-3:]}")
    assert expected in line, line
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing made or logged


@pytest.mark.parametrize(("mode", "ok"), [(0o700, True), (0o750, True), (0o710, True),
                                          (0o770, False), (0o705, False), (0o755, False),
                                          (0o1777, False)])
def test_a_given_socket_folder_may_let_its_group_in_and_nobody_else(capsys, tmp_path, mode,
                                                                   ok):
    folder = tmp_path / "sockets"
    folder.mkdir()
    os.chmod(folder, mode)
    code, err = run_cli(capsys, "run", "--config", str(MOCK), "--duration", "0.2",
                        "--socket", str(folder / "c.sock"), "--log-dir", str(tmp_path))
    if ok:
        assert code == 0, err
    else:
        assert code == 3 and f"mode {mode:04o}" in one_error_line(err), err
        assert not list(tmp_path.glob("*.mcap"))


@pytest.mark.parametrize(("above", "ok"), [(0o777, False), (0o1777, True), (0o775, False)])
def test_a_folder_above_that_others_can_write_is_refused_unless_sticky(capsys, tmp_path,
                                                                       above, ok):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, above)
    folder = shared / "mine"
    folder.mkdir(mode=0o700)
    code, err = run_cli(capsys, "run", "--config", str(MOCK), "--duration", "0.2",
                        "--socket", str(folder / "c.sock"), "--log-dir", str(tmp_path))
    if ok:
        assert code == 0, err
    else:
        assert code == 3 and f"{shared} (owner root (uid 0), mode {above:04o})" in \
            one_error_line(err), err


def test_the_socket_is_unreachable_until_checked_and_then_takes_its_folders_group(
        tmp_path, monkeypatch):
    folder = tmp_path / "s"
    folder.mkdir(mode=0o750)
    os.chown(folder, -1, NOBODY)
    seen: list[int] = []
    real = socket_access.check_socket_file

    def spy(path: Path) -> None:
        seen.append(os.lstat(path).st_mode & 0o7777)
        real(path)

    monkeypatch.setattr(socket_access, "check_socket_file", spy)
    old_umask = os.umask(0)  # the widest umask: the socket's own mode must do the work
    try:
        sock = bind_socket(folder / "c.sock")
    finally:
        os.umask(old_umask)
    sock.close()
    assert seen == [0o600]  # as bound: nobody else could connect before the check
    st = (folder / "c.sock").lstat()
    assert st.st_mode & 0o7777 == 0o660 and st.st_gid == NOBODY


@pytest.mark.parametrize("case", ["other owner", "mode 0666", "not a socket"])
def test_a_socket_file_that_is_not_ours_after_bind_is_refused(tmp_path, case):
    path = tmp_path / "c.sock"
    if case == "not a socket":
        path.write_text("x")
    else:
        with socket.socket(socket.AF_UNIX) as s:
            s.bind(str(path))
        os.chmod(path, 0o666 if case == "mode 0666" else 0o600)
        if case == "other owner":
            os.chown(path, NOBODY, NOBODY)
    with pytest.raises(SocketRefused, match="not this daemon's socket"):
        check_socket_file(path)


# -- a second user -----------------------------------------------------------------------


@pytest.fixture
def shared_folder() -> Iterator[Path]:
    """A socket folder nobody's group may enter (0750 root:nogroup), outside pytest's private
    temporary folder so that the second user can reach it."""
    folder = Path(tempfile.mkdtemp(prefix="runbot-test-"))
    os.chmod(folder, 0o750)
    os.chown(folder, 0, NOBODY)
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def other_group() -> grp.struct_group:
    for group in grp.getgrall():
        if group.gr_gid not in (0, NOBODY):
            return group
    pytest.skip("no group beside root and nogroup to name as control_group")


def ask(sock: Path, *requests: dict[str, Any]) -> Callable[[], list[dict[str, Any]]]:
    return lambda: [request(sock, r) for r in requests]


def test_another_user_may_only_ask_status_and_estop(tmp_path, shared_folder):
    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = shared_folder / "c.sock"
    daemon = Daemon(config, sock)
    replies = as_user(NOBODY, NOBODY, [], ask(
        sock, {"cmd": "status"}, {"cmd": "start"}, {"cmd": "set", "key": "w", "value": 0.3},
        {"cmd": "heartbeat"}, {"cmd": "stop"}, {"cmd": "estop"}, {"cmd": "reset"}))
    status, start, set_w, beat, stop, estop, reset = replies
    assert status["ok"] and status["result"]["state"] == "running"
    for refused, words in ((start, "start"), (set_w, "set w"), (beat, "heartbeat"),
                           (stop, "stop"), (reset, "reset")):
        assert refused == {"ok": False, "kind": "permission", "error": refused["error"]}
        assert "nobody (uid 65534), pid" in refused["error"] and repr(words) in \
            refused["error"] and "status and estop" in refused["error"], refused
    assert estop["ok"] and estop["result"]["state"] == "latched"
    after = until(lambda: request(sock, {"cmd": "status"}),  # a status is up to 50 ms old
                  lambda r: r["result"]["state"] != "running")["result"]
    assert after["state"] == "latched" and after["w"] == config.w  # set w never applied
    events = read_log(daemon.stop().log).topic("/runbot/events")
    refusals = [e["message"] for e in events if e["kind"] == "permission"]
    assert refusals and refusals[0].startswith("refused 'start' from nobody (uid 65534)")


def test_members_of_the_control_group_may_command(tmp_path, shared_folder):
    group = other_group()
    config = replace(load_config(MOCK), log_dir=tmp_path, control_group=group.gr_name)
    sock = shared_folder / "c.sock"
    daemon = Daemon(config, sock)
    member = as_user(NOBODY, NOBODY, [group.gr_gid], ask(
        sock, {"cmd": "set", "key": "w", "value": 0.3}, {"cmd": "stop"}))
    outsider = as_user(NOBODY, NOBODY, [], ask(sock, {"cmd": "start"}))
    daemon.stop()
    assert member[0] == {"ok": True, "result": {"w": 0.3}} and member[1]["ok"], member
    assert outsider[0]["kind"] == "permission"
    assert f"members of group {group.gr_name}" in outsider[0]["error"]


def test_a_flood_of_refused_commands_is_logged_as_a_count(tmp_path, shared_folder):
    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = shared_folder / "c.sock"
    daemon = Daemon(config, sock)

    def flood() -> int:
        with socket.socket(socket.AF_UNIX) as raw:
            raw.connect(str(sock))
            stream = raw.makefile("rb")
            kinds = []
            for _ in range(300):
                raw.sendall(b'{"cmd": "start"}\n')
                kinds.append(json.loads(stream.readline())["kind"])
        return sum(k == "permission" for k in kinds)

    assert as_user(NOBODY, NOBODY, [], flood) == 300
    events = [e for e in read_log(daemon.stop().log).topic("/runbot/events")
              if e["kind"] == "permission"]
    assert 1 <= len(events) <= 5  # the log is not flooded...
    more = [re.search(r"\((\d+) more refused", e["message"]) for e in events]
    counted = sum(1 + (int(m.group(1)) if m else 0) for m in more)
    assert counted == 300  # ...and every refusal is counted


def test_another_users_status_polls_are_no_heartbeat(tmp_path, shared_folder):
    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = shared_folder / "c.sock"
    # no mlockall: locking a test process's memory can hold the loop's first tick for seconds
    daemon = Daemon(config, sock, heartbeat_s=0.5, realtime=False)

    def poll() -> str | None:
        """Poll every 0.1 s, five times per heartbeat, until the fault comes (bounded: on a
        loaded machine the loop may start ticking a while after the socket is up)."""
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            fault = request(sock, {"cmd": "status"})["result"]["fault"]
            if fault is not None:
                return fault
            time.sleep(0.1)
        return None

    fault = as_user(NOBODY, NOBODY, [], poll)
    daemon.stop()
    assert fault is not None and "lost heartbeat" in fault


def test_an_unknown_control_group_is_refused_by_name(capsys, tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text(MOCK.read_text() + "control_group: no-such-group-here\n")
    code, err = run_cli(capsys, "run", "--config", str(config), "--duration", "0.2",
                        "--socket", str(tmp_path / "c.sock"), "--log-dir", str(tmp_path))
    assert code == 2 and "control_group: no group named 'no-such-group-here'" in \
        one_error_line(err)
    config.write_text(MOCK.read_text() + "control_group: 'a b'\n")
    with pytest.raises(ConfigError, match=r"control_group.*not a group name"):
        load_config(config)


# -- every slot taken ----------------------------------------------------------------------


def idle_clients(sock: Path, n: int) -> list[socket.socket]:
    clients = []
    for _ in range(n):
        c = socket.socket(socket.AF_UNIX)
        c.connect(str(sock))
        clients.append(c)
    return clients


def until(ask: Callable[[], dict[str, Any]], done: Callable[[dict[str, Any]], bool],
          seconds: float = 30.0) -> dict[str, Any]:
    """Ask again until the reply is ``done`` (the daemon takes connections when it gets the
    CPU, later on a loaded machine); the last reply."""
    deadline = time.monotonic() + seconds
    while not done(reply := ask()):
        assert time.monotonic() < deadline, reply
        time.sleep(0.05)
    return reply


def test_estop_gets_through_when_every_slot_is_taken(tmp_path, monkeypatch):
    monkeypatch.setattr(control_socket, "ESTOP_WAIT_S", 3.0)
    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = tmp_path / "c.sock"
    daemon = Daemon(config, sock)
    held = idle_clients(sock, control_socket.MAX_CLIENTS)
    try:
        busy = until(lambda: request(sock, {"cmd": "status"}), lambda r: not r["ok"])
        assert busy["kind"] == "busy" and "only estop is served" in busy["error"]
        assert request(sock, {"cmd": "estop"}) == {"ok": True, "result": {"state": "latched"}}
        overflow = idle_clients(sock, control_socket.ESTOP_SLOTS)
        # once the reserve is taken too, an estop is refused at once (a served one meanwhile
        # found a reserve slot still free)
        refused = until(lambda: request(sock, {"cmd": "estop"}), lambda r: not r["ok"])
        assert refused["kind"] == "busy" and "only estop is served" in refused["error"]
        for c in overflow:  # each closed by the daemon: silently after its ESTOP_WAIT_S, or
            c.settimeout(20.0)  # with a refusal if it came while a served estop held a slot
            said = b"".join(iter(lambda c=c: c.recv(4096), b""))
            assert said == b"" or json.loads(said)["kind"] == "busy", said
        assert request(sock, {"cmd": "estop"})["ok"]
    finally:
        for c in held:
            c.close()
    time.sleep(0.2)
    assert request(sock, {"cmd": "status"})["result"]["fault"] == "estop requested"
    daemon.stop()


def test_idle_connections_are_closed(tmp_path, monkeypatch):
    monkeypatch.setattr(control_socket, "IDLE_TIMEOUT_S", 0.5)
    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = tmp_path / "c.sock"
    daemon = Daemon(config, sock)
    held = idle_clients(sock, control_socket.MAX_CLIENTS)
    try:
        for c in held:
            c.settimeout(5.0)
        assert all(c.recv(100) == b"" for c in held)  # closed by the daemon
        assert request(sock, {"cmd": "status"})["ok"]  # the slots are free again
    finally:
        for c in held:
            c.close()
    daemon.stop()


# -- runbot ctl ------------------------------------------------------------------------------


def test_ctl_takes_the_services_socket_when_there_else_its_own(tmp_path):
    service, own = tmp_path / "run" / "control.sock", tmp_path / "own.sock"
    service.parent.mkdir()
    assert find_socket(service, own) == own  # neither is there: the error names its own
    with socket.socket(socket.AF_UNIX) as mine:
        mine.bind(str(own))
        assert find_socket(service, own) == own
        with socket.socket(socket.AF_UNIX) as theirs:
            theirs.bind(str(service))
            assert find_socket(service, own) == service
    service.unlink()
    service.write_text("not a socket")
    assert find_socket(service, own) == own


def test_ctl_names_the_services_socket_when_this_user_may_not_look_in(shared_folder):
    closed = shared_folder / "closed"
    closed.mkdir(mode=0o700)
    service = closed / "control.sock"
    with socket.socket(socket.AF_UNIX) as theirs:
        theirs.bind(str(service))
        found = as_user(NOBODY, NOBODY, [], lambda: str(find_socket(service, Path("/none"))))
    assert found == str(service)


def test_ctl_exit_status_for_a_command_not_permitted(tmp_path, shared_folder):
    from runbot_hw.cli import main

    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = shared_folder / "c.sock"
    daemon = Daemon(config, sock)
    codes = as_user(NOBODY, NOBODY, [], lambda: [
        main(["-qq", "ctl", "status", "--socket", str(sock)]),
        main(["-qq", "ctl", "start", "--socket", str(sock)])])
    daemon.stop()
    assert codes == [0, 1]


def test_ctl_on_a_socket_this_user_may_not_reach_says_so(shared_folder, capfd):
    from runbot_hw.cli import main

    closed = shared_folder / "closed"
    closed.mkdir(mode=0o700)
    with socket.socket(socket.AF_UNIX) as theirs:
        theirs.bind(str(closed / "c.sock"))
        theirs.listen()
        code = as_user(NOBODY, NOBODY, [], lambda: main(
            ["ctl", "status", "--socket", str(closed / "c.sock")]))
    assert code == 3
    assert f"{closed / 'c.sock'}: not permitted to connect (this user may not enter {closed}" \
        in capfd.readouterr().err


def test_a_reply_written_before_the_request_is_read_still_reaches_the_client(tmp_path,
                                                                             monkeypatch):
    """A daemon with every slot taken answers busy and closes without reading: a client
    whose request then meets a closed socket (EPIPE) still reads that answer."""
    import threading

    path = tmp_path / "s.sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen()
    closed = threading.Event()

    def refuse() -> None:
        conn, _ = server.accept()
        conn.send(b'{"ok": false, "kind": "busy", "error": "full"}\n')  # not the patched one
        conn.close()
        closed.set()

    threading.Thread(target=refuse, daemon=True).start()

    def late(sock: socket.socket, data: bytes) -> None:
        """The request sent after the daemon closed: what the kernel answers then."""
        assert closed.wait(60)
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(socket.socket, "sendall", late)
    assert request(path, {"cmd": "estop"}) == {"ok": False, "kind": "busy", "error": "full"}
    server.close()
