"""``runbot sim identify``: the features of a walk, the cost that is lowest at the physics a
log was recorded with, the search moving towards them, the files it writes, the protocol."""

from __future__ import annotations

import dataclasses
import json
import shlex

import numpy as np
import pytest
from project import PROJECT_ROOT

from firmware_io.sim.physics import ROBOT0, load_physics
from runbot_hw.cli import main, parser
from runbot_hw.config.run_config import load_config
from runbot_hw.experiment import identify as ident
from runbot_hw.experiment.executors import ProcessExecutor
from runbot_hw.experiment.identify_features import (
    N_RESIDUALS,
    PHASES,
    Traces,
    features,
    residuals,
)
from runbot_hw.experiment.trial import run_trial

MOVED = {"hip_gear_nm": 1.0}
"""The robot the synthetic log is recorded on: robot 0 with weaker hips."""


@pytest.fixture(scope="module")
def weak_hips(tmp_path_factory):
    """An 8 s level walk of robot 0's electronics with weaker hips, logged."""
    folder = tmp_path_factory.mktemp("identify")
    config = load_config(None).replace(log_dir=folder, w=0.0)
    result = run_trial(config, seed=3, duration_s=8.0, board_options=dict(MOVED))
    return result.log


def synthetic(ticks: int = 2500, period: int = 80) -> Traces:
    """A perfectly periodic gait: left touch-down every ``period`` ticks, right half-way."""
    t = np.arange(ticks)
    phase = (t % period) / period
    left = phase < 0.5
    right = ((t + period // 2) % period) / period < 0.5
    angles = np.column_stack([90 + 20 * np.sin(2 * np.pi * phase), 160 + 0 * phase,
                              90 - 20 * np.sin(2 * np.pi * phase), 160 + 0 * phase])
    return Traces(angles, np.column_stack([left, right]), np.column_stack([left, right]),
                  0.3 + 0.1 * np.cos(2 * np.pi * phase), np.full(ticks, 54.5), 250.0)


def test_the_features_of_a_periodic_gait():
    f = features(synthetic())
    assert f is not None
    assert f["cadence"][0] == pytest.approx(2 * 250 / 80, rel=0.02)  # two touch-downs a cycle
    assert f["duty"][0] == pytest.approx(0.5, abs=0.01)
    assert f["chatter"][0] == pytest.approx(1.0, abs=0.05)
    wave = f["wave_lhip"]
    assert len(wave) == PHASES and wave[0] == pytest.approx(90, abs=1)
    assert wave[PHASES // 4] == pytest.approx(110, abs=1)  # the sine's peak a quarter in
    assert f["a_as_mean"][0] == pytest.approx(0.3, abs=0.005)
    assert residuals(f, f) == pytest.approx(np.zeros(N_RESIDUALS))
    assert features(synthetic(ticks=700)) is None  # 2 s settle, then too few cycles
    assert (residuals(None, f) > 0).all()


def test_the_cost_is_lower_at_the_physics_the_log_was_recorded_with(weak_hips):
    run, traces = ident.load_run(weak_hips)
    assert run.track == "level" and run.duration_s == pytest.approx(8.0)
    assert len(traces.a_as) == 2000 and traces.stance.shape == (2000, 2)
    robot0, true = ident.score([run], [{}, MOVED], [11, 12], 8.0, ProcessExecutor(2))
    assert true.cost < 0.5 * robot0.cost


def test_a_log_whose_ubc_moves_is_compared_over_the_span_the_simulator_runs(weak_hips,
                                                                           tmp_path):
    """A lean on its way (w > 0) is taken at the same time into the walk as the simulator's
    run of it; a stationary walk (w = 0) over the whole log, whatever the span."""
    config = load_config(None).replace(log_dir=tmp_path, w=0.05, ubc_start_deg=100.0)
    leaning = run_trial(config, seed=3, duration_s=8.0).log
    run, traces = ident.load_run(leaning, span_s=5.0)
    first = features(ident.head(traces, 5.0))
    assert first is not None and len(ident.head(traces, 5.0).a_as) == 1250
    assert run.features["ubc_mean"] == pytest.approx(first["ubc_mean"])
    whole = features(traces)
    assert whole is not None and abs(whole["ubc_mean"][0] - first["ubc_mean"][0]) > 0.5
    level, level_traces = ident.load_run(weak_hips, span_s=5.0)
    assert level.features["cadence"] == pytest.approx(features(level_traces)["cadence"])


def test_the_search_moves_the_parameter_towards_the_logs_robot(weak_hips, tmp_path):
    run, _ = ident.load_run(weak_hips)
    settings = ident.Settings(iterations=2, seeds=1, seeds_final=1, sim_s=8.0,
                              names=("hip_gear_nm",))
    result = ident.identify([run], settings, ProcessExecutor(2))
    fitted = result.physics.hip_gear_nm
    assert abs(fitted - MOVED["hip_gear_nm"]) < abs(ROBOT0.hip_gear_nm - MOVED["hip_gear_nm"])
    assert result.cost_fitted < result.cost_robot0
    assert result.physics.changed().keys() <= {"hip_gear_nm"}
    p = result.parameters["hip_gear_nm"]
    assert p["ci95"][0] < p["value"] < p["ci95"][1] and p["sensitivity"] > 0
    out = tmp_path / "robot-physics.yaml"
    ident.write_physics(result, out, [weak_hips])
    assert load_physics(str(out)) == result.physics  # the board reads what identify wrote
    report = ident.report(result, [weak_hips], settings)
    assert json.loads(json.dumps(report))["cost_fitted"] == result.cost_fitted
    assert ident.plot_identify(result, tmp_path / "identify.png").stat().st_size > 1000


def test_the_search_finds_a_weaker_motor(tmp_path):
    """A motor's strength, which no calibration measures, shows in the walk: a log of robot 0
    with a 5 % weaker left hip moves its fitted scale below 1."""
    config = load_config(None).replace(log_dir=tmp_path, w=0.0)
    log = run_trial(config, seed=3, duration_s=8.0,
                    board_options={"lhip_motor_scale": 0.95}).log
    run, _ = ident.load_run(log)
    settings = ident.Settings(iterations=3, seeds=2, seeds_final=1, sim_s=8.0,
                              names=("lhip_motor_scale",))  # one seed is too noisy for 1 %
    result = ident.identify([run], settings, ProcessExecutor(2))
    assert result.physics.lhip_motor_scale < 0.99
    assert result.cost_fitted < result.cost_robot0


def test_logs_of_two_calibrations_are_refused(weak_hips, tmp_path, capsys):
    """The motor and angle scales hold against one calibration: a log recorded with another
    is one line naming it and the value that differs, exit 3, nothing written."""
    import yaml

    data = yaml.safe_load((PROJECT_ROOT / "runbot_hw" / "shipped" / "calibration"
                           / "sim.yaml").read_text())
    data["joints"]["lhip"]["gain_deg_per_v"] *= 1.01
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(data))
    config = load_config(None).replace(log_dir=tmp_path, w=0.0, calibration=other)
    log = run_trial(config, seed=4, duration_s=8.0).log
    out = tmp_path / "robot-physics.yaml"
    assert main(["sim", "identify", str(weak_hips), str(log), "-o", str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(log) in err[0] and "joints.lhip.gain_deg_per_v" in err[0]
    assert not out.exists()
    run, _ = ident.load_run(weak_hips)  # the robot's name or notes alone: no other calibration
    renamed = {**run.metadata, "calibration": {**run.metadata["calibration"], "robot": "x",
                                               "notes": "recalibrated? no, renamed"}}
    ident.one_calibration([run, dataclasses.replace(run, metadata=renamed)],
                          [weak_hips, tmp_path / "renamed.mcap"])


def test_a_log_too_short_a_walk_is_left_out_with_a_warning(weak_hips, simulated_walk,
                                                           tmp_path, capsys):
    """A robot that fell at once made a log with no gait to fit: it is named in a warning and
    the other logs are fitted; with no log left, its error is the command's (exit 3)."""
    out = tmp_path / "robot-physics.yaml"
    argv = ["sim", "identify", str(weak_hips), str(simulated_walk), "-o", str(out),
            "--iterations", "1", "--seeds", "1", "--sim-s", "4"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert f"{simulated_walk}: 2.0 s of ticks, not a walk" in err and "left out" in err
    report = json.loads(out.with_name("robot-physics.report.json").read_text())
    assert report["logs"] == [str(weak_hips)]
    assert main(["sim", "identify", str(simulated_walk), "-o", str(tmp_path / "p.yaml")]) == 3


def test_the_search_starts_at_robot_0s_physics_exactly():
    space = ident.Space(ident.FITTED)
    assert ROBOT0.with_values(space.values(space.unit(ROBOT0))) == ROBOT0
    lo = space.values([0.0] * len(space.names))
    assert lo == pytest.approx({n: ident.SEARCH[n][0] for n in space.names})


def test_the_protocol_prints_commands_the_parser_takes(capsys):
    assert main(["sim", "identify", "--protocol", "--board", "sim://?robot=4"]) == 0
    text = capsys.readouterr().out
    commands = [line.strip() for line in text.splitlines()
                if line.strip().startswith("runbot ")]
    assert len(commands) == len(ident.PROTOCOL) + 3  # calibrate, the walks, identify, sim
    for command in commands:
        argv = shlex.split(command)[1:]
        parser().parse_args([a for a in argv if "*" not in a])
    for run in ident.PROTOCOL:
        assert any(f"--duration {run.duration_s:g}" in c for c in commands)
    real = ident.protocol_commands("usbdux://")
    assert all(c.startswith("runbot run --board usbdux:// ") for c in real)


def test_runbot_sim_still_runs_a_trial_without_a_subcommand(capsys):
    assert main(["sim", "--duration", "0.5", "--no-log", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["time_s"] == pytest.approx(0.5)


def test_runbot_sim_physics_wires_the_simulator_as_the_calibration_says(tmp_path, capsys):
    """A real robot's calibration (another board's) drives the fitted physics."""
    from firmware_io.sim.hidden import HiddenRobot, calibration_data
    from runbot_hw.recording.reader import read_log
    from runbot_hw.yaml_files import write_yaml

    data = {**calibration_data(HiddenRobot.draw(4), "lab"), "board": "usbdux"}
    calibration = tmp_path / "lab.yaml"
    write_yaml(calibration, data, "a lab robot's calibration")
    physics = tmp_path / "robot-physics.yaml"
    physics.write_text("hip_gear_nm: 1.1\n")
    assert main(["sim", "--physics", str(physics), "--calibration", str(calibration),
                 "--duration", "2", "--log-dir", str(tmp_path), "--json"]) == 0
    outcome = json.loads(capsys.readouterr().out)
    assert not outcome["fell"] and outcome["distance_m"] > 0.2
    board = read_log(next(tmp_path.glob("sim-*.mcap"))).metadata["board"]
    assert board["wiring"] == "calibration" and board["physics"] == str(physics)
    assert board["hip_gear_nm"] == 1.1


def test_the_lab_guide_shows_the_protocol_the_command_prints():
    page = (PROJECT_ROOT / "docs" / "identification.md").read_text(encoding="utf-8")
    for command in [ident.calibrate_command("usbdux://"),
                    *ident.protocol_commands("usbdux://")]:
        assert command in page, command
