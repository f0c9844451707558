"""Provenance: a log says what made it (version, commit, dependencies, command, host, the
files it read with their hashes, the seeds), and two runs differ only in its times."""

from __future__ import annotations

import hashlib

from runbot_hw.cli import main
from runbot_hw.config.shipped_files import shipped_file
from runbot_hw.provenance import TIMES, provenance, without_times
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
    assert without_times(first) == without_times(second)
    assert set(first) - set(without_times(first)) == set(TIMES)
    config.write_text("w: 0.1\n")
    assert provenance({"config": config})["files"]["config"]["sha256"] != \
        first["files"]["config"]["sha256"]
    assert provenance({"gone": tmp_path / "nothing"})["files"]["gone"]["sha256"] is None
