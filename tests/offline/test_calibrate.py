"""runbot calibrate on the simulated robot (hidden per-robot offsets, gains and signs)."""

from __future__ import annotations

import math
import re
import sys
from dataclasses import replace

import pytest
from project import PROJECT_ROOT
from terminal import PtyProgram

from firmware_io import open_board
from firmware_io.mock import MockBoard, MockFault
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.sim.board import SimBoard
from firmware_io.sim.hidden import HiddenRobot, calibration_data
from runbot_hw.cli import EXIT_FAULT, main
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.calibration import load_calibration, parse_calibration
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.experiment.trial import run_trial
from runbot_hw.offline.calibrate import (
    CalibrationQuit,
    CalibrationRefused,
    Procedure,
    Scripted,
    drift,
    unpushed,
)

ROBOT = 3  # not the default robot: its pots, signs and levels differ from calibration/sim.yaml


@pytest.fixture(scope="module")
def auto_cal():
    board = open_board(f"sim://?jig=1&robot={ROBOT}").open()
    data = Procedure(board).run("sim3", board.calibration_kind)
    return data, board


def test_joint_angles_within_one_degree_over_the_range(auto_cal):
    data, board = auto_cal
    cal = parse_calibration(data, "auto")
    worst = 0.0
    for volts in (-0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6):  # sweep every joint across its range
        for _ in range(150):
            sample = board.read()
            board.write(RawCommand({j: volts * data["motors"][j]["sign"] for j in JOINTS},
                                   board.ubc_zero_pulse_us))
        truth = board.truth()["joints_deg"]
        angles = cal.to_sensors(sample).angles_deg
        worst = max(worst, *(abs(a - truth[j]) for a, j in zip(angles, JOINTS)))
    assert worst < 1.0


def test_each_stop_is_read_with_no_push_on_it(auto_cal):
    """A joint pushed into its stop goes a little past it; the stops read again at half the
    push give the range the joint really has (within 0.3 %, where the pushed readings alone
    read a hip's about 0.6 % short). A joint that leaves its stop at half the push keeps the
    pushed reading."""
    from firmware_io.sim.hidden import calibration_data

    data, _ = auto_cal
    exact = calibration_data(HiddenRobot.draw(ROBOT))["joints"]
    for joint in JOINTS:
        assert data["joints"][joint]["gain_deg_per_v"] == pytest.approx(
            exact[joint]["gain_deg_per_v"], rel=0.003)
    stop, taken = unpushed(1.031, 1.028, -0.5)  # half the push: 3 mV back towards the other
    assert taken and stop == pytest.approx(1.025)
    assert unpushed(1.031, 1.031, -0.5) == (1.031, True)  # a stop that does not give
    assert unpushed(1.031, 1.0, -0.5) == (1.031, False)  # left its stop at half the push
    assert unpushed(1.031, 1.04, -0.5) == (1.031, False)  # further past it: not resting
    assert unpushed(1.031, 1.032, -0.5)[1]  # a converter step further: noise, taken
    assert unpushed(-0.5, -0.497, 1.031) == (pytest.approx(-0.494), True)  # mirrored


def test_accelerometer_scale_from_tilts(auto_cal):
    from firmware_io.sim.hidden import calibration_data

    data, _ = auto_cal
    exact = calibration_data(HiddenRobot.draw(ROBOT))["accel"]
    assert data["accel"]["scale"] == pytest.approx(exact["scale"], rel=0.02)
    assert data["accel"]["zero_v"] == pytest.approx(exact["zero_v"], abs=0.01)


def test_motor_signs_are_the_hidden_robots(auto_cal):
    data, _ = auto_cal
    hidden = HiddenRobot.draw(ROBOT)
    assert {j: data["motors"][j]["sign"] for j in JOINTS} == hidden.motor_sign


def test_contacts_of_a_walk_are_classified_and_the_robot_walks(auto_cal, tmp_path):
    data, _ = auto_cal
    cal = parse_calibration(data, "auto")
    config = replace(load_config(), w=0.0)
    pipeline = replace(build_pipeline(config), calibration=cal)
    board = SimBoard(track="level", seed=2, robot=ROBOT).open()
    from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer

    mismatches = []

    def compare(tick, record):
        truth = board.truth()["contact"]
        # the sample was read before this tick's physics step; compare with the previous truth
        if tick and record.frame.contact != compare.prev:
            mismatches.append(tick)
        compare.prev = (truth["left"], truth["right"])

    compare.prev = None
    ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=2000, on_tick=compare).run()
    assert not board.fallen
    assert mismatches == []
    walked = board.outcome().distance_m
    exact = run_trial(config, track="level", seed=2, duration_s=8.0, log=False,
                      board_options={"robot": ROBOT},
                      pipeline=replace(pipeline, calibration=parse_calibration(
                          __import__("firmware_io.sim.hidden", fromlist=["x"]).calibration_data(
                              HiddenRobot.draw(ROBOT)), "exact")))
    assert not exact.outcome.fell
    assert walked == pytest.approx(exact.outcome.distance_m, rel=0.15)


