"""ICO learning of the UBC weight (runbot_hw.stages.ico): the update equations."""

from __future__ import annotations

import math

import pytest

from runbot_hw.stages.ico import IcoSettings, ico_update, predictive_signal, reflex


def test_the_predictive_signal_is_the_error_low_passed():
    dt, tau = 0.004, 1.0
    k = dt / (tau + dt)
    assert predictive_signal([0.5] * 3, [0.2] * 3, dt, tau) == pytest.approx(
        0.3 * (1 - (1 - k) ** 3))
    step = predictive_signal([1.0] * 250, [0.0] * 250, dt, tau)  # one time constant
    assert step == pytest.approx(1 - math.exp(-1), abs=0.005)
    assert predictive_signal([], [], dt, tau) == 0.0
    with pytest.raises(ValueError):
        predictive_signal([1.0, 2.0], [1.0], dt, tau)  # the two series must match


def test_a_fall_moves_w_by_mu_times_the_signal_and_success_leaves_it():
    s = IcoSettings(mu=0.5, tau_s=1.0, w_max=0.2)
    assert reflex(True, "backward") == 1 and reflex(True, "forward") == -1
    assert reflex(False, None) == 0
    assert ico_update(0.0, 0.06, reflex(True, "backward"), s) == pytest.approx(0.03)
    assert ico_update(0.05, 0.04, reflex(True, "forward"), s) == pytest.approx(0.03)
    assert ico_update(0.05, 0.3, reflex(False, None), s) == 0.05  # no reflex, no learning
    assert ico_update(0.19, 1.0, 1, s) == 0.2 and ico_update(0.01, 1.0, -1, s) == 0.0
    # the fall's direction sets the sign, the error's size the step
    assert ico_update(0.05, -0.04, reflex(True, "backward"), s) == pytest.approx(0.07)
    assert ico_update(0.05, -0.04, reflex(True, "forward"), s) == pytest.approx(0.03)


def test_settings_are_checked():
    for bad in ({"mu": -1.0}, {"tau_s": 0.0}, {"w_max": 5.0}, {"mu": float("nan")}):
        with pytest.raises(ValueError, match="ico"):
            IcoSettings(**bad)


def test_learn_w_learns_from_the_fall_and_carries_w_to_the_next_trial(capsys):
    import json

    from runbot_hw.cli import main
    from runbot_hw.stages.ico import IcoSettings, ico_update, reflex

    assert main(["-q", "experiment", "learn-w", "--track", "1", "--trials", "2",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    first, second = result["trials"]
    assert {"w", "reached_end", "section", "w_after"} <= set(first)
    assert first["w"] == 0.0 and first["fell"] and first["fall_direction"] == "backward"
    assert first["w_after"] == ico_update(0.0, first["x1"], reflex(True, "backward"),
                                          IcoSettings())
    assert first["w_after"] > 0.0 and second["w"] == first["w_after"]
    assert result["w_learned"] == second["w_after"]
    assert not result["level"]["fell"]


def test_learn_w_wants_one_track(capsys):
    from runbot_hw.cli import main

    assert main(["experiment", "learn-w", "--trials", "2"]) == 2
    assert "exactly one --track" in capsys.readouterr().err
    assert main(["experiment", "learn-w", "--track", "1", "--log-dir", "/no/such/dir"]) == 2
    assert "/no/such/dir: not a folder" in capsys.readouterr().err


def test_experiment_steepest_writes_its_table_and_plot(tmp_path, capsys):
    import json

    from runbot_hw.cli import main

    assert main(["-q", "experiment", "steepest", "--slopes", "1", "--runs", "1", "--w", "0",
                 "--jobs", "1", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "steepest.json").read_text())
    assert [r["controller"] for r in result["rows"]] == ["w = 0", "learned w"]
    assert set(result["steepest"]) == {"w = 0", "learned w"}
    for row in result["rows"]:
        assert row["success"] in (0.0, 1.0)
        assert (result["steepest"][row["controller"]] == 1.0) == (row["success"] >= 0.8)
    assert (tmp_path / "steepest.png").stat().st_size > 1000
    with pytest.raises(SystemExit) as exit_:
        main(["experiment", "steepest", "--slopes", "1,x"])
    assert exit_.value.code == 2 and "--slopes '1,x'" in capsys.readouterr().err


def test_a_learning_run_replays_bit_for_bit(tmp_path, capsys):
    """Every trial of learn-w is logged with the w it ran at, so replay --check reproduces a
    trial whose w was learned."""
    import json
    from pathlib import Path

    from runbot_hw.cli import main
    from runbot_hw.recording.reader import read_log

    assert main(["-q", "experiment", "learn-w", "--track", "1", "--trials", "2", "--json",
                 "--log-dir", str(tmp_path)]) == 0
    first, second = json.loads(capsys.readouterr().out)["trials"]
    learned_log = second["log"]
    metadata = read_log(Path(learned_log), set()).metadata
    assert float(metadata["trial"]["w"]) == first["w_after"] > 0.0
    assert main(["-q", "replay", learned_log, "--check"]) == 0
