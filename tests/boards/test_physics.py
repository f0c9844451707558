"""The simulated robot's physical parameters (firmware_io.sim.physics): robot 0 is the model
as compiled, each parameter reaches the model by name and is range-checked."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_io import BoardConfigError, open_board
from firmware_io.samples import RawCommand
from firmware_io.sim.board import UBC_ZERO_DEG
from firmware_io.sim.physics import NAMES, PARAMETERS, ROBOT0, Physics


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
    assert set(seen) | {"accel_bw_hz", "boom_load_kg"} == set(NAMES)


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
