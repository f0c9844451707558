"""The simulated robot's physical parameters (firmware_io.sim.physics): robot 0 is the model
as compiled, each parameter reaches the model by name and is range-checked."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from firmware_io import BoardConfigError, open_board
from firmware_io.samples import RawCommand
from firmware_io.sim.board import UBC_ZERO_DEG
from firmware_io.sim.hidden import HiddenRobot, calibration_data
from firmware_io.sim.physics import (
    HIDDEN_RANGES,
    NAMES,
    PARAMETERS,
    ROBOT0,
    Physics,
    hidden_physics,
)
from runbot_hw.config.run_config import load_config
from runbot_hw.controller.calibration import parse_calibration
from runbot_hw.experiment.trial import run_trial
from runbot_hw.recording.reader import read_log


def test_robot_0_is_the_model_as_compiled():
    """Every default of the dataclass is what runbot.xml gives, read from the compiled model."""
    m = open_board("sim://", rate_hz=250.0).open().model
    trunk, accel = m.body("trunk").id, m.site("accel").id
    seen = {
        "trunk_com_x_m": m.body_ipos[trunk][0], "trunk_com_z_m": m.body_ipos[trunk][2],
        "trunk_inertia_kgm2": m.body_inertia[trunk][1],
        "hip_gear_nm": m.actuator_gear[m.actuator("lhip").id][0],
        "hip_damping_nms": m.dof_damping[m.joint("lhip").dofadr[0]],
        "knee_gear_nm": m.actuator_gear[m.actuator("rknee").id][0],
        "knee_damping_nms": m.dof_damping[m.joint("rknee").dofadr[0]],
        "boom_mass_kg": m.dof_armature[m.joint("rootx").dofadr[0]],
        "boom_lift_mass_kg": m.dof_armature[m.joint("rootz").dofadr[0]],
        "boom_drag_nsm": m.dof_damping[m.joint("rootx").dofadr[0]],
        "pitch_damping": m.dof_damping[m.joint("pitch").dofadr[0]],
        "ubc_lever_m": -m.body_ipos[m.body("ubc_lever").id][0],
        "foot_radius_m": m.geom_size[m.geom("lfoot").id][0],
        "foot_friction": m.geom_friction[m.geom("lfoot").id][0],
        "accel_height_m": m.site_pos[accel][2],
    }
    assert {k: pytest.approx(getattr(ROBOT0, k), rel=1e-9) for k in seen} == seen
    board_side = {f"{j}_{kind}_scale" for j in ("lhip", "lknee", "rhip", "rknee")
                  for kind in ("motor", "angle")}  # the board's drive and reading, all 1
    assert set(seen) | {"accel_bw_hz", "boom_load_kg"} | board_side == set(NAMES)
    assert {getattr(ROBOT0, n) for n in board_side} == {1.0}


def test_every_parameter_has_a_unit_a_range_holding_robot_0_and_a_source():
    for p in PARAMETERS.values():
        assert p.unit and p.source and p.lo <= p.default <= p.hi and p.lo < p.hi


def test_a_physics_is_frozen_checked_and_changed_by_name():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ROBOT0.hip_gear_nm = 1.0  # type: ignore[misc]
    assert ROBOT0.changed() == {}
    moved = ROBOT0.with_values({"hip_gear_nm": 1.1})
    assert moved.changed() == {"hip_gear_nm": 1.1} and moved == Physics(hip_gear_nm=1.1)
    with pytest.raises(BoardConfigError, match=r"unknown physical parameter.*hip_mass"):
        ROBOT0.with_values({"hip_mass": 1.0}, "robot.yaml")
    with pytest.raises(BoardConfigError, match="hip_gear_nm=nan"):
        Physics(hip_gear_nm=math.nan)


def walk_accel(url: str, ticks: int = 400, **overrides: object) -> np.ndarray:
    board = open_board(url, rate_hz=250.0, **overrides).open()
    volts = []
    for _ in range(ticks):
        volts.append(board.read().analog["accel"])
        board.write(RawCommand({}, 1500.0))
    board.close()
    return np.array(volts[100:])


def test_the_accelerometers_output_filter_smooths_what_the_board_reads():
    wide = walk_accel("sim://?seed=1&noise=0&accel_bw_hz=1600")  # nearly the ideal sensor
    default = walk_accel("sim://?seed=1&noise=0")  # 5 Hz
    narrow = walk_accel("sim://?seed=1&noise=0&accel_bw_hz=2")
    assert np.std(np.diff(default)) < 0.5 * np.std(np.diff(wide))
    assert np.std(np.diff(narrow)) < 0.3 * np.std(np.diff(wide))


def test_the_physical_parameters_reach_the_model_and_are_range_checked():
    board = open_board("sim://?pitch_damping=0.01&trunk_com_x_m=0.03&trunk_com_z_m=0.02"
                       "&hip_gear_nm=0.5"
                       "&hip_damping_nms=0.1&boom_mass_kg=0.2&boom_drag_nsm=0.3&foot_friction=0.4"
                       "&trunk_inertia_kgm2=0.001&boom_lift_mass_kg=0.2&knee_gear_nm=0.4"
                       "&knee_damping_nms=0.05",
                       rate_hz=250.0).open()
    m = board.model
    for foot in ("lfoot", "rfoot"):  # the feet's friction wins over the floor's 1
        assert m.geom_friction[m.geom(foot).id][0] == 0.4
        assert m.geom_priority[m.geom(foot).id] > max(
            m.geom_priority[g] for g in range(m.ngeom) if m.geom_bodyid[g] == 0)
    for slide in ("rootx", "rootz"):
        assert m.dof_armature[m.joint(slide).dofadr[0]] == 0.2
    assert m.dof_damping[m.joint("rootx").dofadr[0]] == 0.3
    assert m.dof_damping[m.joint("pitch").dofadr[0]] == 0.01
    assert list(m.body_ipos[m.body("trunk").id]) == [0.03, 0.0, 0.02]
    assert m.body_inertia[m.body("trunk").id][1] == 0.001
    default = open_board("sim://", rate_hz=250.0).open().model
    trunk = m.body("trunk").id  # the solver's scales follow the edited masses (mj_setConst)
    assert m.body_invweight0[trunk][1] < default.body_invweight0[trunk][1]
    for hip in ("lhip", "rhip"):
        assert m.actuator_gear[m.actuator(hip).id][0] == 0.5
        assert m.dof_damping[m.joint(hip).dofadr[0]] == 0.1
    for knee in ("lknee", "rknee"):
        assert m.actuator_gear[m.actuator(knee).id][0] == 0.4
        assert m.dof_damping[m.joint(knee).dofadr[0]] == 0.05
    assert board.describe()["pitch_damping"] == 0.01
    board.close()

    def balance_at_the_zero(url):
        """The forward position of trunk and UBC's common centre of mass, UBC at its zero."""
        m = open_board(url, rate_hz=250.0).open().model
        trunk, ubc = m.body("trunk").id, m.body("ubc_lever").id
        zero = math.radians(UBC_ZERO_DEG)
        lever = -m.body_ipos[ubc][0]
        x_ubc = m.body_pos[ubc][0] - lever * math.cos(zero)  # the lever's angle from the back
        return (m.body_mass[trunk] * m.body_ipos[trunk][0] + m.body_mass[ubc] * x_ubc) \
            / (m.body_mass[trunk] + m.body_mass[ubc]), lever

    default, lever = balance_at_the_zero("sim://")
    long, long_lever = balance_at_the_zero("sim://?ubc_lever_m=0.06")
    assert (lever, long_lever) == (0.032, 0.06)
    assert long == pytest.approx(default, abs=1e-12)
    for url, name in (("sim://?accel_bw_hz=0", "accel_bw_hz"),
                      ("sim://?pitch_damping=-1", "pitch_damping"),
                      ("sim://?trunk_com_x_m=0.2", "trunk_com_x_m"),
                      ("sim://?trunk_com_z_m=0.5", "trunk_com_z_m"),
                      ("sim://?hip_gear_nm=5", "hip_gear_nm"),
                      ("sim://?boom_mass_kg=-0.1", "boom_mass_kg"),
                      ("sim://?boom_drag_nsm=nan", "boom_drag_nsm"),
                      ("sim://?ubc_lever_m=0.5", "ubc_lever_m"),
                      ("sim://?foot_radius_m=0.2", "foot_radius_m"),
                      ("sim://?boom_load_kg=-0.1", "boom_load_kg"),
                      ("sim://?accel_height_m=0.5", "accel_height_m"),
                      ("sim://?foot_friction=0", "foot_friction"),
                      ("sim://?trunk_inertia_kgm2=1", "trunk_inertia_kgm2"),
                      ("sim://?knee_gear_nm=9", "knee_gear_nm")):
        with pytest.raises(BoardConfigError, match=name):
            open_board(url)


