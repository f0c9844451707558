"""The experiment runners, on a handful of short trials."""

import json
from importlib import metadata

import PIL.Image
import pytest

import runbot_hw
from runbot_hw.cli import main
from runbot_hw.config.shipped_files import shipped_file
from runbot_hw.experiment import executors
from runbot_hw.experiment import paper as ex


def test_exp1_counts_every_run_in_one_outcome():
    table = ex.exp1(None, ["2"], [0.0], runs=2, executor=executors.ProcessExecutor(1))
    (cell,) = table["cells"]
    assert sum(cell["counts"].values()) == 2
    assert cell["success"] == 0.0  # w = 0 never climbs track #2
    assert cell["counts"]["G"] == 0
    assert cell["success_95"] == ex.success_interval(0, 2)


def test_success_interval_is_wilsons():
    """Where Wilson's interval has a closed form (none or all of the runs), and its symmetry,
    its growth with fewer runs, its bounds."""
    import statistics


    z2 = statistics.NormalDist().inv_cdf(0.975) ** 2
    for n in (1, 10, 20, 200):
        low, high = ex.success_interval(0, n)
        assert low == pytest.approx(0.0, abs=1e-12)
        assert high == pytest.approx(z2 / (n + z2), rel=1e-12)
        low, high = ex.success_interval(n, n)
        assert high == pytest.approx(1.0) and low == pytest.approx(n / (n + z2), rel=1e-12)
    assert ex.success_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)  # the textbook 0/10
    for k in range(21):
        low, high = ex.success_interval(k, 20)
        assert 0.0 <= low <= k / 20 <= high <= 1.0
        mirror = ex.success_interval(20 - k, 20)
        assert (low, high) == pytest.approx((1 - mirror[1], 1 - mirror[0]), abs=1e-12)
    wide, narrow = ex.success_interval(12, 20), ex.success_interval(120, 200)
    assert wide[0] < narrow[0] < 0.6 < narrow[1] < wide[1]
    assert ex.success_interval(12, 20, confidence=0.5)[1] < wide[1]
    for bad in ((3, 2), (-1, 2), (0, 0)):
        with pytest.raises(ValueError, match="success_interval"):
            ex.success_interval(*bad)


def test_process_executor_keeps_order():
    specs = [ex.TrialSpec(None, "level", s, 0.0, 0.5) for s in (3, 1, 2)]
    results = list(executors.ProcessExecutor(2).map(ex.run_spec, specs))
    assert [r["seed"] for r in results] == [3, 1, 2]
    assert all(r["time_s"] == 0.5 for r in results)


def test_experiment_cli_writes_table_and_plot_with_their_provenance(tmp_path, capsys):
    code = main(["experiment", "exp1", "--track", "1", "--w", "0", "--runs", "1", "--jobs", "1",
                 "--seed", "7", "--out", str(tmp_path)])
    assert code == 0
    table = json.loads((tmp_path / "exp1.json").read_text())
    assert table["cells"][0]["track"] == "1" and table["first_seed"] == 7
    record = table["provenance"]
    assert record["package"]["version"] == runbot_hw.__version__
    assert record["seeds"] == {"first_seed": 7} and "--seed 7" in record["command"]
    assert record["dependencies"]["mujoco"] == metadata.version("mujoco")
    assert set(record["files"]) == {"config", "calibration", "gait", "im"}
    assert record["files"]["im"]["sha256"] is not None
    png = PIL.Image.open(tmp_path / "exp1.png")
    header, columns = (tmp_path / "exp1.csv").read_text().splitlines()[:2]
    assert json.loads(png.text["Provenance"]) == record  # one record for the three outputs
    assert json.loads(header.removeprefix("# provenance: ")) == record
    assert columns.startswith("track,w,success,success_low_95,success_high_95")
    assert "track 1 w=0" in capsys.readouterr().out


def test_experiment_outputs_never_overwrite_an_input_nor_write_through_a_link(tmp_path,
                                                                               capsys):
    from hostile import one_error_line, run_cli

    im = tmp_path / "exp1.json"
    im.write_bytes(shipped_file("im", "sim-level").read_bytes())
    code, err = run_cli(capsys, "experiment", "exp1", "--track", "1", "--runs", "1",
                        "--w", "0", "--im", str(im), "--out", str(tmp_path))
    assert code == 2 and "would overwrite the input" in one_error_line(err)
    assert im.read_bytes() == shipped_file("im", "sim-level").read_bytes()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    (out / "exp1.csv").symlink_to(victim)
    assert main(["-q", "experiment", "exp1", "--track", "1", "--w", "0", "--runs", "1",
                 "--jobs", "1", "--out", str(out)]) == 0
    assert victim.read_text() == "keep me" and not (out / "exp1.csv").is_symlink()


def test_the_first_seed_moves_every_run():
    seen = []

    class Recording:
        def map(self, fn, specs):
            for spec in specs:
                seen.append(spec.seed)
                yield {"w": spec.w, "section": "C", "fell": True, "reached_end": False,
                       "fall_direction": "backward"}

    ex.exp1(None, ["1"], [0.0, 0.05], 3, Recording(), first_seed=10)
    assert seen == [10, 11, 12, 10, 11, 12]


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
    assert curve["equilibrium_runs_std_deg"] == 50 ** 0.5  # the runs' own equilibria
    (one,) = ex.exp2(None, [("4", 0.1)], runs=1, executor=FakeTrials())["curves"]
    assert one["n"] == 1 and one["equilibrium_runs_std_deg"] is None
    assert curve["level_mean_deg"] == 55.0


def test_exp2_on_the_simulator_runs_end_to_end():
    result = ex.exp2(None, [("5", 0.05)], runs=1, executor=executors.ProcessExecutor(1))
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


