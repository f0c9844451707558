"""``runbot experiment fit``: candidates from --grid, the loss against the paper, the journal
that survives an interruption, and the options a candidate gives the simulator."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from runbot_research import fit

from firmware_io import open_board
from runbot_hw.cli import main
from runbot_hw.errors import ConfigError
from runbot_hw.experiment import executors


def test_the_grid_is_every_combination_with_the_rest_at_their_defaults():
    rows = fit.parse_grid("accel_bw_hz=1600,10; v_as_per_ms2=0.2,0.1,0.05")
    assert len(rows) == 6
    rest = {"pitch_damping": 0.0, "trunk_com_x_m": 0.021516, "trunk_com_z_m": -0.0041,
            "hip_gear_nm": 1.3, "hip_damping_nms": 0.15, "boom_mass_kg": 0.03,
            "boom_drag_nsm": 0.0, "ubc_lever_m": 0.032, "foot_radius_m": 0.04,
            "boom_load_kg": 0.0, "accel_height_m": 0.01, "v_as_at_rest": 0.25}
    assert rows[0] == {"accel_bw_hz": 1600.0, "v_as_per_ms2": 0.2, **rest}
    assert rows[-1] == {"accel_bw_hz": 10.0, "v_as_per_ms2": 0.05, **rest}
    assert len({fit.key_of(r) for r in rows}) == 6


@pytest.mark.parametrize(("grid", "names"), [
    ("mass=1", "mass"), ("accel_bw_hz", "accel_bw_hz"), ("pitch_damping=none", "pitch_damping"),
    ("accel_bw_hz=none", "not a number"),
    ("accel_bw_hz=2000", "outside"), ("v_as_per_ms2=abc", "not a number"),
    ("accel_bw_hz=5;accel_bw_hz=10", "twice")])
def test_a_bad_grid_is_refused_by_name(grid, names):
    with pytest.raises(ConfigError, match=names):
        fit.parse_grid(grid)


def paper_measures() -> dict:
    """Measures exactly at the paper's numbers."""
    return {"im_mse": {"both": fit.PAPER_IM_MSE, "sensors": 0.0017, "motor": 0.0047},
            "exp1": {f"{t}/{w:g}": s for (t, w), s in fit.PAPER_EXP1.items()},
            "w0_share": {"1": 0.9, "2": 0.8}, "speed_mps": fit.PAPER_SPEED_MPS,
            "cadence_hz": 3.5, "exp2": dict(fit.PAPER_EXP2_DEG)}


def test_the_loss_is_zero_at_the_papers_numbers_and_one_per_term_at_each_bands_edge():
    assert all(v == pytest.approx(0.0) for v in fit.loss_terms(paper_measures()).values())
    edge = paper_measures()
    edge["im_mse"] = {"both": 3 * fit.PAPER_IM_MSE, "sensors": 0.01, "motor": 0.02}
    edge["exp1"] = {k: min(1.0, v + 0.2) if v < 0.8 else v - 0.2 for k, v in edge["exp1"].items()}
    edge["speed_mps"] = 1.15 * fit.PAPER_SPEED_MPS
    edge["cadence_hz"] = 2.5
    edge["w0_share"] = {"1": 0.35, "2": 0.35}  # half of the 70 % missing
    edge["exp2"] = {"4": 122.0 - 15.0, "5": 63.0 + 15.0}
    terms = fit.loss_terms(edge)
    for name in ("im", "exp1", "speed", "cadence", "w0_section", "exp2"):
        assert terms[name] == pytest.approx(1.0), name
    no_climb = paper_measures()
    no_climb["exp2"] = {"4": None, "5": 63.0}  # no run reached the end of #4
    assert fit.loss_terms(no_climb)["exp2"] == pytest.approx(fit.EXP2_NONE_TERM / 2)
    assert terms["fig4_order"] == 0.0
    wrong = paper_measures()
    wrong["im_mse"] = {"both": 0.001, "sensors": 0.01, "motor": 0.005}  # Fig. 4's order broken
    assert fit.loss_terms(wrong)["fig4_order"] == 1.0


