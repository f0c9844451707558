"""The simulated RunBot: scenes, model numbers, determinism and short closed-loop walks."""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import yaml

from firmware_io import open_board
from firmware_io.errors import BoardConfigError
from firmware_io.sim.hidden import HiddenRobot, calibration_data
from firmware_io.sim.tracks import (
    HERE,
    LANDING_M,
    TRACK_NAMES,
    lay_ground,
    scene_mjcf,
    scene_path,
    track,
)
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.calibration import MotorCal, load_calibration
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.experiment.trial import run_trial
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import TICK_TOPIC, TRUTH_TOPIC

CONFIG = load_config()


@pytest.fixture(scope="module")
def sim_pipeline():
    return build_pipeline(CONFIG)


@pytest.mark.parametrize("name", TRACK_NAMES)
def test_scene_compiles_and_steps_without_warnings(name):
    model = mujoco.MjModel.from_xml_path(str(scene_path(name)))
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=1000)
    assert all(w.number == 0 for w in data.warning), [
        (mujoco.mjtWarning(i).name, w.number) for i, w in enumerate(data.warning) if w.number
    ]
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("name", TRACK_NAMES)
def test_committed_scenes_are_the_generated_ones(name):
    assert scene_path(name).read_text() == scene_mjcf(track(name))


def _readme_table() -> dict[str, float]:
    """Rows `| key | value | ...` of the model README's numbers table."""
    rows = {}
    for line in (HERE / "README.md").read_text().splitlines():
        m = re.match(r"\|\s*`([a-z_.]+)`\s*\|\s*([-0-9.e]+)\s*\|", line)
        if m:
            rows[m.group(1)] = float(m.group(2))
    return rows


def test_model_numbers_match_the_readme():
    rows = _readme_table()
    model = mujoco.MjModel.from_xml_path(str(scene_path("level")))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mass = {b: model.body(b).mass[0] for b in
            ("trunk", "ubc_lever", "lthigh", "lshank", "rthigh", "rshank")}
    total = sum(mass.values())
    assert len(rows) >= 15
    got = {
        "trunk.mass_kg": mass["trunk"],
        "ubc.mass_kg": mass["ubc_lever"],
        "thigh.mass_kg": mass["lthigh"],
        "shank.mass_kg": mass["lshank"],
        "total.mass_kg": total,
        "trunk.share": (mass["trunk"] + mass["ubc_lever"]) / total,
        "thigh.length_m": -model.body("lshank").pos[2],
        "shank.length_m": -model.geom("lfoot").pos[2] + model.geom("lfoot").size[0],
        "foot.radius_m": model.geom("lfoot").size[0],
        "hip.height_m": model.body("trunk").pos[2],
        "hip.range_deg": math.degrees(model.joint("lhip").range[1]),
        "knee.min_deg": 180 + math.degrees(model.joint("lknee").range[0]),
        "knee.max_deg": 180 + math.degrees(model.joint("lknee").range[1]),
        "ubc.min_deg": math.degrees(model.joint("ubc").range[0]),
        "ubc.max_deg": math.degrees(model.joint("ubc").range[1]),
        "ubc.lever_m": -model.body_ipos[model.body("ubc_lever").id][0],
        "hip.gear_nm": model.actuator("lhip").gear[0],
        "knee.gear_nm": model.actuator("lknee").gear[0],
        "hip.damping_nms": model.dof_damping[model.joint("lhip").dofadr[0]],
        "knee.damping_nms": model.dof_damping[model.joint("lknee").dofadr[0]],
        "boom.mass_kg": model.dof_armature[model.joint("rootx").dofadr[0]],
        "timestep_s": model.opt.timestep,
    }
    for key, value in got.items():
        assert key in rows, f"README lacks {key}"
        assert value == pytest.approx(rows[key], rel=0.01, abs=0.002), key


def test_shipped_calibration_is_robot_zero():
    shipped = yaml.safe_load((SHIPPED / "calibration" / "sim.yaml").read_text())
    exact = calibration_data(HiddenRobot.draw(0))
    for key in ("joints", "feet", "accel", "motors", "ubc"):
        assert shipped[key] == exact[key], key