def test_the_default_file_matches_robot_zero_and_a_reversed_pot_is_reported():
    board = open_board("sim://?jig=1&robot=0").open()
    measured = Procedure(board).run("sim", "sim")
    shipped = load_calibration(SHIPPED / "calibration" / "sim.yaml")
    assert drift(measured, shipped) == []
    joints = list(shipped.joints)
    joints[2] = replace(joints[2], gain_deg_per_v=-joints[2].gain_deg_per_v)
    problems = drift(measured, replace(shipped, joints=tuple(joints)))
    assert len(problems) == 1 and "rhip: the pot reads reversed" in problems[0]
    joints = list(shipped.joints)
    joints[1] = replace(joints[1], offset_deg=joints[1].offset_deg + 5.0)
    problems = drift(measured, replace(shipped, joints=tuple(joints)))
    assert len(problems) == 2  # both stops are 5° off
    assert all(p.startswith("lknee: at the") and "+5.0°" in p and "drifted" in p
               for p in problems)


def test_flat_signal_is_refused_with_what_to_check():
    board = MockBoard(lockstep=True, faults=[MockFault("stuck", 0, "lknee")]).open()
    with pytest.raises(CalibrationRefused, match=r"lknee.*flat signal.*pot connected"):
        Procedure(board, Scripted(person=True)).run("m", "mock")  # Enter: cannot go on
    assert board.commands[-1].motor_v == dict.fromkeys(JOINTS, 0.0)  # left in safe-off


def test_saturated_channel_is_refused():
    board = MockBoard(lockstep=True, signals={"rknee": lambda t: 4.094}).open()
    with pytest.raises(CalibrationRefused, match=r"rknee.*saturated"):
        Procedure(board, Scripted(person=True)).run("m", "mock")


def test_motors_never_exceed_the_calibration_voltage():
    mock = MockBoard(lockstep=True, faults=[MockFault("stuck", 0, "lhip")]).open()
    with pytest.raises(CalibrationRefused):
        Procedure(mock, Scripted(person=True), drive_v=0.5).run("m", "mock")
    assert max(abs(v) for c in mock.commands for v in c.motor_v.values()) <= 0.5


def test_unattended_without_a_jig_is_refused_before_anything_moves():
    mock = MockBoard(lockstep=True).open()
    with pytest.raises(CalibrationRefused, match=r"unattended.*no jig.*from a terminal"):
        Procedure(mock).run("m", "mock")
    assert not mock.commands


def test_cli_writes_the_file_keeps_a_backup_and_checks(tmp_path, capsys):
    out = tmp_path / "sim3.yaml"
    url = f"sim://?jig=1&robot={ROBOT}"
    assert main(["calibrate", "--auto", "--board", url, "--robot", "sim3",
                 "--out", str(out)]) == 0
    assert load_calibration(out).robot == "sim3"
    assert main(["calibrate", "--auto", "--board", url, "--out", str(out)]) == 0
    assert out.with_suffix(".yaml.bak").exists()
    assert main(["calibrate", "--auto", "--board", url, "--check", str(out)]) == 0
    code = main(["calibrate", "--auto", "--board", url,
                 "--check", str(SHIPPED / "calibration" / "sim.yaml")])
    assert code == EXIT_FAULT and "drift:" in capsys.readouterr().out


