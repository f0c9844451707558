"""Stalls, idle pacing and the log as faults: a loop that did not run for longer than its tick
budget latches in safe-off with the stall's length, a latched loop on a board that sets the
pace is still paced, a log that can no longer be written stops the robot."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest
from processes import wait_for_log

from firmware_io.mock import MockBoard, MockFault
from firmware_io.samples import JOINTS, RawSample
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer, Mode, RealTimePacer
from runbot_hw.daemon.safety import SafetyLimits, SafetyMonitor
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import EVENT_TOPIC, TICK_TOPIC
from runbot_hw.recording.writer import Recorder

MOCK = SHIPPED / "config" / "mock.yaml"


@pytest.fixture(scope="module")
def mock_pipeline():
    return build_pipeline(load_config(MOCK))


class SlowOnceBoard(MockBoard):
    """A mock whose read at one tick takes ``pause_s``: the loop is starved for that long."""

    def __init__(self, at: int, pause_s: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.at, self.pause_s = at, pause_s

    def _read(self) -> RawSample:
        if self._tick == self.at:
            time.sleep(self.pause_s)
        return super()._read()


def is_zero(command) -> bool:
    return all(command.motor_v[j] == 0.0 for j in JOINTS)


def test_a_starved_tick_is_a_stall_fault_with_its_length(mock_pipeline):
    board = SlowOnceBoard(100, 0.3).open()
    safety = SafetyMonitor(mock_pipeline.calibration, 250.0)
    loop = ControlLoop(board, mock_pipeline, None, RealTimePacer(250.0), max_ticks=200,
                       latch=False, safety=safety)
    result = loop.run()
    assert result.fault is not None and result.fault.startswith("stall:"), result.fault
    assert "25 periods" in result.fault
    stalled_s = float(result.fault.split("did not run for ")[1].split(" s")[0])
    assert 0.29 <= stalled_s < 5.0
    assert result.ticks == 101  # found at the first tick after the slow one
    assert is_zero(board.commands[-1]) and board.commands[-1].ubc_pulse_us == \
        board.ubc_zero_pulse_us  # safe-off went out


def test_a_stall_shorter_than_the_budget_is_not_a_fault(mock_pipeline):
    board = SlowOnceBoard(100, 0.3).open()
    safety = SafetyMonitor(mock_pipeline.calibration, 250.0, SafetyLimits(stall_ticks=250))
    loop = ControlLoop(board, mock_pipeline, None, RealTimePacer(250.0), max_ticks=200,
                       safety=safety)
    assert loop.run().fault is None


def test_a_pause_of_a_lockstep_simulation_is_no_stall(mock_pipeline):
    """The board's time advances only with the loop's calls: its world paused too."""
    board = SlowOnceBoard(100, 0.3, lockstep=True).open()
    assert board.simulated_time
    loop = ControlLoop(board, mock_pipeline, None, LockstepPacer(), max_ticks=200,
                       safety=SafetyMonitor(mock_pipeline.calibration, 250.0))
    assert loop.run().fault is None


class StarvedPacer(RealTimePacer):
    """Real time, but its ``at``-th wait returns ``pause_s`` late, as a starved process's."""

    def __init__(self, rate_hz: float, at: int, pause_s: float) -> None:
        super().__init__(rate_hz)
        self.at, self.pause_s, self.n = at, pause_s, 0

    def wait(self) -> tuple[int, int]:
        self.n += 1
        if self.n == self.at:
            time.sleep(self.pause_s)
        return super().wait()


def test_a_stall_while_latched_is_an_event_not_a_second_fault(mock_pipeline, tmp_path):
    board = MockBoard().open()
    recorder = Recorder(tmp_path / "run.mcap")
    loop = ControlLoop(board, mock_pipeline, recorder, StarvedPacer(250.0, 50, 0.3),
                       max_ticks=100, latch=True,
                       safety=SafetyMonitor(mock_pipeline.calibration, 250.0))
    loop.submit("estop")
    loop.run()
    recorder.close()
    events = read_log(tmp_path / "run.mcap").topic(EVENT_TOPIC)
    kinds = [e["kind"] for e in events]
    assert kinds.count("fault") == 1 and loop.fault == "estop requested"
    (stall,) = [e for e in events if e["kind"] == "stall"]
    assert stall["data"]["stall_s"] >= 0.29 and stall["data"]["budget_ticks"] == 25
    assert stall["level"] == 3  # foxglove.Log WARNING


