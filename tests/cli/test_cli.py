import pytest
from processes import wait_for_log

from runbot_hw.cli import EXIT_FAULT, EXIT_INPUT, main
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import EVENT_TOPIC, TICK_TOPIC

MOCK = str(SHIPPED / "config" / "mock.yaml")


def only_log(log_dir):
    logs = list(log_dir.glob("run-*.mcap"))
    assert len(logs) == 1
    return logs[0]


def test_run_mock_two_seconds_writes_one_tick_per_period(tmp_path, capsys):
    code = main(["run", "--config", MOCK, "--board", "mock://", "--duration", "2",
                 "--log-dir", str(tmp_path)])
    assert code == 0
    log = read_log(only_log(tmp_path))
    ticks = log.topic(TICK_TOPIC)
    assert abs(len(ticks) - 500) <= 5  # one per 4 ms period, within 1 %
    # in real time: the sample times span the duration within 1 %
    span_s = (ticks[-1]["t_ns"] - ticks[0]["t_ns"]) / 1e9
    assert abs(span_s - 499 / 250) < 0.02
    assert {"config", "calibration", "gait", "im_weights", "board"} <= set(log.metadata)
    assert log.metadata["im_weights"]["name"] == "paper-table2"
    kinds = [e["kind"] for e in log.topic(EVENT_TOPIC)]
    assert kinds[0] == "start" and "safe_off" in kinds and kinds[-1] == "stop"
    assert "500 ticks" in capsys.readouterr().out


def test_fault_ends_in_safe_off_with_exit_status(tmp_path, capsys):
    code = main(["run", "--config", MOCK, "--board", "mock://?lockstep=1&fault=nan:accel@50",
                 "--duration", "2",
                 "--log-dir", str(tmp_path)])
    assert code == EXIT_FAULT
    assert "accel" in capsys.readouterr().err
    log = read_log(only_log(tmp_path))
    assert len(log.topic(TICK_TOPIC)) == 50
    events = log.topic(EVENT_TOPIC)
    fault = next(e for e in events if e["kind"] == "fault")
    assert fault["tick"] == 50 and "nan" in fault["message"]


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT", "SIGHUP", "SIGQUIT"])
def test_a_terminating_signal_safe_offs_and_finishes_the_log(tmp_path, signame):
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", MOCK, "--board", "mock://",
         "--log-dir", str(tmp_path), "--socket", str(tmp_path / "control.sock")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    wait_for_log(tmp_path, "*.mcap", proc)
    time.sleep(1.5)  # the daemon ticks at 250 Hz meanwhile
    proc.send_signal(getattr(signal, signame))
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    log = read_log(only_log(tmp_path))
    assert log.complete  # finish() ran: summary and footer written
    kinds = [e["kind"] for e in log.topic(EVENT_TOPIC)]
    assert "safe_off" in kinds
    stop = log.topic(EVENT_TOPIC)[-1]
    assert stop["kind"] == "stop" and stop["message"] == f"signal {signame}"
    assert len(log.topic(TICK_TOPIC)) > 100