def test_a_fit_journals_each_candidate_and_a_rerun_skips_it(tmp_path):
    settings = fit.FitSettings(runs=1, walks=2, walk_s=3.0, epochs=5, trial_s=1.0, w0_runs=2)
    candidates = fit.parse_grid("accel_bw_hz=10")
    rows = fit.fit(candidates, settings, tmp_path, executors.ProcessExecutor(1))
    (row,) = rows
    journal = tmp_path / "fit.jsonl"
    lines = journal.read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0]) == row
    assert row["loss"] == pytest.approx(sum(row["terms"].values()))
    assert math.isfinite(row["loss"]) and set(row["measures"]["im_mse"]) == {
        "both", "sensors", "motor"}
    assert set(row["measures"]["exp2"]) == {"4", "5"} and "exp2" in row["terms"]
    # w = 0's share is of its own runs (two here), the other cells of --runs (one)
    assert row["settings"]["w0_runs"] == 2
    assert [sum(n.values()) for n in row["measures"]["w0_sections"].values()] == [2, 2]
    assert set(row["measures"]["exp1"]) == {f"{t}/{w:g}" for t in "12" for w in fit.W_GRID}
    calibration = (tmp_path / row["key"] / "calibration.yaml").read_text()
    assert "v_as_at_rest 0.25" in calibration and "scale" in calibration
    again = fit.fit(candidates, settings, tmp_path, executors.ProcessExecutor(1))
    assert again == rows and len(journal.read_text().splitlines()) == 1
    journal.write_text(lines[0] + "\n{not json\n")
    with pytest.raises(ConfigError, match=r"fit.jsonl:2"):
        fit.fit(candidates, settings, tmp_path, executors.ProcessExecutor(1))
    whole = json.loads(lines[0])
    del whole["terms"]  # the row it would reuse, without what the ranking needs
    journal.write_text(json.dumps(whole) + "\n")
    with pytest.raises(ConfigError, match=r"fit.jsonl:1: not a fit result line"):
        fit.fit(candidates, settings, tmp_path, executors.ProcessExecutor(1))
    journal.write_bytes(bytes(range(128, 256)))
    with pytest.raises(ConfigError, match=r"fit.jsonl: cannot read the fit journal"):
        fit.fit(candidates, settings, tmp_path, executors.ProcessExecutor(1))
    assert journal.read_bytes() == bytes(range(128, 256))  # refused, not overwritten


