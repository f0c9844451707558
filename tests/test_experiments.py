"""The experiment runners, on a handful of short trials."""

import json

from runbot_hw import experiments as ex
from runbot_hw.cli import main


def test_exp1_counts_every_run_in_one_outcome():
    table = ex.exp1(None, ["2"], [0.0], runs=2, executor=ex.ProcessExecutor(1))
    (cell,) = table["cells"]
    assert sum(cell["counts"].values()) == 2
    assert cell["success"] == 0.0  # w = 0 never climbs track #2
    assert cell["counts"]["G"] == 0


def test_process_executor_keeps_order():
    specs = [ex.TrialSpec(None, "level", s, 0.0, 0.5) for s in (3, 1, 2)]
    results = list(ex.ProcessExecutor(2).map(ex.run_spec, specs))
    assert [r["seed"] for r in results] == [3, 1, 2]
    assert all(r["time_s"] == 0.5 for r in results)


def test_experiment_cli_writes_table_and_plot(tmp_path, capsys):
    code = main(["experiment", "exp1", "--track", "1", "--w", "0", "--runs", "1", "--jobs", "1",
                 "--out", str(tmp_path)])
    assert code == 0
    table = json.loads((tmp_path / "exp1.json").read_text())
    assert table["cells"][0]["track"] == "1"
    assert (tmp_path / "exp1.png").stat().st_size > 10_000
    assert (tmp_path / "exp1.csv").read_text().startswith("track,w,success")
    assert "track 1 w=0" in capsys.readouterr().out


class FakeTrials:
    """An executor that answers with made-up trials: UBC flat at 50° + 10° per seed."""

    def map(self, fn, specs):
        for spec in specs:
            angle = 50.0 + 10.0 * spec.seed
            yield {"reached_end": spec.seed < 2, "pos_m": [0.0, 6.0],
                   "ubc_deg": [angle, angle]}


def test_exp2_mean_std_and_equilibrium():
    result = ex.exp2(None, [("4", 0.1)], runs=3, executor=FakeTrials())
    (curve,) = result["curves"]
    assert curve["n"] == 2  # seed 2 did not reach G and is left out, as in Fig. 10
    assert curve["equilibrium_part_iv_deg"] == 55.0
    assert curve["std_deg"][0] == 50 ** 0.5  # sample std of 50 and 60
    assert curve["level_mean_deg"] == 55.0


def test_exp2_on_the_simulator_runs_end_to_end():
    result = ex.exp2(None, [("5", 0.05)], runs=1, executor=ex.ProcessExecutor(1))
    (curve,) = result["curves"]
    assert curve["track"] == "5" and curve["n"] in (0, 1)
    assert len(curve["pos_m"]) == len(curve["mean_deg"]) == len(curve["std_deg"])


def test_fig9_draws_one_replayed_walk_with_the_papers_measures(tmp_path, capsys):
    code = main(["experiment", "fig9", "--out", str(tmp_path)])
    assert code == 0
    assert (tmp_path / "fig9.png").stat().st_size > 20_000
    out = capsys.readouterr().out
    assert "reached G" in out and "part I" in out  # track #1 at w = 0.05 climbs in the sim
    (log,) = (tmp_path / "fig9-logs").glob("*.mcap")
    assert main(["replay", "--check", str(log)]) == 0