def test_a_latched_loop_on_a_clocked_board_stays_paced(mock_pipeline):
    """Latched, the loop reads nothing; on a board that sets the pace nothing would make it
    wait. It must tick at the board's rate, not spin a core."""
    board = MockBoard(lockstep=True, faults=[MockFault("nan", 5, "accel")]).open()
    loop = ControlLoop(board, mock_pipeline, None, LockstepPacer(), latch=True,
                       safety=SafetyMonitor(mock_pipeline.calibration, 250.0))
    cpu: dict[str, float] = {}

    def control() -> None:
        t0 = time.thread_time()
        loop.run()
        cpu["s"] = time.thread_time() - t0

    thread = threading.Thread(target=control)
    t0 = time.monotonic()
    thread.start()
    time.sleep(1.0)
    loop.stop.set()
    thread.join(5)
    wall = time.monotonic() - t0
    assert loop.mode is Mode.LATCHED
    assert loop.tick <= 250 * wall + 10  # at the board's rate, after the 5 running ticks
    assert cpu["s"] < 0.25 * wall, cpu  # a spinning loop uses all of the second


def test_stale_sample_latches_on_the_fifth_identical_read(mock_pipeline):
    board = MockBoard(lockstep=True, faults=[MockFault("stale", 50)]).open()
    loop = ControlLoop(board, mock_pipeline, None, LockstepPacer(), max_ticks=400,
                       safety=SafetyMonitor(mock_pipeline.calibration, 250.0))
    result = loop.run()
    # read 49 is the last fresh sample; reads 50, 51, 52 and 53 repeat it: the fifth
    # identical read is on tick 53
    assert result.ticks == 53
    assert result.fault == "stale sample: the board gave sample 49 5 times in a row"
    assert SafetyLimits().stale_ticks == 5


def test_a_deleted_log_file_latches_safe_off(mock_pipeline, tmp_path):
    board = MockBoard(lockstep=True).open()
    recorder = Recorder(tmp_path / "logs" / "run.mcap")
    loop = ControlLoop(board, mock_pipeline, recorder, RealTimePacer(250.0), max_ticks=500,
                       latch=True, safety=SafetyMonitor(mock_pipeline.calibration, 250.0))
    threading.Timer(0.5, shutil.rmtree, (tmp_path / "logs",)).start()
    result = loop.run()
    recorder.close()
    assert result.fault is not None
    assert result.fault.startswith("the log cannot be written: ")
    assert "the log file is gone" in result.fault
    assert is_zero(board.commands[-1])


def test_a_log_problem_latches_only_with_a_safety_monitor(mock_pipeline, tmp_path):
    """Trials without the monitor keep running (the writer counts what it drops); the daemon
    does not drive a robot it cannot record."""
    for safety in (None, SafetyMonitor(mock_pipeline.calibration, 250.0)):
        board = MockBoard(lockstep=True).open()
        recorder = Recorder(tmp_path / f"run-{safety is None}.mcap")
        recorder.problem = "disk full (No space left on device) after 10 records"
        loop = ControlLoop(board, mock_pipeline, recorder, LockstepPacer(), max_ticks=50,
                           safety=safety)
        result = loop.run()
        recorder.close()
        if safety is None:
            assert result.fault is None and result.ticks == 50
        else:
            assert result.fault == ("the log cannot be written: disk full (No space left on "
                                    "device) after 10 records")
            assert result.ticks == 0


def run_daemon_child(tmp_path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", str(MOCK), "--board",
         "mock://", "--no-socket", "--log-dir", str(tmp_path / "logs"), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigstop_of_the_daemon_is_a_stall_fault_with_safe_off(tmp_path):
    proc = run_daemon_child(tmp_path, "--duration", "4")
    path = wait_for_log(tmp_path / "logs", "run-*.mcap", proc)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGSTOP)
    time.sleep(0.5)
    resumed_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGCONT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "fault, board put in safe-off: stall: the control loop did not run for" in err
    log = read_log(path)
    events = log.topic(EVENT_TOPIC)
    (fault,) = [e for e in events if e["kind"] == "fault"]
    assert fault["message"].startswith("stall:") and fault["data"]["stall_s"] >= 0.45
    safe_off = next(e for e in events if e["kind"] == "safe_off"
                    and e["message"].startswith("after fault: stall"))
    written_ns = safe_off["timestamp"]["sec"] * 10**9 + safe_off["timestamp"]["nsec"]
    assert written_ns >= resumed_ns  # detected after the process went on, not before
    ticks = [t["tick"] for t in log.topic(TICK_TOPIC)]
    assert max(ticks) < fault["tick"]  # latched: nothing recorded after the fault


