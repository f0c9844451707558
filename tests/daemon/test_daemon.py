"""The daemon in production: the safety latch, the control socket, systemd notify, logs that
survive a kill."""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace

import pytest
from processes import wait_for_log

from firmware_io.mock import MockBoard, MockFault
from firmware_io.samples import JOINTS
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.control_client import request
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import (
    SPIN_FIFO_NS,
    SPIN_NS,
    ControlLoop,
    LockstepPacer,
    RealTimePacer,
)
from runbot_hw.daemon.control_socket import Notifier, parse_request
from runbot_hw.daemon.process import run_daemon
from runbot_hw.daemon.safety import SafetyMonitor
from runbot_hw.recording.reader import read_log, recover
from runbot_hw.recording.schemas import TICK_TOPIC

MOCK = SHIPPED / "config" / "mock.yaml"


@pytest.fixture(scope="module")
def mock_pipeline():
    return build_pipeline(load_config(MOCK))


class SkippingPacer(LockstepPacer):
    """Lockstep, but from tick 30 on every tick reports a missed deadline."""

    def __init__(self) -> None:
        self.n = 0

    def wait(self) -> tuple[int, int]:
        self.n += 1
        return 0, int(self.n > 30)


def lifted(t: float) -> float:
    return 4.0  # both feet read 'open' from the start


FAULTS = {
    "disconnect": ({"faults": [MockFault("disconnect", 50)]}, "board read failed"),
    "timeout": ({"faults": [MockFault("timeout", 50)]}, "timed out"),
    "stale": ({"faults": [MockFault("stale", 50)]}, "stale sample"),
    "nan": ({"faults": [MockFault("nan", 50, "accel")]}, "'accel' reads nan"),
    "out of range": ({"signals": {"lknee": [3.9] * 50 + [5.0] * 1000}}, "sensor lknee"),
    "fall": ({"signals": {"lfoot": lifted, "rfoot": lifted}}, "fall: no foot contact"),
    "overrun streak": ({}, "overrun streak"),
}


@pytest.mark.parametrize("fault", FAULTS)
def test_every_fault_latches_safe_off_until_reset(mock_pipeline, fault):
    options, cause = FAULTS[fault]
    board = MockBoard(lockstep=True, **options).open()
    pacer = SkippingPacer() if fault == "overrun streak" else LockstepPacer()
    loop = ControlLoop(board, mock_pipeline, None, pacer, max_ticks=400, latch=True,
                       safety=SafetyMonitor(mock_pipeline.calibration, 250.0),
                       idle_pacer=LockstepPacer())  # latched ticks as fast as running ones
    result = loop.run()
    assert result.fault is not None and cause in result.fault, result.fault
    # safe-off went out in the tick of the fault: the last command is the zero command,
    # and nothing was written after it although the loop kept ticking; a disconnected board
    # takes no write at all, safe-off included
    last = board.commands[-1]
    if fault == "disconnect":
        assert len(board.commands) == 50
    else:
        assert all(last.motor_v[j] == 0.0 for j in JOINTS)
        assert last.ubc_pulse_us == board.ubc_zero_pulse_us
    written = len(board.commands)
    loop.max_ticks += 100
    assert loop.run().fault == result.fault  # still latched: it never resumes by itself
    assert len(board.commands) == written
    assert loop.status()["state"] == "latched"
    reply = loop.submit("reset")
    loop.max_ticks = loop.tick + 300
    loop.run()
    assert reply.result()["cleared"] == result.fault
    if fault == "timeout":  # a one-off: control resumes
        assert loop.fault is None
    else:  # the mock keeps the fault up, so it is detected and latched again
        assert loop.fault is not None and cause in loop.fault


def test_reset_resumes_control_after_a_transient_fault(mock_pipeline):
    board = MockBoard(lockstep=True, faults=[MockFault("timeout", 20)]).open()
    loop = ControlLoop(board, mock_pipeline, None, LockstepPacer(), max_ticks=60, latch=True,
                       safety=SafetyMonitor(mock_pipeline.calibration, 250.0))
    assert "timed out" in loop.run().fault
    n = len(board.commands)
    loop.submit("reset")
    loop.max_ticks += 50
    result = loop.run()
    assert result.fault is None and len(board.commands) == n + 50


def test_commands_apply_between_ticks_and_bad_ones_change_nothing(mock_pipeline):
    board = MockBoard(lockstep=True).open()
    loop = ControlLoop(board, mock_pipeline, None, LockstepPacer(), max_ticks=5, latch=True,
                       gaits={"default": mock_pipeline.gait})
    good, bad_gait, bad_cmd = loop.submit("set_w", 0.1), loop.submit("set_gait", "moon"), \
        loop.submit("fly")
    loop.run()
    assert good.result() == {"w": 0.1} and loop.pipeline.w == 0.1
    with pytest.raises(ValueError, match="unknown gait"):
        bad_gait.result()
    with pytest.raises(ValueError, match="unknown command"):
        bad_cmd.result()
    est = loop.submit("estop")
    start = loop.submit("start")
    loop.max_ticks += 2
    loop.run()
    assert est.result() == {"state": "latched"}
    with pytest.raises(RuntimeError, match="reset first"):
        start.result()


