"""runbot calibrate on the simulated robot (hidden per-robot offsets, gains and signs)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from firmware_io import open_board
from firmware_io.mock import MockBoard, MockFault
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.sim.board import SimBoard
from firmware_io.sim.hidden import HiddenRobot
from runbot_hw.cli import EXIT_FAULT, main
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.calibration import load_calibration, parse_calibration
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.experiment.trial import run_trial
from runbot_hw.offline.calibrate import CalibrationRefused, Procedure, drift

ROBOT = 3  # not the default robot: its pots, signs and levels differ from calibration/sim.yaml


def quiet(_message: str) -> None:
    pass


@pytest.fixture(scope="module")
def auto_cal():
    board = open_board(f"sim://?jig=1&robot={ROBOT}").open()
    data = Procedure(board, say=quiet).run("sim3", board.calibration_kind)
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
    measured = Procedure(board, say=quiet).run("sim", "sim")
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
        Procedure(board, say=quiet).run("m", "mock")
    assert board.commands[-1].motor_v == dict.fromkeys(JOINTS, 0.0)  # left in safe-off


def test_saturated_channel_is_refused():
    board = MockBoard(lockstep=True, signals={"rknee": lambda t: 4.094}).open()
    with pytest.raises(CalibrationRefused, match=r"rknee.*saturated"):
        Procedure(board, say=quiet).run("m", "mock")


def test_motors_never_exceed_the_calibration_voltage():
    mock = MockBoard(lockstep=True, faults=[MockFault("stuck", 0, "lhip")]).open()
    with pytest.raises(CalibrationRefused):
        Procedure(mock, say=quiet, drive_v=0.5).run("m", "mock")
    assert max(abs(v) for c in mock.commands for v in c.motor_v.values()) <= 0.5


class UnpluggedAtFirst(SimBoard):
    """The left knee's pot is unplugged until the person at the robot plugs it in."""

    plugged = False

    def _read(self):
        sample = super()._read()
        if not self.plugged:
            sample.analog["lknee"] = 0.1
        return sample


def test_interactive_procedure_with_a_refused_step_and_a_redo():
    board = UnpluggedAtFirst(jig=True, robot=ROBOT).open()
    prompts, said = [], []
    redo_once = {"motors off, joints at rest": True}

    def ask(prompt):
        prompts.append(prompt)
        if "fix it" in prompt:
            board.plugged = True  # the person plugs the pot in
            return ""
        if prompt.strip() == "Enter to accept, r to redo":
            step = next((s for s in redo_once if redo_once[s]), None)
            if step:
                redo_once[step] = False
                return "r"
        return ""

    answers = iter(["2500", "abc", "560", ""])  # the UBC step: a bad value, then retyped

    def ask_ubc(prompt):
        return next(answers) if prompt.startswith("UBC pulse") else ask(prompt)

    data = Procedure(board, say=said.append, ask=ask_ubc).run("sim3", "sim")
    assert any("refused: lknee" in line and "flat signal" in line for line in said)
    assert any("'abc' is not a number" in line for line in said)
    assert data["ubc"]["pulse_us_at_min"] == 2500.0  # the person entered it
    assert data["ubc"]["pulse_us_at_max"] == 560.0
    assert said.count("- motors off, joints at rest") == 2  # redone once on request
    assert data["motors"]["lknee"]["sign"] == HiddenRobot.draw(ROBOT).motor_sign["lknee"]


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
