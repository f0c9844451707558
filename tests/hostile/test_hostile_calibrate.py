"""Hostile suite, calibration: no terminal to answer, typed values that are not pulse widths,
keys that mean nothing, a terminal that goes away, a board lost mid-step. Each ends in one
line and the documented status, the board in safe-off, and no calibration file written or
destroyed."""

from __future__ import annotations

import contextlib
import subprocess
import sys

import pytest
from hostile import one_error_line, run_cli
from terminal import PtyProgram

from firmware_io import open_board
from firmware_io.mock import MockBoard
from firmware_io.samples import JOINTS
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.offline.calibrate import CalibrationQuit, CalibrationRefused, Procedure, Scripted

CALIBRATE = [sys.executable, "-m", "runbot_hw.cli", "calibrate"]


@pytest.mark.parametrize("extra", [[], ["--check", "ok.yaml"], ["-o", "x.yaml", "--robot", "r2"]])
def test_without_a_terminal_it_refuses_at_once_naming_the_unattended_form(tmp_path, extra):
    (tmp_path / "ok.yaml").write_bytes((SHIPPED / "calibration" / "sim.yaml").read_bytes())
    proc = subprocess.run([*CALIBRATE, "--board", "sim://?jig=1", *extra], cwd=tmp_path,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    (line,) = proc.stderr.splitlines()
    assert line.startswith("runbot: error: calibrate: standard input is not a terminal")
    assert "--auto" in line and "sim://?jig=1" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.yaml"]  # nothing written


def test_in_process_without_a_terminal(capsys, tmp_path):
    code, err = run_cli(capsys, "calibrate", "--board", "sim://?jig=1", "-o",
                        str(tmp_path / "c.yaml"))
    assert code == 2 and "--auto" in one_error_line(err) and not (tmp_path / "c.yaml").exists()


@pytest.mark.parametrize("name", ["", "  ", "a/b", "..\\x", "x\ny", "\x1b[2J", "r" * 65])
def test_robot_names_that_cannot_name_a_file_are_usage_errors(capsys, name):
    code, err = run_cli(capsys, "calibrate", "--auto", "--robot", name)
    assert code == 2 and "error: argument --robot" in err


TYPED = ["abc", "nan", "inf", "-inf", "1e400", "9" * 500, "-600", "0x258", "6 00", "399",
         "2601", "1,5e3", "\x00", "q1"]


def test_typed_pulse_widths_that_are_not_are_refused_and_the_value_kept():
    said: list[str] = []
    answers = {"ubc-min/value": [*TYPED, ""], "ubc-max/value": ["2600", ""]}
    procedure = Procedure(open_board("sim://?jig=1").open(),
                          Scripted(answers, person=True, out=said.append))
    data = procedure.run("sim", "sim")
    problems = [line for line in said if "is not a number" in line or "is outside" in line]
    assert len(problems) == len(TYPED)
    assert all(len(line) < 120 for line in problems)  # a long typed line is not echoed whole
    assert data["ubc"]["pulse_us_at_min"] == 600.0  # what was shown before, kept
    assert data["ubc"]["pulse_us_at_max"] == 2600.0


def test_ends_too_close_can_only_be_redone_or_refused():
    said: list[str] = []
    answers = {"ubc-min/value": ["1500", ""], "ubc-max/value": ["1700", "", "2300", ""],
               "ubc-max/review": ["r"]}
    procedure = Procedure(open_board("sim://?jig=1").open(),
                          Scripted(answers, person=True, out=said.append))
    data = procedure.run("sim", "sim")
    assert any("two ends are less than 500 µs apart" in line for line in said)
    assert data["ubc"]["pulse_us_at_max"] == 2300.0
    going_on = Procedure(open_board("sim://?jig=1").open(),
                         Scripted({"ubc-min/value": ["2200", ""]}, person=True))
    with pytest.raises(CalibrationRefused, match="less than 500 µs apart"):
        going_on.run("sim", "sim")  # Enter cannot go on from a step without a value


def test_a_board_lost_mid_step_ends_in_one_line_with_nothing_written(tmp_path):
    session = PtyProgram([*CALIBRATE, "--board", "mock://?lockstep=1&fault=disconnect@600"],
                         tmp_path)
    session.expect(r"Enter: start")
    with contextlib.suppress(OSError):  # the board may be gone while it waited
        session.send("\r")  # the first step measures 500 ticks
    assert session.wait() == 3
    errors = [line for line in session.screen().splitlines() if "error" in line]
    assert len(errors) == 1 and "disconnect" in errors[0]
    assert "Traceback" not in session.screen() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("keys", "status"), [("\x03", {130}), ("\x04", {1}),
                                              (None, {1, 129})])
def test_ctrl_c_ctrl_d_or_a_closed_terminal_write_nothing(tmp_path, keys, status):
    (tmp_path / "robot.yaml").write_text("robot: old\n")
    session = PtyProgram([*CALIBRATE, "--board", "sim://?jig=1"], tmp_path)
    for prompt in (r"Enter: start", r"Enter: go on"):
        session.expect(prompt)
        session.send("\r")
    session.expect(r"Step 2/10")
    session.expect(r"Enter: start")
    if keys is None:
        session.hang_up()
    else:
        session.send(b"\xff\x1bOP" + keys.encode())  # a byte that is not UTF-8, a function key
    assert session.wait() in status  # a closed terminal: SIGHUP, or the end of its input
    assert "Traceback" not in session.screen()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.yaml"]
    assert (tmp_path / "robot.yaml").read_text() == "robot: old\n"


def test_quit_leaves_the_board_in_safe_off():
    board = MockBoard(lockstep=True).open()
    with pytest.raises(CalibrationQuit, match="quit at step 'rknee'"):
        Procedure(board, Scripted({"rknee/ready": ["q"]}, person=True)).run("m", "mock")
    assert board.commands[-1].motor_v == dict.fromkeys(JOINTS, 0.0)