def test_a_board_brings_its_calibration_but_a_mismatch_is_refused(tmp_path, capsys):
    from runbot_hw.recording.reader import read_log as read

    # the default config carries the simulated robot's calibration; --board mock:// alone
    # takes the shipped mock calibration instead
    code = main(["run", "--board", "mock://", "--duration", "0.2", "--no-socket",
                 "--log-dir", str(tmp_path)])
    assert code == 0, capsys.readouterr().err
    (log,) = tmp_path.glob("*.mcap")
    assert read(log).metadata["calibration"]["board"] == "mock"
    log.unlink()
    # a calibration given for another kind of board is still refused, naming what to pass
    code = main(["run", "--board", "mock://", "--calibration", "sim", "--duration", "1",
                 "--no-socket", "--log-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == EXIT_INPUT and "'sim' board, not 'mock://'" in err
    assert "--calibration mock (shipped)" in err
    assert not list(tmp_path.glob("*.mcap"))
    code = main(["run", "--board", "usbdux://", "--duration", "1", "--no-socket",
                 "--log-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == EXIT_INPUT and "runbot calibrate --board usbdux://" in err


def test_a_log_that_cannot_be_written_ends_with_a_clear_error_and_a_recoverable_file(tmp_path):
    """Writes fail for real (RLIMIT_FSIZE, EFBIG) where no disk reserve can help: a fault, so
    the robot is put in safe-off and the loop stays latched to the end of its duration; the
    exit status is 1 (a fault), the messages name the file, the fault and the way out."""
    import resource
    import signal
    import subprocess
    import sys

    def small_files() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, 150_000))

    proc = subprocess.run(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", MOCK, "--board", "mock://",
         "--duration", "2", "--log-dir", str(tmp_path / "logs"), "--no-socket"],
        preexec_fn=small_files, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout.startswith("500 ticks at 250 Hz")  # latched, it kept its rate
    assert "fault, board put in safe-off: the log cannot be written: " in proc.stderr
    log_file = only_log(tmp_path / "logs")
    assert f"{log_file}: writing the log failed" in proc.stderr and "recover" in proc.stderr
    recovered = tmp_path / "recovered.mcap"
    # the write that failed left half a record: recover lists it, and accepts the loss when told
    assert main(["log", "recover", str(log_file), "--out", str(recovered),
                 "--allow-loss"]) == 0
    ticks = [t["tick"] for t in read_log(recovered).topic(TICK_TOPIC)]
    assert 0 < len(ticks) < 500 and ticks == list(range(len(ticks)))


def test_sigterm_ends_a_sim_trial_with_a_finished_log(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "sim", "--duration", "60", "--realtime",
         "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    wait_for_log(tmp_path, "sim-*.mcap", proc)
    time.sleep(2.0)  # the trial runs in real time: about 500 ticks
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM and "Traceback" not in err
    (path,) = tmp_path.glob("sim-*.mcap")
    log = read_log(path)
    assert log.complete and len(log.topic(TICK_TOPIC)) > 100


def test_a_sim_trial_that_ends_on_a_fault_says_so_and_exits_1(tmp_path, capsys, monkeypatch):
    """A NaN from the simulated accelerometer at tick 100: the trial stops there, in safe-off;
    the outcome line says a fault stopped it (not "walking"), stderr names the fault."""
    import json
    import math

    from firmware_io import board as boards
    from firmware_io.sim.board import SimBoard

    class NanAt100(SimBoard):
        def _read(self):
            sample = super()._read()
            if self._tick >= 100:
                return type(sample)(sample.t_ns, {**sample.analog, "accel": math.nan},
                                    sample.digital, sample.seq)
            return sample

    monkeypatch.setitem(boards._registry, "sim", NanAt100)
    code = main(["sim", "--duration", "2", "--log-dir", str(tmp_path)])
    captured = capsys.readouterr()
    assert code == EXIT_FAULT, captured.err
    assert captured.out.startswith("stopped by a fault after 0.4 s")
    assert "walking" not in captured.out
    assert "the trial ended on a fault after 0.4 s, board put in safe-off: analog channel " \
        "'accel' reads nan" in captured.err
    code = main(["sim", "--duration", "2", "--no-log", "--json"])
    assert code == EXIT_FAULT
    assert json.loads(capsys.readouterr().out)["fault"] == "analog channel 'accel' reads nan"
    monkeypatch.undo()
    assert main(["sim", "--duration", "0.5", "--no-log", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["fault"] is None


@pytest.mark.parametrize(("url", "fast", "paced"), [
    ("sim://?track=level", False, "sim://?track=level&realtime=1"),
    ("sim://?track=level", True, "sim://?track=level&realtime=0"),
    ("sim://", False, "sim://?realtime=1"),
    ("sim://?realtime=0&seed=2", False, "sim://?realtime=0&seed=2"),
    ("mock://?lockstep=1", False, "mock://?lockstep=1"),
])
def test_a_run_drives_the_simulator_in_real_time_unless_told(url, fast, paced):
    from runbot_hw.cli.run import paced_board

    assert paced_board(url, fast) == paced


def test_a_simulated_run_moves_in_real_time_and_fast_in_lockstep(tmp_path):
    from runbot_hw.recording.reader import read_log

    for fast, clocked in ((False, False), (True, True)):
        folder = tmp_path / str(fast)
        argv = ["-q", "run", "--duration", "0.2", "--no-socket", "--log-dir", str(folder)]
        assert main(argv + (["--fast"] if fast else [])) == 0
        (log,) = folder.glob("*.mcap")
        assert read_log(log, set()).metadata["board"]["clocked"] is clocked


def test_fast_on_a_board_with_its_own_clock_is_refused(capsys):
    assert main(["run", "--board", "mock://", "--fast", "--duration", "0.1",
                 "--no-socket"]) == 2
    assert "--fast: only a sim:// board" in capsys.readouterr().err


def test_run_seed_reaches_the_board_and_is_refused_where_nothing_is_drawn(tmp_path, capsys):
    from runbot_hw.cli.run import seeded_board
    from runbot_hw.recording.reader import read_log

    assert seeded_board("sim://?track=1", 4) == "sim://?track=1&seed=4"
    assert seeded_board("mock://", 4) == "mock://?seed=4"
    assert main(["-q", "run", "--seed", "9", "--fast", "--duration", "0.1", "--no-socket",
                 "--log-dir", str(tmp_path)]) == 0
    (log,) = tmp_path.glob("*.mcap")
    assert read_log(log, set()).metadata["board"]["seed"] == 9
    assert main(["run", "--board", "usbdux://", "--seed", "1", "--no-socket"]) == 2
    assert "--seed: usbdux:// draws no random numbers" in capsys.readouterr().err
    assert main(["run", "--board", "sim://?seed=2", "--seed", "1", "--no-socket"]) == 2
    assert "has a seed of its own" in capsys.readouterr().err


def test_ctrl_c_while_the_command_starts_is_quiet():
    """SIGINT at any moment of the program's start (the imports', the parser's): status 130,
    never a traceback. The child runs what the ``runbot`` script runs, once the interpreter
    itself is up: a SIGINT during CPython's own initialisation (site, before any line of the
    script) is the interpreter's to report, not the program's."""
    import signal
    import subprocess
    import sys
    import time

    start = ("import sys; print('up', flush=True); from runbot_hw.launch import main; "
             "sys.argv = ['runbot', 'log', 'list', '/nonexistent-folder']; sys.exit(main())")
    for delay in (0.05, 0.15, 0.3, 0.5, 0.8):
        child = subprocess.Popen([sys.executable, "-c", start], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        assert child.stdout is not None and child.stdout.readline() == "up\n"
        time.sleep(delay)
        child.send_signal(signal.SIGINT)
        _out, err = child.communicate(timeout=60)
        # 2: done before the signal (no such folder); -SIGINT: done, the interpreter finishing
        assert child.returncode in (130, 2, -signal.SIGINT), (delay, child.returncode, err)
        assert "Traceback" not in err, (delay, err)
