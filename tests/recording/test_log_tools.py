"""The log tools (`runbot log info/cat/export/merge/recover`) and every reader on any valid
MCAP file: the variants the specification allows, written by the mcap library's own writer."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from hostile import run_cli
from mcap.writer import CompressionType, IndexType, Writer
from project import PROJECT_ROOT

from runbot_hw.offline.replay import replay
from runbot_hw.recording.reader import describe, read_log, recover
from runbot_hw.recording.schemas import TICK_TOPIC
from runbot_hw.recording.writer import Recorder

GOLDEN = PROJECT_ROOT / "tests" / "data" / "golden-sim-track1.mcap"

VARIANTS = {
    "chunked, everything": {},
    "unchunked": {"use_chunking": False},
    "no indexes": {"index_types": IndexType.NONE},
    "no summary offsets, no statistics": {"use_summary_offsets": False,
                                          "use_statistics": False},
    "no repeated schemas or channels": {"repeat_channels": False, "repeat_schemas": False},
    "uncompressed chunks": {"compression": CompressionType.NONE},
    "lz4 chunks": {"compression": CompressionType.LZ4},
    "tiny chunks": {"chunk_size": 64},
    "no CRCs": {"enable_crcs": False},
    "data CRC": {"enable_data_crcs": True},
}


def write_variant(path: Path, ticks: list[bytes], **options) -> None:
    """Our tick messages plus a schemaless protobuf channel, metadata and an attachment,
    through the mcap library's writer with ``options``."""
    with path.open("wb") as f:
        w = Writer(f, **options)
        w.start(profile="", library="another tool")
        schema = w.register_schema("runbot.Tick", "jsonschema", b"{}")
        tick = w.register_channel(TICK_TOPIC, "json", schema)
        blob = w.register_channel("/camera/raw", "protobuf", 0)
        for i, data in enumerate(ticks):
            w.add_message(tick, 1_000_000 * i, data, 4_000_000 * i, i)
            if i % 10 == 0:
                w.add_message(blob, 1_000_000 * i, bytes([0, 255, i % 256]), 0, i)
        w.add_attachment(5, 5, "notes.txt", "text/plain", b"hello")
        w.add_metadata("operator", {"name": "someone"})
        w.finish()