def test_a_joints_motor_and_angle_scales_reach_what_the_board_drives_and_reads():
    """``<joint>_motor_scale`` multiplies that motor's drive (on top of the robot's own
    spread); ``<joint>_angle_scale`` is the joint's true travel per degree its pot reads."""
    calibration = parse_calibration(calibration_data(HiddenRobot.draw(0)), "robot.yaml")
    command = RawCommand(motor_v=dict.fromkeys(("lhip", "lknee", "rhip", "rknee"), 0.5),
                         ubc_pulse_us=1500.0)
    deviations = {}
    for url in ("sim://?noise=0", "sim://?noise=0&lhip_motor_scale=0.5&rknee_angle_scale=1.2"):
        board = open_board(url, rate_hz=250.0).open()
        mid = {"lhip": 90.0, "lknee": 135.0, "rhip": 90.0, "rknee": 135.0}
        read = calibration.to_sensors(board.read()).angles_deg
        true = board.truth()["joints_deg"]
        deviations[url] = [(true[j] - mid[j]) / (a - mid[j]) for j, a in zip(mid, read)]
        board.write(command)
        m, d = board.model, board.data
        deviations[url] += [abs(d.ctrl[m.actuator(j).id]) for j in ("lhip", "rhip")]
        board.close()
    plain, scaled = deviations.values()
    assert plain[:4] == pytest.approx([1.0] * 4, abs=0.02)
    assert scaled[:3] == pytest.approx(plain[:3], abs=0.02)
    assert scaled[3] == pytest.approx(1.2, abs=0.02)
    assert scaled[4] == pytest.approx(plain[4] / 2) and scaled[5] == pytest.approx(plain[5])
    with pytest.raises(BoardConfigError, match="lknee_angle_scale"):
        open_board("sim://?lknee_angle_scale=2")


