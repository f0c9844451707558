"""Provenance: a log says what made it (version, commit, dependencies, command, host, the
files it read with their hashes, the seeds), and two runs differ only in its run id and
times."""

from __future__ import annotations

import hashlib
import time

from runbot_hw.cli import main
from runbot_hw.config.shipped_files import shipped_file
from runbot_hw.provenance import VARYING, provenance, without_varying
from runbot_hw.recording.reader import read_log


def test_a_simulated_log_carries_its_provenance(tmp_path):
    assert main(["-q", "sim", "--track", "1", "--duration", "0.5", "--seed", "5",
                 "--log-dir", str(tmp_path)]) == 0
    (log,) = tmp_path.glob("*.mcap")
    record = read_log(log, set()).metadata["provenance"]
    assert record["package"]["name"] == "runbot_hw" and record["seeds"]["seed"] == 5
    assert "--seed 5" in record["command"] and record["command"].startswith("runbot ")
    calibration = shipped_file("calibration", "sim")
    assert record["files"]["calibration"]["sha256"] == \
        hashlib.sha256(calibration.read_bytes()).hexdigest()
    assert set(record["dependencies"]) >= {"numpy", "mujoco", "mcap"}


def test_two_records_of_one_run_differ_only_in_their_times(tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text("w: 0.05\n")
    first = provenance({"config": config}, {"seed": 1}, ["runbot", "sim"])
    second = provenance({"config": config}, {"seed": 1}, ["runbot", "sim"])
    assert without_varying(first) == without_varying(second)
    assert set(first) - set(without_varying(first)) == set(VARYING)
    assert first["run_id"] != second["run_id"]
    config.write_text("w: 0.1\n")
    assert provenance({"config": config})["files"]["config"]["sha256"] != \
        first["files"]["config"]["sha256"]
    assert provenance({"gone": tmp_path / "nothing"})["files"]["gone"]["sha256"] is None


def test_a_run_keeps_its_note_and_tags(tmp_path):
    assert main(["-q", "sim", "--duration", "0.2", "--note", "new feet, first try",
                 "--tag", "surface=wood", "--tag", "slope=1.3", "--tag", "surface=cork",
                 "--log-dir", str(tmp_path)]) == 0
    (log,) = tmp_path.glob("*.mcap")
    run = read_log(log, set()).metadata["run"]
    assert {k: run[k] for k in ("note", "tags")} == {
        "note": "new feet, first try", "tags": {"slope": "1.3", "surface": "cork"}}
    assert set(run) == {"note", "tags"}


def test_bad_notes_and_tags_are_one_line(capsys):
    from hostile import run_cli

    for argv in (["--tag", "no-equals"], ["--tag", "k y=v"], ["--tag", "k=\x1b[2J"],
                 ["--note", ""], ["--note", "x" * 2001], ["--note", "bell\x07"]):
        code, err = run_cli(capsys, "sim", "--duration", "0.1", "--no-log", *argv)
        last = err.strip().splitlines()[-1]
        assert code == 2 and last.startswith("runbot sim: error: argument --"), (argv, err)
        assert "\x1b" not in err


def messages_of(log) -> list[tuple[str, int, int, bytes]]:
    from mcap.reader import make_reader

    with log.open("rb") as f:
        return [(channel.topic, message.log_time, message.publish_time, message.data)
                for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False)]


def test_two_simulated_runs_of_one_seed_are_the_same_log_but_for_their_provenance(tmp_path):
    from runbot_hw.recording.writer import SIM_EPOCH_NS

    for _ in range(2):  # the same command twice, as a person would run it
        assert main(["-q", "sim", "--track", "1", "--seed", "3", "--w", "0.05",
                     "--duration", "2", "--log-dir", str(tmp_path)]) == 0
    logs = sorted(tmp_path.glob("*.mcap"))
    assert len(logs) == 2
    first, second = (messages_of(log) for log in logs)
    assert len(first) > 1000 and first == second
    assert min(m[1] for m in first) == SIM_EPOCH_NS  # tick 0 is the stated epoch
    assert read_log(logs[0], set()).metadata["time"]["epoch_ns"] == SIM_EPOCH_NS
    one, two = (read_log(log, set()).metadata for log in logs)
    assert without_varying(one.pop("provenance")) == without_varying(two.pop("provenance"))
    assert one == two


def test_a_board_run_is_stamped_with_the_hosts_clock(tmp_path):
    before = time.time_ns()
    assert main(["-q", "run", "--board", "mock://", "--duration", "0.2", "--no-socket",
                 "--log-dir", str(tmp_path)]) == 0
    (log,) = tmp_path.glob("*.mcap")
    assert read_log(log, set()).metadata["time"]["base"] == "host"
    assert min(m[1] for m in messages_of(log)) >= before
