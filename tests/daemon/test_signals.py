"""Signals to a running daemon: a storm of stop signals during shut-down, SIGUSR1 as an
e-stop, and the signals that come before the loop exists."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import wait_for_log

from runbot_hw.control_client import request
from runbot_hw.daemon.signals import ESTOP_SIGNAL, STOP_SIGNALS, RunSignals
from runbot_hw.recording.reader import read_log


def start_run(tmp_path: Path, *extra: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--board", "mock://", "--log-dir",
         str(tmp_path), "--socket", str(tmp_path / "c.sock"), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_log(tmp_path, "run-*.mcap", proc)
    deadline = time.monotonic() + 30
    while not (tmp_path / "c.sock").is_socket() and time.monotonic() < deadline:
        time.sleep(0.02)
    return proc


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_second_signal_during_shutdown_cuts_nothing(tmp_path, sig):
    proc = start_run(tmp_path)
    time.sleep(0.5)
    os.kill(proc.pid, sig)
    os.kill(proc.pid, sig)  # two at once, then more until the process has gone
    sent = 2
    deadline = time.monotonic() + 60
    while proc.poll() is None:
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the daemon did not stop after {sent} signals")
        try:
            os.kill(proc.pid, sig)
        except ProcessLookupError:
            break
        sent += 1
        time.sleep(0.002)
    out, err = proc.communicate()
    assert proc.returncode == 0, (proc.returncode, sent, err)
    assert " ticks at 250 Hz" in out  # the command got to its last line
    (path,) = tmp_path.glob("run-*.mcap")
    log = read_log(path)
    assert log.complete
    events = log.topic("/runbot/events")
    kinds = [e["kind"] for e in events]
    assert "safe_off" in kinds and kinds[-1] == "stop", kinds
    safe_off = next(e for e in events if e["kind"] == "safe_off")
    assert safe_off["message"] == "end of run"
    assert events[-1]["message"] == f"signal {sig.name}"
    assert sent > 2


def test_sigusr1_is_an_estop_and_the_run_goes_on(tmp_path):
    proc = start_run(tmp_path)
    sock = tmp_path / "c.sock"
    assert request(sock, {"cmd": "status"})["result"]["state"] == "running"
    os.kill(proc.pid, ESTOP_SIGNAL)
    deadline = time.monotonic() + 10
    while request(sock, {"cmd": "status"})["result"]["state"] != "latched":
        assert time.monotonic() < deadline, "SIGUSR1 did not latch the loop"
        time.sleep(0.02)
    status = request(sock, {"cmd": "status"})["result"]
    assert status["fault"] == "estop requested"
    time.sleep(0.3)
    assert proc.poll() is None  # still running, latched in safe-off
    assert request(sock, {"cmd": "reset"})["result"]["cleared"] == "estop requested"
    os.kill(proc.pid, signal.SIGTERM)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "SIGUSR1: e-stop" in err
    (path,) = tmp_path.glob("run-*.mcap")
    kinds = [(e["kind"], e["message"]) for e in read_log(path).topic("/runbot/events")]
    assert ("signal", "SIGUSR1: e-stop") in kinds and ("fault", "estop requested") in kinds
    assert kinds[-1] == ("stop", "signal SIGTERM")


@pytest.fixture
def handlers():
    """The test process's own handlers, given back whatever a test does to them."""
    saved = {sig: signal.getsignal(sig) for sig in (*STOP_SIGNALS, ESTOP_SIGNAL)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def test_signals_before_the_loop_are_passed_on_when_it_attaches(handlers):
    seen: list[object] = []
    with RunSignals(final=True) as signals:
        assert signals.installed
        os.kill(os.getpid(), ESTOP_SIGNAL)
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # handled on this (the main) thread between bytecodes
        assert signals.stops == [signal.SIGTERM, signal.SIGTERM] and signals.estops == 1
        signals.attach(seen.append, lambda: seen.append("estop"))
        assert seen == [signal.SIGTERM, "estop"]  # the first stop only, and the e-stop
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert seen == [signal.SIGTERM, "estop"]  # already stopping: only counted
        signals.detach()
    # the process is on its way out after a stop: stop signals stay ignored, SIGUSR1 not
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    assert signal.getsignal(ESTOP_SIGNAL) == signal.SIG_DFL


def test_a_run_that_is_not_the_process_gives_the_handlers_back(handlers):
    before = signal.getsignal(signal.SIGINT)
    with RunSignals() as signals:
        assert signal.getsignal(signal.SIGINT) != before
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert signals.stops == [signal.SIGINT]
    assert signal.getsignal(signal.SIGINT) == before  # even after a stop signal
    with RunSignals(final=True):
        pass
    assert signal.getsignal(signal.SIGINT) == before  # final, but no stop signal came


def test_a_signal_that_interrupts_the_handler_of_the_first_does_not_lose_the_stop():
    """Python's handlers nest: a second signal can run its handler between two lines of the
    first's. Whichever order they interleave in, the loop is told to stop."""
    seen: list[int] = []
    signals = RunSignals()
    signals.attach(seen.append, lambda: None)

    class Interrupted(list):  # the second signal lands right after the first is counted
        def append(self, item: object) -> None:
            super().append(item)
            if len(self) == 1:
                signals.deliver(signal.SIGINT)

    signals.stops = Interrupted()
    signals.deliver(signal.SIGINT)
    assert len(signals.stops) == 2 and 1 <= len(seen) <= 2  # told (twice is harmless)
    told = len(seen)
    signals.deliver(signal.SIGINT)
    assert len(seen) == told and len(signals.stops) == 3  # once told, only counted