def test_a_hidden_robot_draws_its_own_physics_within_the_documented_ranges():
    assert hidden_physics(0) is ROBOT0
    draws = [hidden_physics(n) for n in (1, 2, 7)]
    for p in draws:
        assert set(p.changed()) == set(HIDDEN_RANGES)
        for name, (lo, hi) in HIDDEN_RANGES.items():
            assert lo <= getattr(p, name) <= hi
            assert PARAMETERS[name].lo <= lo < hi <= PARAMETERS[name].hi
    assert len({p.hip_gear_nm for p in draws}) == 3  # robots differ from each other
    board = open_board("sim://?robot=2", rate_hz=250.0).open()
    assert board.physics == draws[1] == hidden_physics(2)  # the same robot every time
    assert board.model.actuator_gear[board.model.actuator("lhip").id][0] == draws[1].hip_gear_nm
    assert board.hidden == HiddenRobot.draw(2)
    board.close()


def test_a_hidden_robots_physics_are_in_no_description_and_no_log(tmp_path):
    board = open_board("sim://?robot=3&hip_damping_nms=0.12")
    described = board.describe()
    assert described["hip_damping_nms"] == 0.12  # an option given is shown
    assert not set(described) & (set(NAMES) - {"hip_damping_nms"})
    config = load_config(None).replace(log_dir=tmp_path)
    result = run_trial(config, duration_s=0.05, board_options={"robot": 3})
    assert result.log is not None
    metadata = json.dumps(read_log(result.log).metadata)
    assert '"robot": 3' in metadata
    for name, value in hidden_physics(3).changed().items():
        assert name not in metadata and repr(value)[:8] not in metadata


