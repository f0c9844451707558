"""``runbot log list``: one row per log from its summary and metadata, filtered by tag and
start time; unfinished logs listed from their start, unreadable files named and not fatal."""

from __future__ import annotations

import json
import os

import pytest

from runbot_hw.cli import main
from runbot_hw.recording.catalog import catalog, entry
from runbot_hw.recording.writer import Recorder


def _recorded(path, metadata, result=None, events=1):
    recorder = Recorder(path, metadata, block=True)
    for tick in range(events):
        recorder.event("note", f"note {tick} " + "x" * 200, tick=tick)
    recorder.result = result
    recorder.close()


def _metadata(start, **run):
    return {"provenance": {"created_utc": start}, "board": {"scheme": "sim", "track": "2"},
            "controller": {"w": 0.05}, "run": {"note": None, "tags": {}, **run}}


def test_rows_come_from_the_summary_with_outcome_duration_and_tags(tmp_path, capsys):
    assert main(["-q", "sim", "--duration", "0.4", "--seed", "3", "--tag", "surface=cork",
                 "--note", "new feet", "--log-dir", str(tmp_path)]) == 0
    assert main(["-q", "sim", "--duration", "0.2", "--log-dir", str(tmp_path)]) == 0
    capsys.readouterr()
    assert main(["log", "list", str(tmp_path), "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 2 and rows[0]["start"] < rows[1]["start"]
    first = rows[0]
    assert first["tags"] == {"surface": "cork"} and first["note"] == "new feet"
    assert first["board"] == "sim" and first["complete"]
    assert first["outcome"].startswith("walking after 0.4 s")
    assert first["duration_s"] == pytest.approx(0.4, abs=0.02)
    assert rows[1]["duration_s"] == pytest.approx(0.2, abs=0.02)

    assert main(["log", "list", str(tmp_path), "--tag", "surface=cork"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert "surface=cork" in line and '"new feet"' in line and "walking after" in line
    assert main(["log", "list", str(tmp_path), "--tag", "surface=wood"]) == 0
    assert capsys.readouterr().out.strip() == "no logs match"


def test_since_and_until_filter_by_start(tmp_path, capsys):
    for n, start in enumerate(("2026-01-05T10:00:00+00:00", "2026-03-01T09:00:00+00:00",
                               "2026-06-30T23:59:00+00:00")):
        _recorded(tmp_path / f"r{n}.mcap", _metadata(start), {"outcome": "top"})
    assert main(["log", "list", str(tmp_path), "--since", "2026-02-01", "--until",
                 "2026-06-30T12:00", "--json"]) == 0
    (row,) = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert row["path"].endswith("r1.mcap") and row["outcome"] == "top"
    assert row["w"] == 0.05 and row["track"] == "2"
    # --until names a day, an hour, a minute: all of it (the run at 23:59 is on the 30th)
    for until, names in (("2026-06-30", ["r2"]), ("2026-06-30T23", ["r2"]),
                         ("2026-06-30T23:59", ["r2"]), ("2026-06-30T23:58", []),
                         ("2026-06-30T23:59:00Z", ["r2"]), ("2026-06-30T23:58:59.5", [])):
        assert main(["log", "list", str(tmp_path), "--since", "2026-06-30", "--until", until,
                     "--json"]) == 0
        rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()
                if x.startswith("{")]
        assert [r["path"].rsplit("/", 1)[-1][:2] for r in rows] == names, until


def test_an_unfinished_log_is_listed_from_its_start(tmp_path):
    finished = tmp_path / "whole.mcap"
    _recorded(finished, _metadata("2026-01-05T10:00:00+00:00", note="cut"), {"outcome": "top"},
              events=3000)  # several chunks: the cut falls after the first, before the end
    cut = tmp_path / "cut.mcap"
    data = finished.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert entry(finished).outcome == "top"
    row = entry(cut)
    assert not row.complete and row.duration_s is None and row.outcome is None
    assert row.note == "cut" and row.start == "2026-01-05T10:00:00+00:00"


def test_unreadable_files_are_named_and_the_rest_listed(tmp_path, capsys):
    _recorded(tmp_path / "good.mcap", _metadata("2026-01-05T10:00:00+00:00"))
    (tmp_path / "junk.mcap").write_bytes(b"not a log at all")
    os.mkfifo(tmp_path / "pipe.mcap")
    rows, problems = catalog(sorted(tmp_path.glob("*.mcap")))
    assert [r.path.rsplit("/", 1)[-1] for r in rows] == ["good.mcap"]
    assert sorted(p.split(":")[0].rsplit("/", 1)[-1] for p in problems) == \
        ["junk.mcap", "pipe.mcap"]
    assert main(["log", "list", str(tmp_path)]) == 3
    captured = capsys.readouterr()
    assert "good.mcap" in captured.out
    assert "junk.mcap" in captured.err and "pipe.mcap" in captured.err
    assert "Traceback" not in captured.err


def test_terminal_escapes_in_a_log_cannot_reach_the_screen(tmp_path, capsys):
    _recorded(tmp_path / "evil.mcap", _metadata("2026-01-05T10:00:00+00:00",
                                                 note="\x1b[2Jgone", tags={"k": "\x1b]0;x\x07"}))
    assert main(["log", "list", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out and "gone" in out


def test_bad_filters_are_one_line(tmp_path, capsys):
    from hostile import one_error_line, run_cli

    for argv, words in ((["--since", "yesterday"], "--since"),
                        (["--until", "12/22/2026"], "--until"),
                        (["--tag", "nokey"], "KEY=VALUE"),
                        ([str(tmp_path / "absent")], "absent")):
        code, err = run_cli(capsys, "log", "list", *argv)
        assert code == 2 and words in one_error_line(err)