def test_the_log_folder_deleted_during_a_run_ends_in_exit_1(tmp_path):
    proc = run_daemon_child(tmp_path, "--duration", "3")
    wait_for_log(tmp_path / "logs", "run-*.mcap", proc)
    time.sleep(0.5)
    shutil.rmtree(tmp_path / "logs")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    assert "fault, board put in safe-off: the log cannot be written:" in err
    assert "the log file is gone (deleted, or its folder)" in err
    assert out.startswith("750 ticks")  # latched, the loop kept its rate to the end


def test_the_tick_budget_is_the_configs_stall_ticks(tmp_path):
    """stall_ticks: 250 (1 s at 250 Hz): the same 0.5 s stop is no fault."""
    config = tmp_path / "patient.yaml"
    config.write_text(MOCK.read_text() + "stall_ticks: 250\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", str(config), "--no-socket",
         "--log-dir", str(tmp_path / "logs"), "--duration", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    path = wait_for_log(tmp_path / "logs", "run-*.mcap", proc)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGSTOP)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGCONT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    kinds = [e["kind"] for e in read_log(path).topic(EVENT_TOPIC)]
    assert "fault" not in kinds and "overrun" in kinds  # seen as skipped ticks only
    assert read_log(path).metadata["config"]["stall_ticks"] == 250


@pytest.mark.parametrize("value", ["0", "-3", "2.5", "true", "1e9", "'x'"])
def test_a_stall_budget_that_is_not_a_tick_count_is_refused(tmp_path, value):
    from runbot_hw.errors import ConfigError

    config = tmp_path / "bad.yaml"
    config.write_text(MOCK.read_text() + f"stall_ticks: {value}\n")
    with pytest.raises(ConfigError, match="stall_ticks"):
        load_config(config)


def test_a_stopped_daemon_on_a_serial_device_trips_its_watchdog_then_latches_a_stall(tmp_path):
    """The bridge device (emulated on a pty, in this process) keeps its clock while the daemon
    is stopped: its watchdog sets the outputs safe during the stop; once continued, the daemon
    latches a stall (not a read timeout, although its read waited longer than 0.5 s)."""
    from firmware_io.serial_bridge.emulator import PtyEmulator

    calibration = tmp_path / "serial.yaml"
    calibration.write_text((SHIPPED / "calibration" / "mock.yaml").read_text().replace(
        "board: mock", "board: serial"))
    config = tmp_path / "serial.yaml.run"
    config.write_text(MOCK.read_text() + "stall_ticks: 100\n")  # the device shares our CPU
    emulator = PtyEmulator(MockBoard(), realtime=True).start()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "runbot_hw.cli", "run", "--config", str(config),
             "--calibration", str(calibration), "--board", f"serial://{emulator.port}",
             "--no-socket", "--log-dir", str(tmp_path / "logs"), "--duration", "4"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        path = wait_for_log(tmp_path / "logs", "run-*.mcap", proc)
        time.sleep(1.0)
        assert emulator.device.motors_on and emulator.device.watchdog_trips == 0
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(0.8)
        tripped = emulator.device.watchdog_trips
        os.kill(proc.pid, signal.SIGCONT)
        _out, err = proc.communicate(timeout=60)
    finally:
        emulator.close()
    assert tripped == 1  # the device made itself safe while the host was stopped
    assert proc.returncode == 1, err
    (fault,) = [e for e in read_log(path).topic(EVENT_TOPIC) if e["kind"] == "fault"]
    assert fault["message"].startswith("stall:"), fault["message"]
    assert fault["data"]["stall_s"] >= 0.75


def test_the_heartbeat_counts_from_the_first_tick_not_from_a_slow_start(mock_pipeline):
    """A loop built, then started a second later (mlockall of a large process, a board that
    opens slowly), is not faulted for the client's silence during the start: the dead-man
    counts from the first tick, and faults half a second after that."""
    loop = ControlLoop(MockBoard().open(), mock_pipeline, None, RealTimePacer(250.0),
                       max_ticks=50, heartbeat_s=0.5)
    time.sleep(1.0)  # the start
    assert loop.run().fault is None  # 0.2 s of ticks, inside the heartbeat
    late = ControlLoop(MockBoard().open(), mock_pipeline, None, RealTimePacer(250.0),
                       max_ticks=250, heartbeat_s=0.5, latch=False)
    assert "lost heartbeat" in (late.run().fault or "")  # 1 s of silence after the start
