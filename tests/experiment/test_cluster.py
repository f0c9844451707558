"""``--cluster``: the experiments' trials as Ray tasks, on a local Ray instance here."""

from __future__ import annotations

import pytest

from runbot_hw.cli import main
from runbot_hw.errors import ConfigError
from runbot_hw.experiment import executors
from runbot_hw.experiment import paper as ex

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster():
    executor = executors.RayExecutor("local")
    yield executor
    executor.close()


def test_ray_trials_equal_the_local_pools_in_order(cluster):
    specs = [ex.TrialSpec(None, "2", seed, w, 6.0) for w in (0.0, 0.05) for seed in (2, 0, 1)]
    local = list(executors.ProcessExecutor(1).map(ex.run_spec, specs))
    cluster.batch = 4  # 6 trials in 2 tasks, the second with 2
    remote = list(cluster.map(ex.run_spec, specs))
    assert remote == local
    assert [(r["seed"], r["w"]) for r in remote] == [(s.seed, s.w) for s in specs]


def test_exp1_on_the_cluster_is_the_same_table(cluster):
    cluster.batch = None
    table = ex.exp1(None, ["2"], [0.0], runs=3, executor=cluster, duration_s=6.0)
    assert table == ex.exp1(None, ["2"], [0.0], runs=3, executor=executors.ProcessExecutor(2),
                            duration_s=6.0)


@pytest.mark.parametrize("address", ["127.0.0.1:1", "ray://127.0.0.1:1", "nonsense"])
def test_an_unreachable_or_bad_address_is_one_line(address):
    with pytest.raises(ConfigError, match="--cluster") as error:
        executors.RayExecutor(address)
    assert "\n" not in str(error.value)


def test_experiment_cli_with_a_dead_cluster_exits_2(tmp_path, capsys):
    assert main(["experiment", "exp1", "--track", "2", "--w", "0", "--runs", "1",
                 "--cluster", "127.0.0.1:1", "--out", str(tmp_path)]) == 2
    assert "cannot connect" in capsys.readouterr().err


def test_identify_scores_candidates_on_the_cluster_as_the_local_pool_does(cluster, tmp_path):
    from runbot_hw.config.run_config import load_config
    from runbot_hw.experiment import identify as ident
    from runbot_hw.experiment.trial import run_trial

    config = load_config(None).replace(log_dir=tmp_path, w=0.0)
    run, _ = ident.load_run(run_trial(config, seed=2, duration_s=6.0).log)
    cluster.batch = None
    candidates = [{}, {"hip_gear_nm": 1.1}]
    remote = ident.score([run], candidates, [1], 6.0, cluster)
    local = ident.score([run], candidates, [1], 6.0, executors.ProcessExecutor(1))
    assert [s.cost for s in remote] == [s.cost for s in local]
    assert remote[0].cost != remote[1].cost
