"""Learning w across trials (experiment learn-w) and the steepest ramp (experiment
steepest)."""

import pytest


def test_learn_w_learns_from_the_fall_and_carries_w_to_the_next_trial(capsys):
    import json

    from runbot_hw.cli import main
    from runbot_hw.controller.stages.ico import IcoSettings, ico_update, reflex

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