def test_calibration_arithmetic_by_hand():
    from runbot_hw.offline.calibrate import accel_map, foot_switch, joint_map, tilt_sensitivity

    # knee: stops read 1.0 V and 3.0 V; at rest (straight, ~180°) it read 2.9 V
    cal, a_is_upper = joint_map("lknee", 3.0, 1.0, 2.9, 180.0)
    assert a_is_upper and cal["gain_deg_per_v"] == 45.0 and cal["offset_deg"] == 45.0
    # the same with the pot mounted the other way round
    cal, a_is_upper = joint_map("lknee", 3.0, 1.0, 1.1, 180.0)
    assert not a_is_upper and cal["gain_deg_per_v"] == -45.0 and cal["offset_deg"] == 225.0
    with pytest.raises(CalibrationRefused, match="flat signal"):
        joint_map("lhip", 2.0, 2.1, 2.0, 126.0)
    assert foot_switch("lfoot", 3.3, 0.1) == {"threshold_v": 1.7, "contact_below": True}
    with pytest.raises(CalibrationRefused, match="no change"):
        foot_switch("rfoot", 1.0, 1.2)
    # 0.0306 V/(m/s²) seen as ±g·sin 20° around 1.65 V
    g = 9.80665 * math.sin(math.radians(20.0))
    s = tilt_sensitivity(1.65 + 0.0306 * g, 1.65 - 0.0306 * g, 20.0)
    assert s == pytest.approx(0.0306)
    m = accel_map(1.65, 0.0306, 0.2, 0.5)
    assert (1.65 - m["zero_v"]) * m["scale"] == pytest.approx(0.5)
    assert 0.0306 * m["scale"] == pytest.approx(0.2)


# -- the guided steps ----------------------------------------------------------------------------

def steps_asked(responder: Scripted, kind: str = "ready") -> list[str]:
    return [q.step for q, _live in responder.asked if q.kind == kind]


def summary_of(said: list[str]) -> list[str]:
    """The summary's table lines, after its heading."""
    (start,) = [i for i, line in enumerate(said) if line.startswith("Summary (expected: ")]
    return said[start + 1:]


def marked(said: list[str]) -> list[str]:
    """The names of the values the summary marks implausible."""
    return [line[4:].split("  ")[0] for line in summary_of(said) if line.startswith("  ! ")]


def test_guided_steps_with_a_redo_typed_values_and_the_summary_confirmed():
    board = open_board(f"sim://?jig=1&robot={ROBOT}").open()
    said: list[str] = []
    responder = Scripted({"lhip/review": ["r"], "ubc-min/value": ["2500", "abc", "560", ""]},
                         person=True, out=said.append)
    procedure = Procedure(board, responder)
    data = procedure.run("sim3", "sim")
    assert steps_asked(responder) == ["rest", "lknee", "rknee", "lhip", "lhip", "rhip",
                                      "lifted", "standing", "tilt"]
    assert said.count("- Left hip: both stops") == 2  # announced again for the redo
    # while waiting before each step the responder saw the live reading of its channels
    lives = [(q.step, live) for q, live in responder.asked if q.kind == "ready"]
    assert lives[0][1].startswith("lhip ") and "rknee" in lives[0][1]
    (_, first), (_, redo) = [(step, live) for step, live in lives if step == "lhip"]
    assert first.startswith("lhip ") and "°" not in first
    assert re.fullmatch(r"lhip [-+]\d\.\d{3} V = \d+\.\d°", redo)  # calibrated the first time
    assert dict(lives)["standing"].startswith("lfoot ") and "rfoot" in dict(lives)["standing"]
    assert any("'abc' is not a number" in line for line in said)
    assert data["ubc"]["pulse_us_at_min"] == 560.0 and data["ubc"]["pulse_us_at_max"] == 2400.0
    assert {j: data["motors"][j]["sign"] for j in JOINTS} == HiddenRobot.draw(ROBOT).motor_sign
    assert "Summary (expected: the robot facts and the shipped calibration 'sim')" in said
    summary = summary_of(said)
    assert summary[0].split() == ["value", "measured", "expected"]
    assert len(summary) == 1 + 18 + 1 and summary[-1] == "  0 warnings"
    procedure.confirm("sim3.yaml")  # the default answer, y
    assert steps_asked(responder, "save") == ["summary"]


def test_the_summary_answered_no_or_quit_writes_nothing():
    for answer in ("q", "n"):
        board = open_board("sim://?jig=1").open()
        procedure = Procedure(board, Scripted({"summary/save": [answer]}, person=True))
        procedure.run("sim", "sim")
        with pytest.raises(CalibrationQuit):
            procedure.confirm("x.yaml")


def test_quitting_at_a_step_stops_there_with_the_board_in_safe_off():
    board = MockBoard(lockstep=True).open()
    responder = Scripted({"lknee/review": ["q"]}, person=True)
    with pytest.raises(CalibrationQuit, match="step 'lknee'"):
        Procedure(board, responder).run("m", "mock")
    assert steps_asked(responder) == ["rest", "lknee"]
    assert board.commands[-1].motor_v == dict.fromkeys(JOINTS, 0.0)


