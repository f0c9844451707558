"""Offline replay: bit-exact on unchanged settings, a visible difference on changed ones."""

import csv
from dataclasses import replace

import pytest
from project import PROJECT_ROOT

from runbot_hw.cli import EXIT_FAULT, main
from runbot_hw.config.run_config import load_config
from runbot_hw.errors import LogError
from runbot_hw.experiment.trial import run_trial
from runbot_hw.offline.replay import replay
from runbot_hw.recording.reader import read_log, recover
from runbot_hw.recording.schemas import TICK_TOPIC

GOLDEN = PROJECT_ROOT / "tests" / "data" / "golden-sim-track1.mcap"


def test_golden_log_replays_bit_for_bit():
    result, pipeline, log = replay(GOLDEN)
    assert result.ticks == 300
    assert result.identical, (result.first_diff_tick, result.first_diff)
    assert pipeline.w == 0.05 and pipeline.im.name == "sim-level"
    ticks = log.topic(TICK_TOPIC)
    assert [r.n_ubc for r in result.records] == [t.n_ubc for t in ticks]
    assert len({t.n_ubc for t in ticks}) > 100  # the body controller was working


def test_changed_w_shows_where_it_differs(capsys):
    result, _, _ = replay(GOLDEN, w=0.2)
    assert not result.identical and result.first_diff.startswith("n_ubc")
    assert main(["replay", str(GOLDEN), "--w", "0.2", "--check"]) == EXIT_FAULT
    assert main(["replay", str(GOLDEN), "--check"]) == 0
    assert "identical to the log, bit for bit" in capsys.readouterr().out


def test_a_fresh_sim_log_replays_and_a_tiny_w_change_shows(tmp_path):
    # recorded now with the body controller on; w changed in the 4th digit already differs
    config = replace(load_config(), log_dir=tmp_path)
    from runbot_hw.daemon.assembly import build_pipeline

    pipeline = build_pipeline(config).with_w(0.05)
    run = run_trial(config, track="level", seed=1, duration_s=1.0, pipeline=pipeline)
    log = read_log(run.log)
    assert log.metadata["controller"]["w"] == 0.05
    result, _, _ = replay(run.log)
    assert result.identical
    result, _, _ = replay(run.log, w=0.0501)
    assert result.first_diff_tick is not None


def test_replay_outputs(tmp_path, capsys):
    out_csv, out_png, out_log = tmp_path / "r.csv", tmp_path / "r.png", tmp_path / "r.mcap"
    code = main(["replay", str(GOLDEN), "--csv", str(out_csv), "--plot", str(out_png),
                 "--out", str(out_log)])
    assert code == 0
    rows = list(csv.DictReader(out_csv.open()))
    assert len(rows) == 300 and float(rows[-1]["n_ubc"]) > 0
    assert out_png.stat().st_size > 10_000
    again, _, _ = replay(out_log)  # a replayed log is itself a replayable log
    assert again.identical


def test_replay_refuses_a_log_without_metadata(tmp_path):
    from runbot_hw.recording.writer import Recorder

    with Recorder(tmp_path / "bare.mcap") as rec:
        rec.event("start", "nothing")
    with pytest.raises(LogError, match="no /runbot/tick"):
        replay(tmp_path / "bare.mcap")


def test_reader_process_and_one_process_replay_alike(tmp_path):
    forked, _, log_f = replay(GOLDEN, prefetch=True, with_truth=True)
    inline, _, log_i = replay(GOLDEN, prefetch=False, with_truth=True)
    assert forked.identical and inline.identical
    assert forked.records == inline.records and len(forked.records) == 300
    assert forked.sections == inline.sections and "I" in forked.sections
    assert log_f.metadata == log_i.metadata
    # an unfinished file is refused (replay never vouches for part of a run); once
    # recovered, its prefix replays as the whole log did
    cut = tmp_path / "cut.mcap"
    data = GOLDEN.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    for prefetch in (True, False):
        with pytest.raises(LogError, match=r"unfinished.*log recover"):
            replay(cut, prefetch=prefetch)
    recovered = recover(cut, tmp_path / "fixed.mcap")
    assert recovered.status == "unfinished" and recovered.messages > 0
    partial, _, log_c = replay(recovered.out, prefetch=True)
    assert log_c.complete and 0 < partial.ticks < 300 and partial.identical
    assert partial.records == forked.records[: partial.ticks]


def test_a_reader_process_left_early_ends_by_itself(pipeline, tmp_path):
    import multiprocessing

    from firmware_io.mock import MockBoard
    from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
    from runbot_hw.recording.reader import prefetched_messages
    from runbot_hw.recording.writer import Recorder

    path = tmp_path / "big.mcap"  # ~ 6 MB of messages: more than the pipe holds
    with Recorder(path, queue_size=5000) as recorder:
        ControlLoop(MockBoard(lockstep=True).open(), pipeline, recorder, LockstepPacer(),
                    max_ticks=3000).run()
    stream = prefetched_messages(path, {TICK_TOPIC}, batch=8)
    next(stream)
    (child,) = [p for p in multiprocessing.active_children() if p.name == "mcap-reader"]
    stream.close()  # the consumer stops reading: the child's next send fails, and it exits
    assert child.exitcode == 0  # not killed after the 5 s grace


def test_a_start_lean_is_held_at_w0_logged_and_replayed(tmp_path):
    """``ubc_start_deg``: with w = 0 the UBC is commanded there on every tick; the log says
    where it started, and replay starts there too (bit for bit)."""
    from runbot_hw.daemon.assembly import build_pipeline

    config = replace(load_config(), log_dir=tmp_path, ubc_start_deg=90.0)
    pipeline = build_pipeline(config).with_w(0.0)
    assert pipeline.with_w(0.05).n_start == pipeline.n_start > 1.0
    run = run_trial(config, track="level", seed=1, duration_s=1.0, pipeline=pipeline)
    log = read_log(run.log)
    ticks = log.topic(TICK_TOPIC)
    assert len(ticks) == 250 and all(abs(t["ubc_deg"] - 90.0) < 1e-9 for t in ticks)
    assert log.metadata["controller"]["n_start"] == pipeline.n_start
    result, replayed, _ = replay(run.log)
    assert result.identical and replayed.n_start == pipeline.n_start


def test_the_start_lean_is_checked_against_the_robot_and_the_log(tmp_path):
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.errors import ConfigError
    from runbot_hw.offline.replay import pipeline_from_log
    from runbot_hw.recording.reader import LogContents

    with pytest.raises(ConfigError, match=r"ubc_start_deg 170 \(the config's, or "
                                          r"--ubc-start-deg\) is outside the UBC's 19–157\.4°"):
        build_pipeline(replace(load_config(), ubc_start_deg=170.0))
    metadata = read_log(GOLDEN).metadata
    assert pipeline_from_log(LogContents(metadata=metadata), "g.mcap").n_start == 1.0  # older
    for bad in (float("nan"), 4.5, "1", True):
        md = {**metadata, "controller": {**metadata["controller"], "n_start": bad}}
        with pytest.raises(LogError, match=r"g\.mcap: .*controller\.n_start"):
            pipeline_from_log(LogContents(metadata=md), "g.mcap")
