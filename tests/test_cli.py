from runbot_hw.cli import EXIT_FAULT, EXIT_INPUT, main
from runbot_hw.config import PROJECT_ROOT
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import EVENT_TOPIC, TICK_TOPIC

MOCK = str(PROJECT_ROOT / "config" / "mock.yaml")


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


def test_sigterm_safe_offs_and_finishes_the_log(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", MOCK, "--board", "mock://",
         "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    time.sleep(1.5)
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    log = read_log(only_log(tmp_path))
    assert log.complete  # finish() ran: summary and footer written
    kinds = [e["kind"] for e in log.topic(EVENT_TOPIC)]
    assert "safe_off" in kinds
    stop = log.topic(EVENT_TOPIC)[-1]
    assert stop["kind"] == "stop" and stop["message"] == "signal"
    assert len(log.topic(TICK_TOPIC)) > 100


def test_mismatched_calibration_is_refused(tmp_path, capsys):
    # the default config carries the simulated robot's calibration
    code = main(["run", "--board", "mock://", "--duration", "1", "--log-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == EXIT_INPUT and "'sim' board, not 'mock://'" in err
    assert not list(tmp_path.glob("*.mcap"))