def test_lost_heartbeat_latches(mock_pipeline):
    board = MockBoard(rate_hz=250.0).open()

    loop = ControlLoop(board, mock_pipeline, None, RealTimePacer(250.0), max_ticks=150,
                       latch=True, heartbeat_s=0.2)
    threading.Timer(0.1, lambda: loop.submit("heartbeat")).start()  # one beat, then silence
    result = loop.run()
    assert result.fault is not None and "lost heartbeat" in result.fault
    # latched 0.2 s after the last request (tick ~75), not 0.2 s into the run (tick 50);
    # ticks the pacer skipped under load count as time too
    latched_at = [c.motor_v["lhip"] for c in board.commands].index(0.0) + result.missed
    assert 70 <= latched_at <= 115


@pytest.mark.parametrize("line", [
    b"not json\n", b"\xff\xfe\x00garbage\n", b"[1, 2]\n", b'{"cmd": "explode"}\n',
    b'{"cmd": "set", "key": "w", "value": "x"}\n', b'{"cmd": "set", "key": "rate"}\n',
    b'{"cmd": "set", "key": "w", "value": true}\n', b'{"nocmd": 1}\n',
    b'{"cmd": "note"}\n', b'{"cmd": "note", "text": "  "}\n', b'{"cmd": "note", "text": 5}\n',
    b'{"cmd": "note", "text": "\\u001b[2J wipe the screen"}\n',
    b'{"cmd": "note", "text": "' + b"x" * 2001 + b'"}\n',
])
def test_malformed_requests_are_refused(line):
    with pytest.raises(ValueError):
        parse_request(line)


def _daemon_thread(config, duration, socket_path, notify=None):
    box = {}

    def target():
        box["result"] = asyncio.run(run_daemon(config, duration, socket_path=socket_path,
                                               notify=notify))

    thread = threading.Thread(target=target)
    thread.start()
    # serving, not only bound: the daemon binds at 0600, checks, then opens it to its group
    # and listens, so a socket that merely exists may not have its final mode yet
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and thread.is_alive():
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
            try:
                probe.connect(str(socket_path))
                break
            except OSError:
                time.sleep(0.02)
    return thread, box


def test_control_socket_end_to_end(tmp_path):
    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = tmp_path / "ctl.sock"
    thread, box = _daemon_thread(config, 3.0, sock)
    assert oct(sock.stat().st_mode & 0o777) == "0o660"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as raw:
        raw.connect(str(sock))
        raw.sendall(b"garbage\n" + b'{"cmd": "explode"}\n' + b"x" * 40000 + b"\n")
        stream = raw.makefile()
        replies = [json.loads(stream.readline()) for _ in range(3)]
    assert [r["ok"] for r in replies] == [False, False, False]
    assert "not a JSON line" in replies[0]["error"]
    assert "unknown command 'explode'" in replies[1]["error"]
    assert replies[2]["error"] == "request line too long"
    status = request(sock, {"cmd": "status"})["result"]
    assert status["state"] == "running" and status["w"] == config.w
    assert request(sock, {"cmd": "set", "key": "w", "value": 0.2})["result"] == {"w": 0.2}
    assert request(sock, {"cmd": "estop"})["result"]["state"] == "latched"
    status = request(sock, {"cmd": "status"})["result"]
    assert status["state"] == "latched" and status["fault"] == "estop requested"
    assert request(sock, {"cmd": "reset"})["result"]["cleared"] == "estop requested"
    assert request(sock, {"cmd": "status"})["result"]["state"] == "running"
    thread.join(10)
    assert not sock.exists()
    log = read_log(box["result"].log)
    kinds = [e["kind"] for e in log.topic("/runbot/events")]
    assert "fault" in kinds and "reset" in kinds and kinds[-1] == "stop"