def test_sections_follow_table1_geometry():
    t = track("1")
    assert t.end_m == pytest.approx(5.08)
    assert [t.section_at(s) for s in (0.0, 2.2, 2.95, 3.3, 3.7, 4.1, 4.4, 4.8, 5.0, 5.1)] == \
        ["I", "II", "A", "B", "C", "D", "E", "F", "F", "G"]
    ground = lay_ground(t)
    rad = math.radians
    x_iv = 2.14 + 0.8 * math.cos(rad(0.6)) + 0.8 * math.cos(rad(1.9))  # start of part IV
    assert ground.height(5.0) == pytest.approx(
        0.8 * math.sin(rad(0.6)) + 0.8 * math.sin(rad(1.9)) + (5.0 - x_iv) * math.tan(rad(3.7)),
        abs=1e-6,
    )
    assert ground.position(x_iv) == pytest.approx(3.74, abs=1e-6)
    assert ground.x[-1] > t.end_m + LANDING_M + 90  # past the end the floor goes on, level
    assert ground.height(ground.x[-1] - 1) == pytest.approx(ground.height(t.end_m + 3))


def test_a_rough_floor_stays_within_millimetres_of_the_track():
    """Each tile corner is moved by N(0, σ): the floor's height does not wander over a long
    walk (as a random walk of slopes does), and each 25 cm tile's slope error has a std of
    √2·σ / 25 cm."""
    sigma = 0.002
    level = track("level")
    ground = lay_ground(level, sigma, seed=3)
    assert max(abs(z) for z in ground.z) < 5 * sigma  # 60 m and 244 corners
    slopes = np.radians(ground.angles_deg)
    assert np.std(slopes) == pytest.approx(math.sqrt(2) * sigma / 0.25, rel=0.15)
    assert abs(np.corrcoef(slopes[:-1], slopes[1:])[0, 1] + 0.5) < 0.15  # shared corners
    assert lay_ground(level, sigma, seed=3) == ground  # seeded
    assert lay_ground(level, sigma, seed=4) != ground
    ramp = track("1")
    nominal, rough = lay_ground(ramp), lay_ground(ramp, sigma, seed=1)
    assert rough.x == nominal.x
    assert max(abs(a - b) for a, b in zip(rough.z, nominal.z, strict=True)) < 5 * sigma
    assert rough.position(4.0) == pytest.approx(nominal.position(4.0), abs=1e-3)


def test_bad_sim_options():
    with pytest.raises(BoardConfigError, match="track '9'"):
        open_board("sim://?track=9")
    with pytest.raises(BoardConfigError, match="speed"):
        open_board("sim://?speed=3")


def test_sim_is_deterministic_for_a_seed(sim_pipeline):
    runs = [run_trial(CONFIG, track="level", seed=s, duration_s=2.0, log=False,
                      pipeline=sim_pipeline) for s in (5, 5, 6)]
    assert runs[0].series == runs[1].series
    assert runs[0].series.angles_deg != runs[2].series.angles_deg


def test_level_walk_alternates_and_passes_the_aea(sim_pipeline):
    result = run_trial(CONFIG, track="level", seed=1, duration_s=6.0, log=False,
                       pipeline=sim_pipeline)
    o = result.outcome
    assert not o.fell and 0.3 <= o.mean_speed_mps <= 0.8
    s = result.series
    theta = sim_pipeline.gait.aea_deg
    # each touchdown (the flip-flop handing stance to the swing leg) comes after that
    # leg's hip passed the AEA in the same swing, and the legs alternate
    touchdowns, passed = [], {0: False, 1: False}
    for i in range(1, len(s.stance)):
        for leg, j in ((0, 0), (1, 2)):
            if not s.stance[i][leg] and s.angles_deg[i][j] >= theta:
                passed[leg] = True
            if s.stance[i][leg] and not s.stance[i - 1][leg]:
                touchdowns.append(leg)
                assert passed[leg], f"touchdown of leg {leg} at tick {i} before its AEA"
                passed[leg] = False
    assert len(touchdowns) >= 12
    assert all(a != b for a, b in itertools.pairwise(touchdowns))