@pytest.fixture(scope="module")
def golden_ticks() -> tuple[list[bytes], dict]:
    log = read_log(GOLDEN, {TICK_TOPIC}, {TICK_TOPIC: bytes})
    return log.topic(TICK_TOPIC), log.metadata


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_reader_reads_every_variant(tmp_path, capsys, golden_ticks, variant):
    ticks, _ = golden_ticks
    path = tmp_path / "v.mcap"
    write_variant(path, ticks, **VARIANTS[variant])
    log = read_log(path, strict=True)
    assert log.complete and log.topic(TICK_TOPIC) == [json.loads(t) for t in ticks]
    assert len(log.topic("/camera/raw")) == 30  # schemaless, not JSON: kept as it came
    info = describe(path)
    assert info["status"] == "complete" and info["runbot_log"]
    assert info["topics"][TICK_TOPIC]["messages"] == 300
    assert info["topics"]["/camera/raw"]["schema"] is None
    assert info["attachments"][0]["name"] == "notes.txt" and info["metadata"] == ["operator"]
    assert info["chunks"] == (0 if variant == "unchunked" else info["chunks"])
    code, err = run_cli(capsys, "log", "info", str(path))
    assert code == 0, err
    result = recover(path, tmp_path / "r.mcap")
    assert result.status == "complete" and result.messages == 330
    assert read_log(result.out).topic(TICK_TOPIC) == log.topic(TICK_TOPIC)
    from runbot_hw.cli import main

    assert main(["log", "cat", str(path), "--topics", TICK_TOPIC, "--fields", "tick"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(line)["data"]["tick"] for line in lines] == list(range(300))
    assert main(["log", "cat", str(path), "--topics", "/camera/raw"]) == 0
    first = json.loads(capsys.readouterr().out.splitlines()[0])
    assert first["data_base64"] == "AP8A"  # bytes 0, 255, 0: not JSON, so base64
    # not ours: no settings to replay with; a clear error, not damage
    code, err = run_cli(capsys, "replay", str(path))
    assert code == 3 and "lacks metadata" in err
    code, err = run_cli(capsys, "train-im", str(path), "--out", str(tmp_path / "im.yaml"))
    assert code in (2, 3) and "damaged" not in err and "unfinished" not in err


def test_a_foreign_copy_with_our_metadata_replays_bit_for_bit(tmp_path, golden_ticks):
    ticks, metadata = golden_ticks
    path = tmp_path / "copy.mcap"
    with path.open("wb") as f:
        w = Writer(f, use_chunking=False, index_types=IndexType.NONE)
        w.start(profile="", library="another tool")
        for name, value in metadata.items():
            w.add_metadata(name, {"json": json.dumps(value)})
        channel = w.register_channel(TICK_TOPIC, "json", 0)
        for i, data in enumerate(ticks):
            w.add_message(channel, i, data, i, i)
        w.finish()
    for prefetch in (True, False):
        result, _, _ = replay(path, prefetch=prefetch)
        assert result.identical and result.ticks == 300


def test_log_info_table_and_json(capsys):
    from runbot_hw.cli import main

    assert main(["log", "info", str(GOLDEN)]) == 0
    table = capsys.readouterr().out
    for text in ("duration:", "chunks:      12 (zstd", "/runbot/tick", "runbot.Tick",
                 "attachments: runbot.yaml", "metadata:    config", "outcome:", "faults:"):
        assert text in table, text
    assert main(["log", "info", str(GOLDEN), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["topics"]["/runbot/tick"]["messages"] == 300
    assert info["compression"] == ["zstd"] and info["chunks"] == 12
    assert info["start_ns"] < info["end_ns"]


def test_log_cat_json_lines_with_window_and_fields(capsys):
    from runbot_hw.cli import main

    assert main(["log", "cat", str(GOLDEN), "--topics", TICK_TOPIC, "--clock", "publish",
                 "--start", "0.5", "--end", "0.6", "--fields", "tick,command.ubc_pulse_us"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["data"]["tick"] for r in rows] == list(range(125, 150))
    assert set(rows[0]["data"]) == {"tick", "command.ubc_pulse_us"}
    assert rows[0]["topic"] == TICK_TOPIC and rows[0]["publish_time"] == 500_000_000


def test_log_export_csv_for_pandas(tmp_path, capsys):
    from runbot_hw.cli import main

    out = tmp_path / "ticks.csv"
    assert main(["log", "export", str(GOLDEN), "-o", str(out), "--fields",
                 "tick,a_as,sensors.angles_deg.lhip"]) == 0
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 300
    assert list(rows[0]) == ["log_time_ns", "publish_time_ns", "t_s", "tick", "a_as",
                             "sensors.angles_deg.lhip"]
    assert rows[10]["tick"] == "10" and float(rows[10]["sensors.angles_deg.lhip"]) > 50
    assert main(["log", "export", str(GOLDEN), "-o", str(GOLDEN)]) == 2  # never the input


def test_log_merge_joins_a_rotated_run(tmp_path, capsys, pipeline_and_records):
    from runbot_hw.cli import main

    records = pipeline_and_records
    rec = Recorder(tmp_path / "run.mcap", {"config": {"rate_hz": 250}}, rotate_bytes=40_000)
    for i, r in enumerate(records):
        rec.tick(i, r, {})
    rec.close()
    parts = rec.paths
    assert len(parts) >= 3
    out = tmp_path / "merged.mcap"
    assert main(["log", "merge", *map(str, parts), "-o", str(out)]) == 0
    merged = read_log(out, strict=True)
    assert [t["tick"] for t in merged.topic(TICK_TOPIC)] == list(range(len(records)))
    assert "log_part" not in merged.metadata and merged.metadata["config"]["rate_hz"] == 250
    code, err = run_cli(capsys, "log", "merge", str(parts[0]), str(parts[1]), "-o",
                        str(parts[1]))
    assert code == 2 and "one of the parts" in err


@pytest.fixture
def pipeline_and_records(mock_records):
    return mock_records(1500)


def test_every_option_and_positional_has_help():
    import argparse

    from runbot_hw.cli import parser

    missing = []

    def walk(p: argparse.ArgumentParser, name: str) -> None:
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(sub, f"{name} {sub_name}")
            elif not isinstance(action, argparse._HelpAction) and not action.help:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")

    walk(parser(), "runbot")
    assert not missing, missing


def test_flag_names_mean_one_thing():
    """Outputs are -o/--out, learning rates are not --rate, PNGs are --plot."""
    import argparse

    from runbot_hw.cli import parser

    seen: dict[str, set[str]] = {}

    def walk(p: argparse.ArgumentParser, name: str) -> None:
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(sub, f"{name} {sub_name}")
            for flag in action.option_strings:
                seen.setdefault(flag, set()).add(f"{name}: {action.metavar or action.dest}")
                if flag == "-o":
                    assert "--out" in action.option_strings, name
                if flag == "--rate":
                    assert action.metavar == "HZ", name
                if flag == "--plot":
                    assert action.metavar == "PNG", name

    walk(parser(), "runbot")
    assert "--fann" not in seen and "--curve" not in seen and "--learning-rate" in seen


def test_progress_is_drawn_only_on_a_terminal(capsys):
    import io

    from runbot_hw.progress import Progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    pipe, tty = io.StringIO(), Tty()
    for stream in (pipe, tty):
        bar = Progress("work", stream, every_s=0.0)
        for i in range(1, 11):
            bar.update(i, 10, f"step {i}")
    assert pipe.getvalue() == ""
    assert tty.getvalue().count("\r") == 10 and tty.getvalue().endswith("10/10 step 10\n")


def test_messages_reach_the_journal_with_their_level(monkeypatch, capfd):
    import logging
    import os
    import sys

    from runbot_hw.cli.common import setup_logging

    st = os.fstat(sys.stderr.fileno())
    monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
    setup_logging(0)
    logging.getLogger("runbot").error("disk on fire")
    logging.getLogger("runbot_hw.daemon.process").info("started")
    logging.getLogger("runbot").debug("hidden")
    err = capfd.readouterr().err
    assert "<3>runbot: error: disk on fire" in err and "<6>runbot: started" in err
    assert "hidden" not in err
    monkeypatch.delenv("JOURNAL_STREAM")
    setup_logging(-1)
    logging.getLogger("runbot").info("quiet")
    logging.getLogger("runbot").warning("loud")
    err = capfd.readouterr().err
    assert "quiet" not in err and "runbot: warning: loud" in err


def test_replay_window_and_overlay(tmp_path, capsys):
    from runbot_hw.cli import main

    out = tmp_path / "part.mcap"
    csv_path = tmp_path / "part.csv"
    plot = tmp_path / "fig9.png"
    assert main(["replay", str(GOLDEN), "--w", "0.2", "--start", "0.4", "--end", "0.8",
                 "--csv", str(csv_path), "--plot", str(plot), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "changed settings" in printed and "N_UBC at 0.80 s" in printed
    with csv_path.open() as f:
        ticks = [int(r["tick"]) for r in csv.DictReader(f)]
    assert ticks == list(range(100, 200))
    assert [t["tick"] for t in read_log(out).topic(TICK_TOPIC)] == list(range(100, 200))
    assert plot.stat().st_size > 20_000
    code, err = run_cli(capsys, "replay", str(GOLDEN), "--start", "5")
    assert code == 2 and "past the log's end" in err


def test_export_columns_that_appear_late_go_last_and_earlier_rows_are_padded(tmp_path):
    from runbot_hw.cli.log import CsvRows

    rows = CsvRows(tmp_path / "x.csv")
    rows.add({"a": 1, "b": 2})
    rows.add({"b": 3, "c": "x,y\nz"})  # a new column, and a value CSV must quote
    rows.add({"a": 5})
    out = rows.finish()
    with out.open(newline="") as f:
        assert list(csv.reader(f)) == [["a", "b", "c"], ["1", "2", ""], ["", "3", "x,y\nz"],
                                       ["5", "", ""]]
    same = CsvRows(tmp_path / "y.csv")
    same.add({"a": 1})
    same.add({"a": 2})
    assert same.finish() == tmp_path / "y.csv"  # no new column: written once, not twice


def long_log(path: Path, pipeline, ticks: int) -> None:
    from firmware_io.mock import MockBoard
    from runbot_hw.daemon.assembly import pipeline_metadata
    from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer

    metadata = {"config": {"rate_hz": 250}, **pipeline_metadata(pipeline)}
    with Recorder(path, metadata, block=True) as recorder:
        ControlLoop(MockBoard(lockstep=True).open(), pipeline, recorder, LockstepPacer(),
                    max_ticks=ticks).run()


def test_export_and_replay_memory_does_not_grow_with_the_log(tmp_path, capsys, pipeline):
    import tracemalloc

    from runbot_hw.cli import main

    peaks: dict[str, list[int]] = {"export": [], "replay": []}
    for ticks in (1000, 5000):
        path = tmp_path / f"{ticks}.mcap"
        long_log(path, pipeline, ticks)
        for what, run in (("export", lambda p=path: main(["log", "export", str(p), "-o",
                                                           str(tmp_path / "t.csv")])),
                          ("replay", lambda p=path: replay(p, prefetch=False, keep=False)[0])):
            tracemalloc.start()
            result = run()
            peaks[what].append(tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
            assert result == 0 or result.identical
    capsys.readouterr()
    for what, (short, five_times) in peaks.items():
        assert five_times < 1.5 * short, (what, short, five_times)  # held all: ≈ 5×
