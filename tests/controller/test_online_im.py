"""Online IM learning (stages.internal_model.IMLearning): the update equation, the gate, and
a learning run that replays bit for bit and leaves a loadable IM file."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from runbot_hw.config.run_config import load_im
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.pipeline import PipelineState
from runbot_hw.controller.stages.body_controller import BodyState
from runbot_hw.controller.stages.internal_model import (
    IMLearning,
    IMState,
    ekf_step,
    forward,
    initial_cov,
    learn_step,
)
from runbot_hw.offline.im_training import _incremental_epoch

IM = load_im(SHIPPED / "calibration" / "im" / "sim-level.yaml")


def test_one_learning_step_is_the_offline_trainers_incremental_step():
    x = tuple(np.linspace(-0.8, 0.9, len(IM.inputs)))
    target = 0.7
    mine = learn_step(IM, x, target, 0.05)
    w1 = np.array(IM.hidden)
    w2 = np.array(IM.output)
    _incremental_epoch(w1, w2, IM.steepness_hidden, IM.steepness_output,
                       np.array([[*x, 1.0]]), np.array([target]),
                       np.random.default_rng(0), 0.05)
    assert np.allclose(np.array(mine.hidden), w1, rtol=0, atol=1e-12)
    assert np.allclose(np.array(mine.output), w2, rtol=0, atol=1e-12)
    before = (forward(IM, x) - target) ** 2
    assert (forward(mine, x) - target) ** 2 < before  # a step downhill


def test_the_gate_learns_only_while_the_ubc_is_at_its_zero(tmp_path):
    from runbot_hw.config.run_config import load_config
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.experiment.trial import run_trial

    config = load_config()
    gated = replace(build_pipeline(config), im_learning=IMLearning(rate=0.2, gate_n=0.05))
    run = run_trial(config, track="level", seed=2, duration_s=1.0, log=False, pipeline=gated)
    assert run.im_learned is not None and run.im_learned != gated.im  # learned at N = 1
    # one tick with the UBC far from its zero: the weights carried in the state stay
    from firmware_io.board import open_board

    with open_board("sim://?track=level&seed=2") as board:
        raw = board.read()
    state = PipelineState(im=IMState(0.5, (0.0,) * len(IM.inputs), IM), body=BodyState(2.0))
    _, after = gated.step(raw, state)
    assert after.im.weights is IM
    ungated = replace(gated, im_learning=IMLearning(rate=0.2, gate_n=None))
    _, after = ungated.step(raw, state)
    assert after.im.weights != IM


@pytest.mark.parametrize("method", ["backprop", "ekf"])
def test_a_learning_run_replays_bit_for_bit_and_writes_its_im(tmp_path, capsys, method):
    from runbot_hw.cli import main

    out = tmp_path / "learned.yaml"
    assert main(["-q", "sim", "--learn-im", "--im-method", method, "--duration", "3",
                 "--log-dir", str(tmp_path), "--im-out", str(out)]) == 0
    learned = load_im(out)
    assert learned.name == "learned" and learned.hidden != IM.hidden
    (log,) = tmp_path.glob("*.mcap")
    assert main(["-q", "replay", str(log), "--check"]) == 0
    from runbot_hw.recording.reader import read_log
    from runbot_hw.recording.schemas import IM_TOPIC

    logged = read_log(log, {IM_TOPIC}).topic(IM_TOPIC)
    assert [m["tick"] for m in logged] == [0, 250, 500]  # 3 s at 250 Hz
    assert len(logged[-1]["hidden"]) == 3 and len(logged[-1]["hidden"][0]) == 13
    assert logged[0]["hidden"] != logged[-1]["hidden"]  # it learned in between
    assert main(["sim", "--duration", "1", "--no-log", "--im-out", str(tmp_path / "x.yaml")]) \
        == 2
    assert "add --learn-im" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["sim", "--learn-im", "--im-gate", "sometimes"])


def test_the_daemon_learns_with_the_configs_settings_and_writes_the_im(tmp_path):
    from runbot_hw.cli import main
    from runbot_hw.config.run_config import load_config

    config = tmp_path / "learn.yaml"
    shipped = (SHIPPED / "config" / "mock.yaml").read_text()
    config.write_text(shipped + "im_learning:\n  enabled: true\n  rate: 0.01\n  gate_n: null\n")
    loaded = load_config(config)
    assert loaded.learn_im and loaded.im_rate == 0.01 and loaded.im_gate_n is None
    config.write_text(shipped + "im_learning:\n  enabled: true\n")  # the defaults
    defaults = load_config(config)
    assert defaults.learn_im and (defaults.im_rate, defaults.im_gate_n) == (0.002, 0.05)
    assert defaults.im_method == "backprop"
    config.write_text(shipped + "im_learning:\n  enabled: true\n  method: ekf\n  r: 0.05\n")
    ekf = load_config(config)
    assert (ekf.im_method, ekf.im_p0, ekf.im_r, ekf.im_q) == ("ekf", 1.0, 0.05, 1e-6)
    config.write_text(shipped + "im_learning:\n  enabled: true\n  rate: 0.01\n  gate_n: null\n")
    out = tmp_path / "run-learned.yaml"
    assert main(["-q", "run", "--config", str(config), "--duration", "1", "--no-socket",
                 "--log-dir", str(tmp_path), "--im-out", str(out)]) == 0
    assert load_im(out).hidden != load_im(loaded.im).hidden


def test_one_ekf_step_moves_the_weights_along_the_outputs_gradient():
    """With a tiny covariance the EKF step is (p0/r)·e·∇y: checked against finite differences
    of forward(), which checks the Jacobian; the covariance shrinks along that gradient."""
    x = tuple(np.linspace(-0.8, 0.9, len(IM.inputs)))
    learning = IMLearning(method="ekf", p0=1e-6, r=1.0, q=0.0)
    cov = initial_cov(IM, learning)
    target = forward(IM, x) + 0.3
    learned, new_cov = ekf_step(IM, cov, x, target, learning)
    flat = [*(w for row in IM.hidden for w in row), *IM.output]
    moved = [*(w for row in learned.hidden for w in row), *learned.output]

    def y_at(k: int, dw: float) -> float:
        values = list(flat)
        values[k] += dw
        n = len(IM.inputs) + 1
        rows = tuple(tuple(values[i * n:(i + 1) * n]) for i in range(len(IM.hidden)))
        return forward(replace(IM, hidden=rows, output=tuple(values[n * len(IM.hidden):])), x)

    grad = np.array([(y_at(k, 1e-6) - y_at(k, -1e-6)) / 2e-6 for k in range(len(flat))])
    step = np.array(moved) - np.array(flat)
    expected = 1e-6 * 0.3 * grad / (1e-6 * grad @ grad + 1.0)
    assert np.allclose(step, expected, rtol=1e-5, atol=1e-13)
    assert np.allclose(new_cov, new_cov.T)
    assert grad @ new_cov @ grad < grad @ cov @ grad
    # a full step from a wide prior closes most of the gap at once
    wide = IMLearning(method="ekf", p0=1.0, r=0.02, q=0.0)
    again, _ = ekf_step(IM, initial_cov(IM, wide), x, target, wide)
    assert abs(forward(again, x) - target) < 0.2 * 0.3


@pytest.mark.parametrize(("section", "message"), [
    ("im_learning:\n  method: newton\n", "im_learning.method"),
    ("im_learning:\n  method: ekf\n  p0: 0\n", "im_learning.p0"),
    ("im_learning:\n  rate: -1\n", "im_learning.rate"),
    ("im_learning:\n  enabled: 1\n", "im_learning.enabled"),
    ("im_learning:\n  gate: 0.1\n", "im_learning.gate"),
    ("im_learning: 3\n", "im_learning")])
def test_bad_im_learning_sections_are_named(tmp_path, section, message):
    from runbot_hw.config.run_config import load_config
    from runbot_hw.errors import ConfigError

    config = tmp_path / "bad.yaml"
    config.write_text((SHIPPED / "config" / "mock.yaml").read_text() + section)
    with pytest.raises(ConfigError, match=message):
        load_config(config)


def test_a_diverging_rate_never_reaches_the_outputs():
    """A learning rate far too high would overflow the weights; the step that would make the
    prediction non-finite is not taken, so a_IM and the UBC stay finite."""
    import math

    from runbot_hw.config.run_config import load_config
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.experiment.trial import run_trial

    config = load_config()
    wild = replace(build_pipeline(config).with_w(0.05),
                   im_learning=IMLearning(rate=10.0, gate_n=None))
    # the UBC held at its zero, so the wild commands the controller computes cannot tip the
    # robot: the walk may end only by a fault
    run = run_trial(config, track="level", seed=0, duration_s=4.0, log=False, pipeline=wild,
                    board_options={"lean_deg": 53.6})
    assert all(math.isfinite(v) for v in run.series.a_im)
    assert all(math.isfinite(v) for v in run.series.ubc_deg)
    assert len(run.series.a_im) == 1000  # no fault ended the walk early


@pytest.mark.parametrize(("bad", "message"), [
    ({"enabled": True, "rate": float("nan"), "gate_n": 0.05}, "im_learning.rate"),
    ({"enabled": True, "rate": 0.01, "gate_n": -1.0}, "im_learning.gate_n"),
    ({"enabled": "yes", "rate": 0.01}, "im_learning.enabled"),
    ({"enabled": True, "rate": 0.01, "speed": 3}, "im_learning.speed"),
    ("fast", "im_learning")])
def test_a_log_with_bad_learning_settings_is_refused_by_name(tmp_path, bad, message):
    from runbot_hw.cli import main
    from runbot_hw.errors import LogError
    from runbot_hw.offline.replay import pipeline_from_log
    from runbot_hw.recording.reader import read_log

    assert main(["-q", "sim", "--learn-im", "--duration", "0.2", "--log-dir",
                 str(tmp_path)]) == 0
    (path,) = tmp_path.glob("*.mcap")
    log = read_log(path, set())
    assert pipeline_from_log(log, str(path)).im_learning == IMLearning(0.002, 0.05)
    log.metadata["im_learning"] = bad
    with pytest.raises(LogError, match=message):
        pipeline_from_log(log, str(path))


def test_im_out_never_overwrites_the_im_it_learns_from(tmp_path, capsys):
    from runbot_hw.cli import main

    im = tmp_path / "start.yaml"
    im.write_bytes((SHIPPED / "calibration" / "im" / "sim-level.yaml").read_bytes())
    before = im.read_bytes()
    assert main(["sim", "--learn-im", "--duration", "0.2", "--no-log", "--im", str(im),
                 "--im-out", str(im)]) == 2
    assert "would overwrite the input" in capsys.readouterr().err
    assert im.read_bytes() == before