def test_a_physics_file_reaches_the_model_and_keeps_the_robots_electronics(tmp_path):
    path = tmp_path / "robot-physics.yaml"
    path.write_text("# fitted\nhip_gear_nm: 1.1\nfoot_friction: 0.8\nboom_drag_nsm: 0\n")
    board = open_board(f"sim://?robot=3&physics={path}", rate_hz=250.0).open()
    assert board.physics == ROBOT0.with_values({"hip_gear_nm": 1.1, "foot_friction": 0.8})
    assert board.hidden == HiddenRobot.draw(3)
    m = board.model
    assert m.actuator_gear[m.actuator("rhip").id][0] == 1.1
    assert m.geom_friction[m.geom("lfoot").id][0] == 0.8
    described = board.describe()
    assert described["physics"] == str(path) and described["hip_gear_nm"] == 1.1
    board.close()
    assert open_board("sim://?robot=3&physics=robot0").physics == ROBOT0
    assert open_board(f"sim://?physics={path}&hip_gear_nm=1.2").physics == ROBOT0.with_values(
        {"hip_gear_nm": 1.2, "foot_friction": 0.8})  # an option wins over the file


@pytest.mark.parametrize("robot", [0, 4, 9])
def test_a_calibration_wires_the_simulator_it_describes(robot):
    """HiddenRobot.from_calibration is calibration_data's inverse, and a board wired by it
    reads, through that calibration, the true angles."""
    truth = HiddenRobot.draw(robot)
    data = calibration_data(truth)
    wired = HiddenRobot.from_calibration(data)
    again = calibration_data(wired)
    _close(again, data)
    for j in ("lhip", "rknee"):
        assert wired.pot_v(j, 120.0) == pytest.approx(truth.pot_v(j, 120.0), abs=1e-5)
    assert wired.ubc_target_deg(1500.0) == pytest.approx(truth.ubc_target_deg(1500.0))
    calibration = parse_calibration(data, "robot.yaml")
    board = open_board("sim://?noise=0", rate_hz=250.0, hidden=wired).open()
    angles = calibration.to_sensors(board.read()).angles_deg
    true = board.truth()["joints_deg"]
    assert angles == pytest.approx([true[j] for j in ("lhip", "lknee", "rhip", "rknee")],
                                   abs=0.1)  # the converter's 2 mV steps
    board.close()


def test_a_calibration_with_switches_that_close_high_is_wired_so():
    data = calibration_data(HiddenRobot.draw(0), "lab", v_as_per_ms2=0.05)
    data["feet"]["rfoot"] = {"threshold_v": 2.0, "contact_below": False}
    wired = HiddenRobot.from_calibration(data, v_as_per_ms2=0.05)
    assert wired.foot_contact_v[1] > 2.0 > wired.foot_open_v[1]
    assert wired.foot_contact_v[0] < data["feet"]["lfoot"]["threshold_v"] < wired.foot_open_v[0]
    _close(calibration_data(wired, "lab", v_as_per_ms2=0.05), data)


def _close(a, b, path="calibration"):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, float):
        assert a == pytest.approx(b, abs=1e-5), path
    else:
        assert a == b, path
    return True