def test_experiment_fit_refuses_a_bad_grid_in_one_line(tmp_path, capsys):
    assert main(["experiment", "fit", "--grid", "trunk_mass=1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "trunk_mass" in err and "Traceback" not in err


def test_a_candidate_that_cannot_be_scored_is_journalled_last_not_fatal(tmp_path):
    """Walks shorter than the IM's 2 s run-in leave nothing to train on: that candidate is
    recorded with its reason and the worst loss, and the fit goes on."""
    settings = fit.FitSettings(runs=1, walks=2, walk_s=1.5, epochs=5, trial_s=1.0, w0_runs=1)
    rows = fit.fit(fit.parse_grid("accel_bw_hz=10,5"), settings, tmp_path,
                   executors.ProcessExecutor(1))
    assert len(rows) == 2 and all(r["loss"] == fit.FAILED_LOSS for r in rows)
    assert all("no IM could be trained" in r["error"] for r in rows)
    assert len((tmp_path / "fit.jsonl").read_text().splitlines()) == 2
    fit.plot_fit(rows, tmp_path / "fit.png")  # nothing to draw, and no error


def test_the_fit_plot_draws_rows_of_an_older_loss_beside_newer_ones(tmp_path):
    """A journal row from before a term existed (no ``exp2``) is drawn with that term at 0."""
    old = {"params": {"ubc_lever_m": 0.06}, "terms": {"im": 1.0, "exp1": 2.0}, "loss": 3.0}
    new = {"params": {"ubc_lever_m": 0.03}, "terms": {"im": 0.5, "exp1": 1.0, "exp2": 1.5},
           "loss": 3.0}
    path = fit.plot_fit([new, old], tmp_path / "fit.png")
    assert path.stat().st_size > 10_000


def test_a_smaller_foot_keeps_its_sole_and_starts_on_the_floor():
    """foot_radius_m changes only the sole's curvature: the sphere's bottom stays where
    runbot.xml has it on the shank (the leg keeps its length), the touch site follows, and the
    robot starts with its lowest foot just on the floor."""
    def feet(url):
        board = open_board(url, rate_hz=250.0).open()
        m, d = board.model, board.data
        out = []
        for side in ("l", "r"):
            geom, site = m.geom(f"{side}foot").id, m.site(f"{side}foot").id
            out.append((m.geom_pos[geom][2] - m.geom_size[geom][0], m.geom_size[geom][0],
                        m.site_pos[site][2], m.site_size[site][0]))
        lowest = min(d.geom_xpos[m.geom(f"{s}foot").id][2] - m.geom_size[m.geom(f"{s}foot").id][0]
                     for s in "lr")
        board.close()
        return out, lowest

    default, low_default = feet("sim://?irregularity=0")  # the floor exactly at height 0
    small, low_small = feet("sim://?irregularity=0&foot_radius_m=0.02")
    for (sole, radius, _, _), (sole2, radius2, site_z2, site_r2) in zip(default, small):
        assert (radius, radius2) == (0.04, 0.02)
        assert sole2 == pytest.approx(sole, abs=1e-12)
        assert site_z2 == pytest.approx(sole2 + 0.02, abs=1e-12)
        assert site_r2 == pytest.approx(0.022)
    for low in (low_default, low_small):
        assert low == pytest.approx(0.0005, abs=1e-6)


def test_the_boom_load_presses_the_robot_down_at_its_hip_axis():
    """boom_load_kg is a constant downward force at the hip axis: on the vertical slide only
    (no pitching moment), so the robot standing on the level floor weighs that much more on
    its feet."""
    def settled(url):
        board = open_board(url, rate_hz=250.0).open()
        m, d = board.model, board.data
        q = d.qfrc_applied.copy()
        for _ in range(300):  # no motor commands: 0.3 s standing on the left foot
            mujoco.mj_step(m, d)
        force = np.zeros(6)
        total = 0.0
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, force)
            total += force[0]
        board.close()
        return q, m, total

    q0, m, w0 = settled("sim://?irregularity=0")
    q1, _, w1 = settled("sim://?irregularity=0&boom_load_kg=0.1")
    rootz, pitch = m.joint("rootz").dofadr[0], m.joint("pitch").dofadr[0]
    assert q0[rootz] == 0.0 and q1[rootz] == pytest.approx(-0.981)
    assert q1[pitch] == 0.0 and np.count_nonzero(q1) == 1
    assert w1 - w0 == pytest.approx(0.981, rel=0.1)


def test_a_higher_accelerometer_senses_the_trunk_s_pitching():
    """accel_height_m moves the sensor's site up the trunk: the trunk level and at rest but
    pitching up to speed, the site feels the tangential acceleration r·θ̈ on its forward axis
    (gravity, vertical, adds nothing there), five times as much at 5 cm as at the default 1 cm."""
    def forward_specific_force(url):
        board = open_board(url, rate_hz=250.0).open()
        m, d = board.model, board.data
        site = m.site("accel").id
        height = float(m.site_pos[site][2])
        adr = m.sensor("accel").adr[0]
        mujoco.mj_resetData(m, d)  # at rest, the trunk level
        d.qacc[:] = 0.0
        d.qacc[m.joint("pitch").dofadr[0]] = 10.0  # rad/s²
        mujoco.mj_inverse(m, d)  # the sensors of that motion, gravity included
        board.close()
        return height, float(d.sensordata[adr])

    low = forward_specific_force("sim://")
    high = forward_specific_force("sim://?accel_height_m=0.05")
    assert (low[0], high[0]) == (0.01, 0.05)
    # pitch positive = front down: the site above the axis moves forward, r·θ̈ along x
    assert high[1] == pytest.approx(0.05 * 10.0, rel=1e-6)
    assert low[1] == pytest.approx(0.01 * 10.0, rel=1e-6)


def test_the_grid_help_names_every_fit_parameter(capsys):
    """The help lists the names by hand (importing the fit would import MuJoCo for --help):
    a parameter added to fit.PARAMETERS must be added there too."""
    with pytest.raises(SystemExit):
        main(["experiment", "fit", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in fit.PARAMETERS:
        assert name in text, name


def test_a_candidate_moves_only_what_differs_from_robot_0_and_the_boom_on_both_slides():
    (row,) = fit.parse_grid("boom_mass_kg=0.1;hip_gear_nm=1.3")
    assert dict(fit._board_options(row)) == {"boom_mass_kg": 0.1, "boom_lift_mass_kg": 0.1}