def test_slope_without_body_control_falls_back(sim_pipeline):
    result = run_trial(CONFIG, track="2", seed=0, duration_s=30.0, log=False,
                       pipeline=sim_pipeline.with_w(0.0))
    o = result.outcome
    assert o.fell and o.fall_direction == "backward" and o.section != "G"
    assert o.distance_m > 2.94  # it got onto the slope first
    pitch = result.series.pitch_deg
    level = next(i for i, p in enumerate(result.series.track_pos_m) if p > 2.0)
    assert len(pitch) == len(result.series.t_s)
    # the trunk's truth: leaning back on average while it walks (docs/experiments.md: about
    # 12° on the level), and further back at the fall than anywhere on the level
    assert sum(pitch[250:level]) / (level - 250) < -5.0
    assert min(pitch[-25:]) < min(pitch[:level]) - 5.0


@pytest.mark.parametrize("breakage", ["swapped motor sign", "wrong pot offset"])
def test_wrong_calibration_breaks_walking(sim_pipeline, breakage):
    cal = sim_pipeline.calibration
    if breakage == "swapped motor sign":
        motors = list(cal.motors)
        motors[2] = MotorCal(-motors[2].sign, motors[2].limit_v)
        bad = replace(cal, motors=tuple(motors))
    else:
        joints = list(cal.joints)
        # 15° only slows the walk by a quarter with the model's strong hip
        joints[0] = replace(joints[0], offset_deg=joints[0].offset_deg + 25.0)
        bad = replace(cal, joints=tuple(joints))
    good = run_trial(CONFIG, track="level", seed=2, duration_s=8.0, log=False,
                     pipeline=sim_pipeline)
    broken = run_trial(CONFIG, track="level", seed=2, duration_s=8.0, log=False,
                       pipeline=replace(sim_pipeline, calibration=bad))
    assert not good.outcome.fell and good.outcome.distance_m > 3.0
    assert broken.outcome.fell or broken.outcome.distance_m < 0.5 * good.outcome.distance_m


def test_ground_truth_goes_to_its_own_topic(sim_pipeline, tmp_path):
    config = replace(CONFIG, log_dir=tmp_path)
    result = run_trial(config, track="1", seed=0, duration_s=1.0, pipeline=sim_pipeline)
    log = read_log(result.log)
    truth, ticks = log.topic(TRUTH_TOPIC), log.topic(TICK_TOPIC)
    assert len(truth) == len(ticks) == 250
    assert truth[-1]["section"] == "I" and 0.0 < truth[-1]["track_pos_m"] < 1.0
    assert "track_pos_m" not in str(ticks[0])  # the controller's record holds no truth
    assert log.metadata["trial"]["track"] == "1"


def test_calibration_file_loads():
    cal = load_calibration(SHIPPED / "calibration" / "sim.yaml")
    assert cal.board == "sim" and cal.motors[2].sign == -1


def test_a_ramp_is_level_then_one_constant_slope_and_its_scene_steps_cleanly():
    ramp = track("ramp", 12.0)
    assert [a for _, _, a in ramp.parts] == [0.0, 12.0, 12.0, 12.0]
    assert ramp.end_m == pytest.approx(track("1").end_m)  # the same parts, the same sections
    assert ramp.section_at(2.14 + 0.80 + 0.1) == "A"
    ground = lay_ground(ramp)
    assert ground.slope_deg(4.0) == pytest.approx(12.0)
    model = mujoco.MjModel.from_xml_string(
        scene_mjcf(ramp), {"runbot.xml": (HERE / "runbot.xml").read_bytes()})
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=1000)
    assert all(w.number == 0 for w in data.warning)
    for bad in (None, -1.0, 31.0):
        with pytest.raises(ValueError, match="ramp needs a slope"):
            track("ramp", bad)
    with pytest.raises(ValueError, match="only a ramp"):
        track("1", 5.0)


def test_ramp_by_url_and_on_the_command_line(capsys):
    from runbot_hw.cli import main

    with open_board("sim://?track=ramp&slope=3") as board:
        assert board.describe()["track"] == "ramp 3°"
    for url in ("sim://?track=ramp", "sim://?track=1&slope=3", "sim://?track=ramp&slope=45"):
        with pytest.raises(BoardConfigError, match="slope"):
            open_board(url)
    assert main(["-q", "sim", "--track", "ramp", "--slope", "2", "--duration", "2",
                 "--no-log", "--json"]) == 0
    assert '"fell": false' in capsys.readouterr().out
    assert main(["sim", "--track", "ramp", "--no-log"]) == 2
    assert "needs --slope" in capsys.readouterr().err