class StuckPot(SimBoard):
    """The left knee's pot is stuck at what it read first until the person frees it."""

    stuck: float | None = None
    freed = False

    def read(self):
        sample = super().read()
        if self.freed:
            return sample
        if self.stuck is None:
            self.stuck = sample.analog["lknee"]
        return replace(sample, analog={**sample.analog, "lknee": self.stuck})


def test_a_pot_that_does_not_move_is_flagged_and_its_step_redone():
    board = StuckPot(jig=True, robot=ROBOT).open()
    said: list[str] = []

    def person(question):
        if question.step == "lknee" and question.kind == "review" and not board.freed:
            board.freed = True  # reads the warning, frees the pot, redoes the step
            return "r"
        return None

    responder = Scripted(person, person=True, out=said.append)
    data = Procedure(board, responder).run("sim3", "sim")
    warnings = [line for line in said if line.startswith("  ! ")]
    assert len(warnings) == 1
    assert "lknee: the pot moved only" in warnings[0] and "flat signal" in warnings[0]
    reviews = [q.keys for q, _ in responder.asked if q.step == "lknee" and q.kind == "review"]
    assert reviews == [("r", "q"), ("", "r", "q")]  # no going on from a step without a value
    exact = parse_calibration(calibration_data(HiddenRobot.draw(ROBOT)), "exact")
    assert data["joints"]["lknee"]["gain_deg_per_v"] == pytest.approx(
        exact.joints[1].gain_deg_per_v, rel=0.02)
    with pytest.raises(CalibrationRefused, match=r"lknee.*flat signal"):  # nobody to free it
        Procedure(StuckPot(jig=True, robot=ROBOT).open()).run("sim3", "sim")


class Rewired(SimBoard):
    """A robot built unlike the model: motor leads swapped on some joints, or a pot that
    moves ``pot_scale`` times as far between the stops."""

    def __init__(self, *, swapped=(), pot_scale=None, **options):
        super().__init__(**options)
        self.swapped, self.pot_scale = swapped, pot_scale or {}

    def write(self, command):
        volts = {j: -v if j in self.swapped else v for j, v in command.motor_v.items()}
        super().write(RawCommand(volts, command.ubc_pulse_us))

    def read(self):
        sample = super().read()
        scaled = {j: sample.analog[j] * k for j, k in self.pot_scale.items()}
        return replace(sample, analog={**sample.analog, **scaled})


@pytest.mark.parametrize(("board", "row", "warning"), [
    (dict(swapped=("lknee",)), "lknee motor",
     "lknee: reversed direction: a positive voltage drives the left knee toward the bent stop "
     "(90°), on the shipped calibration 'sim' toward the straight stop (180°)"),
    (dict(pot_scale={"rhip": 0.6}), "rhip gain", "rhip: the pot moves 0.87 V between its stops, "
     "far from the 1.46 V on the shipped calibration 'sim'"),
])
def test_a_robot_unlike_the_model_is_warned_about_and_needs_a_person_to_accept(
        board, row, warning):
    said: list[str] = []
    procedure = Procedure(Rewired(jig=True, **board).open(), Scripted(person=True,
                                                                      out=said.append))
    data = procedure.run("odd", "sim")
    assert marked(said) == [row]
    assert sum(line.startswith(f"  ! {warning}") for line in said) == 1  # at the step
    procedure.confirm("odd.yaml")  # the person accepts it
    if "swapped" in board:
        assert data["motors"]["lknee"]["sign"] == -HiddenRobot.draw(0).motor_sign["lknee"]
    unattended = Procedure(Rewired(jig=True, **board).open())
    unattended.run("odd", "sim")
    with pytest.raises(CalibrationRefused, match=r"1 implausible value.*odd.yaml was not written"):
        unattended.confirm("odd.yaml")


# -- at a terminal ---------------------------------------------------------------------------------

def calibrate_in_a_pty(folder, *args) -> PtyProgram:
    return PtyProgram([sys.executable, "-m", "runbot_hw.cli", "calibrate", *args], folder)


def through_the_joints(session: PtyProgram, redo: str | None = None) -> None:
    """Enter at the first eight steps' questions (rest to tilt), ``r`` once at ``redo``."""
    step = 1
    while step <= 8:
        title = session.expect(rf"Step {step}/10: ([^\r\n]*)").group(1)
        session.expect(r"Enter: start")
        session.send("\r")
        session.expect(r"Enter: go on   r: redo the step   q: quit")
        if title == redo:
            session.send("r")
            redo = None
            continue
        session.send("\r")
        step += 1


