"""ICO learning of the UBC weight (runbot_hw.controller.stages.ico): the update equations."""

from __future__ import annotations

import math

import pytest

from runbot_hw.controller.stages.ico import IcoSettings, ico_update, predictive_signal, reflex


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


# -- inside a trial -------------------------------------------------------------------------


def test_a_near_fall_raises_w_once_by_mu_times_the_errors_size_then_rearms():
    from runbot_hw.controller.stages.ico import IcoOnline, IcoState, ico_tick

    s = IcoOnline(mu=0.5, theta=0.3, reflex_tau_s=0.004, tau_s=0.004, rearm=0.02,
                  rate_hz=250.0)  # tau = dt: each filter moves halfway per tick
    w, st = ico_tick(0.2, -0.08, 0.01, IcoState(), s)
    assert w == 0.01 and st.reflex == pytest.approx(0.1) and st.x1 == pytest.approx(-0.04)
    w, st = ico_tick(0.9, -0.08, w, st, s)  # reflex 0.5 > theta: fires, by |x1| = 0.06
    assert w == pytest.approx(0.01 + 0.5 * 0.06) and not st.armed
    w2, st2 = ico_tick(0.9, -0.08, w, st, s)  # still above: no second update
    assert w2 == w and not st2.armed
    st3 = IcoState(x1=0.0, reflex=0.29, armed=False)
    _, st3 = ico_tick(0.29, 0.0, w, st3, s)  # 0.29 is not below theta - rearm
    assert not st3.armed
    _, st3 = ico_tick(0.2, 0.0, w, st3, s)  # 0.245 is: armed again
    assert st3.armed
    w_top, _ = ico_tick(1.0, 1.0, 0.19, IcoState(x1=1.0, reflex=1.0), s)
    assert w_top == 0.2  # never beyond w_max
    assert ico_tick(float("nan"), 0.1, 0.05, st, s) == (0.05, st)
    assert ico_tick(0.9, float("inf"), 0.05, st, s) == (0.05, st)
    with pytest.raises(ValueError, match="w_learning: theta"):
        IcoOnline(theta=2.0)


def test_learning_w_inside_a_run_is_logged_and_replays_bit_for_bit(tmp_path, capsys):
    import json

    from runbot_hw.cli import main
    from runbot_hw.errors import LogError
    from runbot_hw.offline.replay import pipeline_from_log
    from runbot_hw.recording.reader import read_log
    from runbot_hw.recording.schemas import EVENT_TOPIC

    # Seed 6: one of the 5 in 20 that learn in time on the bounded floor (docs/experiments.md,
    # "Inside a trial"); seed 1 climbed on the tiled floor before it. Without learning every
    # seed falls.
    assert main(["-q", "sim", "--track", "1", "--seed", "6", "--w", "0", "--learn-w",
                 "--json", "--log-dir", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reached_end"] and out["w_learned"] > 0.05
    (log,) = tmp_path.glob("*.mcap")
    contents = read_log(log, {EVENT_TOPIC})
    steps = [e for e in contents.topic(EVENT_TOPIC) if e["kind"] == "w"]
    assert steps and steps[-1]["data"]["w"] == out["w_learned"]
    assert pipeline_from_log(contents, str(log)).w_learning is not None
    assert main(["-q", "replay", str(log), "--check"]) == 0
    contents.metadata["w_learning"] = {**contents.metadata["w_learning"], "theta": 7}
    with pytest.raises(LogError, match=r"w_learning\.theta"):
        pipeline_from_log(contents, str(log))


def test_the_config_section_is_read_and_checked_by_name(tmp_path):
    from runbot_hw.config.run_config import load_config
    from runbot_hw.config.shipped_files import SHIPPED
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.errors import ConfigError

    shipped = (SHIPPED / "config" / "mock.yaml").read_text()
    path = tmp_path / "c.yaml"
    path.write_text(shipped + "w_learning:\n  enabled: true\n  mu: 0.5\n")
    config = load_config(path)
    pipeline = build_pipeline(config)
    assert config.learn_w and pipeline.w_learning is not None
    assert pipeline.w_learning.mu == 0.5 and pipeline.w_learning.rate_hz == config.rate_hz
    for bad, key in (("  theta: -1\n", r"w_learning\.theta"),
                     ("  speed: 1\n", r"w_learning\.speed"), ("  mu: .nan\n", r"w_learning\.mu")):
        path.write_text(shipped + "w_learning:\n  enabled: true\n" + bad)
        with pytest.raises(ConfigError, match=key):
            load_config(path)


def test_set_w_takes_over_from_the_learned_w_and_learning_goes_on_from_it():
    from dataclasses import replace

    from firmware_io.board import open_board
    from runbot_hw.config.run_config import load_config
    from runbot_hw.controller.stages.ico import IcoOnline
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer

    pipeline = replace(build_pipeline(load_config()).with_w(0.0), w_learning=IcoOnline())
    board = open_board("sim://?track=1&seed=0", rate_hz=250.0).open()
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=2500)
    loop.run()  # 10 s up track #1: near-falls on the slope
    learned = loop.state.w
    assert learned is not None and learned > 0.0
    loop.submit("set_w", 0.01)
    loop.max_ticks += 1
    loop.run()
    assert loop.pipeline.w == 0.01 and loop.state.w is not None and loop.state.w < learned
    board.close()
