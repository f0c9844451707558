"""Training the forward model: data from logs, both methods, input sets (Fig. 4)."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from runbot_hw.cli import main
from runbot_hw.config.run_config import load_config, load_im
from runbot_hw.controller.stages.internal_model import forward
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.errors import ConfigError
from runbot_hw.experiment.trial import run_trial
from runbot_hw.offline.im_training import (
    Dataset,
    Network,
    load_dataset,
    train,
    train_batch,
    train_incremental,
)


@pytest.fixture(scope="module")
def walk_logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("walks")
    config = replace(load_config(), log_dir=out, w=0.0)
    pipeline = build_pipeline(config)
    return [run_trial(config, track="level", seed=s, duration_s=8.0, pipeline=pipeline).log
            for s in range(3)]


def test_dataset_targets_are_the_next_ticks_a_as(walk_logs):
    data = load_dataset(walk_logs[:1], skip_s=2.0)
    assert data.x.shape == (8 * 250 - 500 - 1, 12)
    assert np.all((data.x[:, :8] >= 0) & (data.x[:, :8] <= 1))
    assert np.all(np.abs(data.x[:, 8:]) <= 1)
    from runbot_hw.recording.reader import read_log

    ticks = read_log(walk_logs[0]).topic("/runbot/tick")
    assert data.y[0] == ticks[501]["a_as"]
    assert data.x[0, 0] == ticks[500]["leg"]["u_em"]["lhip"]


def test_logs_with_a_moving_ubc_are_refused(tmp_path):
    config = replace(load_config(), log_dir=tmp_path, w=0.05)
    log = run_trial(config, track="level", seed=0, duration_s=3.0).log
    with pytest.raises(ConfigError, match="UBC moved"):
        load_dataset([log])


def synthetic(n=600, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 3))
    y = 0.5 * np.tanh(x[:, 0] - x[:, 1]) + 0.2 * x[:, 2]
    return x, y


@pytest.mark.parametrize("method", ["batch", "incremental"])
def test_both_methods_learn_a_known_function(method):
    x, y = synthetic()
    rng = np.random.default_rng(1)
    net = Network.initial(3, 3, rng)
    start = net.mse(x, y)
    if method == "batch":
        curve = train_batch(net, x, y, 300)
    else:
        curve = train_incremental(net, x, y, 30, rng, rate=0.05)
    assert curve[-1] < 0.05 * start
    assert curve[-1] < 0.01 * np.var(y) + 1e-3


def test_a_diverging_incremental_run_says_to_lower_the_rate():
    x, y = synthetic()
    net = Network.initial(3, 3, np.random.default_rng(1))
    with pytest.raises(ConfigError, match=r"diverged.*lower --learning-rate"):
        train_incremental(net, 50.0 * x, 50.0 * y, 5, np.random.default_rng(1), rate=5.0)


def test_gradients_match_finite_differences():
    x, y = synthetic(50)
    net = Network.initial(3, 3, np.random.default_rng(2))
    g1, g2 = net.gradients(x, y)
    eps = 1e-6
    net.w1[1, 2] += eps
    up = net.mse(x, y) / 2
    net.w1[1, 2] -= 2 * eps
    down = net.mse(x, y) / 2
    net.w1[1, 2] += eps
    assert g1[1, 2] == pytest.approx((up - down) / (2 * eps), rel=1e-4)
    assert g2.shape == (4,)


def test_both_input_sets_beat_motor_only_and_sensors_only(walk_logs):
    data = load_dataset(walk_logs)
    mse = {inputs: train(data, inputs=inputs, epochs=400, restarts=1).test_mse
           for inputs in ("motor", "sensors", "both")}
    assert mse["both"] < mse["motor"] and mse["both"] < mse["sensors"], mse
    assert mse["both"] < 0.5 * np.var(data.y)


def test_train_im_writes_weights_the_pipeline_loads(walk_logs, tmp_path, capsys):
    out = tmp_path / "im" / "trained.yaml"
    args = ["train-im", *map(str, walk_logs), "--epochs", "50", "--restarts", "1",
            "--out", str(out), "--plot", str(tmp_path / "curve.png")]
    assert main(args) == 2  # the folder is not there, and is not made as a side effect
    assert "does not exist" in capsys.readouterr().err and not out.parent.exists()
    out.parent.mkdir()
    code = main(args)
    assert code == 0
    weights = load_im(out)
    assert weights.name == "trained" and len(weights.hidden) == 3
    assert yaml.safe_load(out.read_text())["training"]["epochs"] == 50
    assert np.isfinite(forward(weights, (0.5,) * 12))
    assert (tmp_path / "curve.png").stat().st_size > 5000
    assert "held-out MSE" in capsys.readouterr().out


def test_dataset_columns_pick_the_inputs():
    data = Dataset(np.arange(24.0).reshape(2, 12), np.zeros(2), np.zeros(2))
    assert data.columns(["lhip", "em_lhip"]).tolist() == [[8.0, 0.0], [20.0, 12.0]]


def test_center_bias_leaves_no_mean_residual_on_the_training_walks(walk_logs):
    data = load_dataset(walk_logs)
    train_logs = data.groups != data.groups.max()  # the last log is held out
    x, y = data.x[train_logs], data.y[train_logs]
    kwargs = {"method": "incremental", "epochs": 2, "restarts": 1, "max_patterns": 1500}
    plain = train(data, **kwargs)
    centred = train(data, center_bias=True, **kwargs)
    offset = float(np.mean(y - plain.network.forward(x)[2]))
    assert abs(offset) > 1e-3  # a short incremental run leaves an offset ...
    assert abs(np.mean(y - centred.network.forward(x)[2])) < 1e-12  # ... centring removes it
    assert centred.bias_shift == pytest.approx(offset, abs=1e-15)
    np.testing.assert_array_equal(centred.network.w1, plain.network.w1)  # only the bias moved
    assert centred.train_mse < plain.train_mse


# -- the forward model with memory (train-im --arch tdnn) ------------------------------------

def test_delayed_columns_shift_within_each_log():
    x = np.arange(12 * 5, dtype=float).reshape(5, 12)  # patterns 0-2 from log 0, 3-4 from 1
    data = Dataset(x, np.zeros(5), np.array([0, 0, 0, 1, 1]))
    cols = data.columns(["em_lhip", "em_lhip@1", "rknee@2"])
    assert cols[:, 0].tolist() == x[:, 0].tolist()
    assert cols[:, 1].tolist() == [x[0, 0], x[0, 0], x[1, 0], x[3, 0], x[3, 0]]
    assert cols[:, 2].tolist() == [x[0, 11], x[0, 11], x[0, 11], x[3, 11], x[3, 11]]


def test_the_pipeline_feeds_a_delayed_input_what_it_was_d_ticks_ago():
    from runbot_hw.controller.stages.internal_model import IMWeights, InputBuilder
    from runbot_hw.controller.stages.leg_controller import LegOutputs

    im = IMWeights("d", ("em_lhip", "em_lhip@2"), ((0.0, 0.0, 0.0),), (0.0, 0.0))
    build = InputBuilder(im)
    assert build.max_delay == 2
    history: tuple[float, ...] = ()
    seen = []
    for u in (0.1, 0.2, 0.3, 0.4):
        zero = (0.0,) * 4
        leg = LegOutputs((u, 0.0, 0.0, 0.0), zero, zero, zero, zero, (True, False))
        x, history = build.with_history(leg, (0.0,) * 4, history)
        seen.append(x)
    assert seen == [(0.1, 0.1), (0.2, 0.1), (0.3, 0.1), (0.4, 0.2)]


@pytest.mark.parametrize("name", ["em_lhip@0", "em_lhip@x", "em_lhip@251", "hip@3"])
def test_a_bad_delayed_input_name_is_refused_by_name(tmp_path, name):
    from runbot_hw.config.shipped_files import SHIPPED

    data = yaml.safe_load((SHIPPED / "calibration" / "im" / "sim-level.yaml").read_text())
    data["inputs"][-1] = name
    path = tmp_path / "im.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="inputs"):
        load_im(path)


def test_train_im_tdnn_runs_in_the_pipeline_and_replays(walk_logs, tmp_path, capsys):
    out = tmp_path / "tdnn.yaml"
    assert main(["-q", "train-im", *map(str, walk_logs), "-o", str(out), "--arch", "tdnn",
                 "--delays", "3,7", "--epochs", "20", "--restarts", "1"]) == 0
    im = load_im(out)
    assert len(im.inputs) == 36 and im.inputs[12] == "em_lhip@3" and im.inputs[-1] == "rknee@7"
    assert main(["-q", "sim", "--im", str(out), "--w", "0.05", "--duration", "2",
                 "--log-dir", str(tmp_path / "run")]) == 0
    (log,) = (tmp_path / "run").glob("*.mcap")
    assert main(["-q", "replay", str(log), "--check"]) == 0
    net = tmp_path / "tdnn.net"
    assert main(["-q", "im", "export", str(out), "-o", str(net)]) == 0
    assert "layer_sizes=37 4 2" in net.read_text()
    capsys.readouterr()
    assert main(["train-im", str(walk_logs[0]), "-o", str(tmp_path / "x.yaml"),
                 "--delays", "3"]) == 2
    assert "--delays belongs to --arch tdnn" in capsys.readouterr().err


def test_train_im_reports_the_slope_error_of_a_slope_log(walk_logs, tmp_path, capsys):
    """--slope-log: the mean a_AS − a_IM over the log's last fifth, printed and kept."""
    out = tmp_path / "im.yaml"
    assert main(["train-im", *map(str, walk_logs[:2]), "-o", str(out), "--epochs", "30",
                 "--restarts", "1", "--slope-log", str(walk_logs[2])]) == 0
    printed = capsys.readouterr().out
    kept = yaml.safe_load(out.read_text())["training"]["slope_error_last_fifth"]
    im = load_im(out)
    data = load_dataset(walk_logs[2:])
    errors = data.y - np.array([forward(im, tuple(x)) for x in data.columns(im.inputs)])
    assert kept == pytest.approx(float(np.mean(errors[len(errors) * 4 // 5:])), abs=1e-9)
    assert f"{kept:+.3f}" in printed and "slope error over the last fifth" in printed
    moving = tmp_path / "moving"
    config = replace(load_config(), log_dir=moving, w=0.05)
    moved = run_trial(config, track="level", seed=0, duration_s=3.0,
                      pipeline=build_pipeline(config)).log
    assert main(["train-im", str(walk_logs[0]), "-o", str(tmp_path / "x.yaml"),
                 "--slope-log", str(moved)]) == 2
    assert "the UBC moved" in capsys.readouterr().err


def test_train_im_never_writes_over_its_slope_log(walk_logs, tmp_path, capsys):
    slope = tmp_path / "slope.mcap"
    slope.write_bytes(walk_logs[2].read_bytes())
    before = slope.read_bytes()
    common = ["train-im", str(walk_logs[0]), "--slope-log", str(slope), "--epochs", "2",
              "--restarts", "1"]
    for outputs in (["-o", str(slope)], ["-o", str(tmp_path / "im.yaml"), "--plot", str(slope)]):
        assert main([*common, *outputs]) == 2
        assert "would overwrite the input" in capsys.readouterr().err
    assert slope.read_bytes() == before


def test_fig4_trains_each_input_set_the_same_in_parallel_as_in_one_process(walk_logs):
    from runbot_hw.experiment.executors import ProcessExecutor
    from runbot_hw.experiment.paper import FIG4_INPUTS, fig4

    seen = []
    one = fig4(walk_logs, epochs=4, max_patterns=500)
    two = fig4(walk_logs, epochs=4, max_patterns=500, executor=ProcessExecutor(2),
               progress=lambda label, i, n: seen.append((label, i, n)))
    assert one == two  # bit for bit: each input set's training is seeded
    rows, curves, held_out = one
    assert [r["inputs"] for r in rows] == list(FIG4_INPUTS)
    assert all(len(curves[k]) == 4 and len(held_out[k]) == 4 for k in FIG4_INPUTS)
    assert seen == [("Fig. 4", i, 3) for i in (1, 2, 3)]
    batch = fig4(walk_logs, epochs=4, method="batch")[0]
    assert batch != rows  # the method is passed on, not ignored