def test_at_a_terminal_the_steps_are_answered_by_keys_and_the_file_written(tmp_path):
    out = tmp_path / "sim0.yaml"
    out.write_text("robot: the previous one\n")
    session = calibrate_in_a_pty(tmp_path, "--board", "sim://?jig=1", "-o", out.name,
                                 "--robot", "sim0")
    through_the_joints(session, redo="Right knee: both stops")
    session.expect(r"Step 9/10: UBC at its 19° end")
    session.expect(r"\(Enter keeps 600\)")
    session.send("1o\x7f000\r")  # a typo taken back with Backspace
    session.expect(r"\(Enter keeps 1000\)")
    session.send("\r")
    session.expect(r"! UBC: 1000 µs at its 19° end, far from the servo's nominal 600 µs")
    session.expect(r"Enter: go on")
    session.send("r")
    session.expect(r"Step 9/10: UBC at its 19° end")
    session.expect(r"\(Enter keeps 1000\)")
    session.send("605\r")
    session.expect(r"\(Enter keeps 605\)")
    session.send("\r")
    session.expect(r"Enter: go on")
    session.send("\r")
    session.expect(r"Step 10/10")
    session.expect(r"\(Enter keeps 2400\)")
    session.send("\r")
    session.expect(r"Enter: go on")
    session.send("\r")
    session.expect(r"y: write sim0.yaml   q: quit without writing")
    assert out.read_text() == "robot: the previous one\n"  # nothing written before the yes
    session.send("y")
    assert session.wait() == 0
    screen = session.screen()
    assert screen.count("Step 3/10: Right knee: both stops") == 2
    assert "\r\x1b[K" in session.raw  # the live reading was redrawn in place
    assert re.search(r"\n  rknee [-+]\d\.\d{3} V = \d+\.\d°   \[r\]\n", screen)
    assert "  0 warnings" in screen and "calibration: sim0.yaml (previous kept as" in screen
    assert out.with_suffix(".yaml.bak").read_text() == "robot: the previous one\n"
    cal = load_calibration(out)
    assert cal.robot == "sim0" and cal.ubc.pulse_us_at_min == 605.0
    shipped = load_calibration(SHIPPED / "calibration" / "sim.yaml")  # robot 0's, exact
    for got, exact in zip(cal.joints, shipped.joints):
        assert got.gain_deg_per_v == pytest.approx(exact.gain_deg_per_v, rel=0.02)
    assert [m.sign for m in cal.motors] == [m.sign for m in shipped.motors]


def test_at_a_terminal_quitting_writes_nothing(tmp_path):
    out = tmp_path / "robot.yaml"
    out.write_text("robot: the previous one\n")
    session = calibrate_in_a_pty(tmp_path, "--board", "sim://?jig=1")
    through_the_joints(session)
    for _ in range(2):
        session.expect(r"\(Enter keeps \d+\)")
        session.send("\r")
        session.expect(r"Enter: go on")
        session.send("\r")
    session.expect(r"q: quit without writing")
    session.send("q")
    assert session.wait() == EXIT_FAULT
    assert ("calibration quit at step 'summary': nothing written, robot.yaml unchanged"
            in session.screen())
    assert out.read_text() == "robot: the previous one\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.yaml"]
    session = calibrate_in_a_pty(tmp_path, "--board", "sim://?jig=1")
    session.expect(r"Step 1/10")
    session.expect(r"Enter: start")
    session.send("x\x1b[Aq")  # a stray key and an arrow are ignored, q quits
    assert session.wait() == EXIT_FAULT
    assert "calibration quit at step 'rest'" in session.screen()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.yaml"]


def test_the_procedure_documented_is_the_one_that_runs():
    doc = (PROJECT_ROOT / "docs" / "calibration.md").read_text()
    said: list[str] = []
    Procedure(open_board("sim://?jig=1").open(), Scripted(person=True, out=said.append)).run(
        "sim", "sim")
    titles = [line[2:] for line in said if line.startswith("- ")]
    assert len(titles) == 10
    for number, title in enumerate(titles, 1):
        assert f"Step {number}/10: {title}\n" in doc


def test_check_takes_a_shipped_calibration_by_its_bare_name(tmp_path, capsys):
    """The simulated robot 0 is what the shipped `sim` calibration describes: no drift."""
    assert main(["calibrate", "--board", "sim://?jig=1", "--auto", "--check", "sim"]) == 0
    assert "shipped/calibration/sim.yaml: matches the robot" in capsys.readouterr().out
    assert main(["calibrate", "--board", "sim://?jig=1", "--auto", "--check", "sim",
                 "-o", str(tmp_path / "unused.yaml")]) == 2  # --check writes nothing
    assert not (tmp_path / "unused.yaml").exists()