def test_notify_messages_and_watchdog_stops_when_the_loop_hangs(tmp_path, monkeypatch):
    addr = tmp_path / "notify.sock"
    received: list[tuple[float, str]] = []
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as server:
        server.bind(str(addr))
        server.settimeout(0.2)
        stop = threading.Event()

        def listen():
            while not stop.is_set():
                try:
                    received.append((time.monotonic(), server.recv(4096).decode()))
                except TimeoutError:
                    continue

        listener = threading.Thread(target=listen)
        listener.start()
        monkeypatch.setenv("WATCHDOG_USEC", "100000")  # ping every 50 ms
        monkeypatch.delenv("WATCHDOG_PID", raising=False)
        hang = threading.Event()

        class HangingBoard(MockBoard):
            def _read(self):
                if self._tick == 250:  # one second in, the read hangs for 1.5 s
                    hang.set()
                    time.sleep(1.5)
                return super()._read()

        from firmware_io.board import register_board

        register_board("hangmock", HangingBoard)
        # a MockBoard underneath, so the mock calibration fits (calibration_kind "mock")
        config = replace(load_config(MOCK), log_dir=tmp_path, board="hangmock://")
        thread, _ = _daemon_thread(config, 4.0, tmp_path / "c.sock", Notifier(str(addr)))
        thread.join(20)
        stop.set()
        listener.join()
    messages = [m for _, m in received]
    assert messages[0].startswith("READY=1")
    assert any(m.startswith("STATUS=running tick") for m in messages)
    assert messages[-1] == "STOPPING=1"
    pings = [t for t, m in received if m == "WATCHDOG=1"]
    assert len(pings) > 20
    gaps = [b - a for a, b in itertools.pairwise(pings)]
    assert max(gaps) > 0.8  # no WATCHDOG=1 while the loop was stuck in read()
    assert sorted(gaps)[len(gaps) // 2] < 0.1  # otherwise every ~50 ms


def test_sigkill_leaves_a_recoverable_log(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", str(MOCK),
         "--log-dir", str(tmp_path), "--no-socket"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    wait_for_log(tmp_path, "run-*.mcap", proc)
    time.sleep(3.0)  # the daemon ticks at 250 Hz meanwhile: several chunks written
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    (path,) = tmp_path.glob("run-*.mcap")
    unfinished = read_log(path)
    assert not unfinished.complete
    n = len(unfinished.topic(TICK_TOPIC))
    assert n > 250  # several 64 KiB chunks were complete: well under a second lost
    out = recover(path, tmp_path / "recovered.mcap")
    fixed = read_log(out.out)
    assert fixed.complete and len(fixed.topic(TICK_TOPIC)) == n
    assert fixed.metadata["config"]["board"] == "mock://"


def test_runtime_changes_are_logged_and_replayed_bit_for_bit(tmp_path):
    from runbot_hw.offline.replay import replay

    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = tmp_path / "ctl.sock"
    thread, box = _daemon_thread(config, 3.0, sock)
    time.sleep(0.5)
    assert request(sock, {"cmd": "set", "key": "w", "value": 0.15})["ok"]
    time.sleep(0.3)
    assert request(sock, {"cmd": "set", "key": "gait", "value": "runbot2_sim"})["ok"]
    time.sleep(0.3)
    assert request(sock, {"cmd": "estop"})["ok"]
    time.sleep(0.1)
    assert request(sock, {"cmd": "reset"})["ok"]
    time.sleep(0.3)
    assert request(sock, {"cmd": "stop"})["ok"]
    time.sleep(0.1)
    assert request(sock, {"cmd": "start"})["ok"]
    noted = request(sock, {"cmd": "note", "text": "left knee squeaks\nfrom here on"})
    assert noted["ok"]
    thread.join(10)
    log = read_log(box["result"].log)
    events = {e["kind"]: e for e in log.topic("/runbot/events")}
    for kind in ("set_w", "set_gait", "fault", "reset", "stop_requested", "start_requested",
                 "note"):
        assert kind in events, kind
    assert events["note"]["data"] == {"note": "left knee squeaks\nfrom here on"}
    assert events["note"]["tick"] == noted["result"]["tick"]
    assert events["set_w"]["data"] == {"w": 0.15}
    assert events["set_gait"]["data"]["gait"]["name"] == "runbot2_sim"
    ticks = [t["tick"] for t in log.topic(TICK_TOPIC)]
    assert events["set_w"]["tick"] in ticks  # it took effect on a recorded tick
    result, pipeline, _ = replay(box["result"].log)
    assert result.identical, (result.first_diff_tick, result.first_diff)
    assert pipeline.w == 0.15 and pipeline.gait.name == "runbot2_sim"
    # without the events the replay would not match: the change is what makes it exact
    again, _, _ = replay(box["result"].log, w=config.w)
    assert not again.identical and again.first_diff_tick >= events["set_w"]["tick"]


def test_loop_modes_stop_latch_reset_start(mock_pipeline):
    from runbot_hw.daemon.control_loop import Mode

    board = MockBoard(lockstep=True).open()
    loop = ControlLoop(board, mock_pipeline, None, LockstepPacer(), max_ticks=3, latch=True)

    def step(command=None):
        reply = loop.submit(command) if command else None
        loop.max_ticks = loop.tick + 2
        loop.run()
        return reply.result() if reply else None

    step()
    assert loop.mode is Mode.RUNNING
    assert step("stop")["state"] == "stopped"
    n = len(board.commands)
    step()
    assert len(board.commands) == n  # stopped: nothing driven
    assert step("estop")["state"] == "latched"
    assert step("reset") == {"state": "stopped", "cleared": "estop requested"}  # as before
    assert step("start")["state"] == "running"
    step("estop")
    step("stop")  # while latched: remembered for after the reset
    assert loop.mode is Mode.LATCHED and loop.status()["state"] == "latched"
    assert step("reset")["state"] == "stopped"


def test_every_command_of_the_table_has_a_handler_in_the_loop():
    from runbot_hw.daemon.command_table import COMMANDS

    for command in COMMANDS:
        assert callable(getattr(ControlLoop, f"_cmd_{command.name}", None)), command.name


def test_ctl_prints_the_human_line_or_only_json(tmp_path, capsys):
    from runbot_hw.cli import main

    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = tmp_path / "ctl.sock"
    thread, _ = _daemon_thread(config, 2.0, sock)
    assert main(["ctl", "status", "--socket", str(sock)]) == 0
    plain = capsys.readouterr().out.strip().splitlines()
    assert len(plain) == 1 and plain[0].startswith("running tick ")
    assert main(["ctl", "--json", "status", "--socket", str(sock)]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["state"] == "running" and "timing" in status
    assert main(["ctl", "set", "w", "0.5", "--socket", str(sock)]) == 0
    assert capsys.readouterr().out.strip() == "w 0.5"
    assert main(["ctl", "set", "w", "nan", "--socket", str(sock)]) == 2
    assert main(["ctl", "estop", "--socket", str(sock)]) == 0
    assert main(["ctl", "start", "--socket", str(sock)]) == 1  # latched: not now
    assert "reset first" in capsys.readouterr().err
    thread.join(10)


def test_the_pacer_spins_shorter_on_a_sched_fifo_thread():
    """The spin holds the interpreter lock; under SCHED_FIFO (no timer slack) it is 50 µs."""
    seen: dict[str, int] = {}

    def start(name: str, fifo: bool) -> None:
        if fifo:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            except PermissionError:
                return
        pacer = RealTimePacer(250.0)
        pacer.start()
        seen[name] = pacer.spin_ns

    for name, fifo in (("normal", False), ("fifo", True)):
        thread = threading.Thread(target=start, args=(name, fifo))
        thread.start()
        thread.join()
    assert seen["normal"] == SPIN_NS
    if "fifo" not in seen:
        pytest.skip("SCHED_FIFO not permitted here")
    assert seen["fifo"] == SPIN_FIFO_NS
    fixed = RealTimePacer(250.0, spin_ns=7)
    fixed.start()
    assert fixed.spin_ns == 7


def test_a_notify_socket_nobody_reads_never_stalls_the_daemon(tmp_path, monkeypatch):
    """A supervisor that stops reading its notify socket (its queue holds ~10 datagrams)
    costs it messages, never the daemon's control socket."""
    from runbot_hw.daemon.signals import RunSignals

    addr = tmp_path / "notify.sock"
    signals = RunSignals()  # the daemon runs off the main thread: ended by hand below
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as deaf:
        deaf.bind(str(addr))
        monkeypatch.setenv("WATCHDOG_USEC", "10000")  # a ping every 5 ms: the queue fills
        monkeypatch.delenv("WATCHDOG_PID", raising=False)
        config = replace(load_config(MOCK), log_dir=tmp_path)
        sock = tmp_path / "c.sock"
        thread = threading.Thread(target=lambda: asyncio.run(run_daemon(
            config, None, socket_path=sock, notify=Notifier(str(addr)), signals=signals)))
        thread.start()
        deadline = time.monotonic() + 60
        while not sock.is_socket() and thread.is_alive() and time.monotonic() < deadline:
            time.sleep(0.02)
        answered = []
        for _ in range(10):
            time.sleep(0.15)
            answered.append(request(sock, {"cmd": "status"}, timeout=2.0)["ok"])
        signals.deliver(signal.SIGTERM)
        thread.join(30)
    assert answered == [True] * 10 and not thread.is_alive()


def test_ctl_note_takes_the_rest_of_the_words():
    from runbot_hw.daemon.command_table import CommandRefused, from_request, from_words

    request = from_words(["note", "new", "feet,", "run", "3"])
    assert request == {"cmd": "note", "text": "new feet, run 3"}
    assert from_request(request) == ("note", "new feet, run 3")
    with pytest.raises(CommandRefused, match="usage: runbot ctl note TEXT"):
        from_words(["note"])
