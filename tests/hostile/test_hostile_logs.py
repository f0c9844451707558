"""Hostile suite, logs and outputs: MCAP files truncated at every chunk boundary, bytes flipped
anywhere, files that are not MCAP or not ours; outputs that would destroy an input. Every
reader (`log info`, `log recover`, `replay`, `train-im`) must name the file and the problem
and exit 3, never vouch for a damaged log, never raise anything else."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hostile import one_error_line, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer
from project import PROJECT_ROOT

from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.errors import LogError
from runbot_hw.offline.replay import replay
from runbot_hw.recording.reader import describe, read_log, recover
from runbot_hw.recording.schemas import TICK_TOPIC

GOLDEN = PROJECT_ROOT / "tests" / "data" / "golden-sim-track1.mcap"
MOCK = str(SHIPPED / "config" / "mock.yaml")


@pytest.fixture(scope="module")
def fresh_log(tmp_path_factory) -> Path:
    """A log written by today's recorder (data-section CRC on), 1 s on the mock board."""
    from runbot_hw.cli import main

    folder = tmp_path_factory.mktemp("fresh")
    assert main(["run", "--config", MOCK, "--duration", "1", "--no-socket",
                 "--log-dir", str(folder)]) == 0
    (path,) = folder.glob("run-*.mcap")
    return path


def chunk_boundaries(path: Path) -> tuple[list[int], set[int], dict[int, int]]:
    """Cuts at, just inside and in the middle of every chunk; those of them that fall
    between two records (a cut there loses nothing that was written); and for the others,
    where the chunk they cut starts."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 2
    cuts, between, inside = set(), set(), {}
    for c in summary.chunk_indexes:
        start, end = c.chunk_start_offset, c.chunk_start_offset + c.chunk_length
        cuts.update({start, start + 1, (start + end) // 2, end - 1, end})
        between.update({start, end})
        inside.update(dict.fromkeys((start + 1, (start + end) // 2, end - 1), start))
    return sorted(cuts), between, inside


def test_truncation_at_every_chunk_boundary(tmp_path, capsys):
    data = GOLDEN.read_bytes()
    cuts, between, inside = chunk_boundaries(GOLDEN)
    assert len(cuts) >= 10
    full = len(read_log(GOLDEN).topic(TICK_TOPIC))
    for cut in [*cuts, len(data) - 1, len(data) - 20, 9, 8]:
        bad = tmp_path / f"cut-{cut}.mcap"
        bad.write_bytes(data[:cut])
        log = read_log(bad)
        assert log.status == "unfinished", (cut, log.status, log.problem)
        assert len(log.topic(TICK_TOPIC)) < full or cut >= cuts[-1]
        with pytest.raises(LogError, match="unfinished"):
            replay(bad)
        code, err = run_cli(capsys, "replay", str(bad), "--check")
        assert code == 3 and str(bad) in one_error_line(err) and "identical" not in err
        code, err = run_cli(capsys, "log", "info", str(bad))
        assert code == 3 and "unfinished" in one_error_line(err)
        out = tmp_path / f"fixed-{cut}.mcap"
        code, err = run_cli(capsys, "log", "recover", str(bad), "-o", str(out))
        if cut in between or cut == 8:  # nothing written was lost: the footer is missing
            assert code == 0 and "unfinished" in err and "nothing in the file was lost" in err
        else:  # the record the file ends in is lost, and recover says where
            assert code == 1 and "--allow-loss" in one_error_line(err), (cut, err)
            assert f"not read: byte {inside.get(cut, 8 if cut == 9 else '')}" in err
            again = run_cli(capsys, "log", "recover", str(bad), "-o", str(out), "--allow-loss")
            assert again[0] == 0
        fixed = read_log(out)
        assert fixed.complete and len(fixed.topic(TICK_TOPIC)) == len(log.topic(TICK_TOPIC))


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_flipped_byte_of_a_fresh_log_is_reported_as_damage(fresh_log, tmp_path, data):
    raw = bytearray(fresh_log.read_bytes())
    at = data.draw(st.integers(0, len(raw) - 1))
    raw[at] ^= data.draw(st.integers(1, 255))
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(raw))
    try:
        log = read_log(bad)
    except LogError as exc:  # the magic itself
        assert "not an MCAP file" in str(exc) or "cannot be decoded" in str(exc)
        return
    assert not log.complete, at
    with pytest.raises(LogError):
        replay(bad)
    info = describe(bad)
    assert info["problem"]
    if at == 8:  # the Header's opcode: no longer an MCAP log at all
        with pytest.raises(LogError, match="no Header record"):
            recover(bad, tmp_path / "fixed.mcap")
        return
    result = recover(bad, tmp_path / "fixed.mcap")
    assert read_log(result.out).complete
    assert result.losses or result.status != "complete"


def test_replay_check_on_a_damaged_log_says_so_and_exits_3(fresh_log, tmp_path, capsys):
    raw = bytearray(fresh_log.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # inside a compressed chunk
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(raw))
    code, err = run_cli(capsys, "replay", str(bad), "--check")
    assert code == 3 and "damaged" in one_error_line(err)
    code, err = run_cli(capsys, "train-im", str(bad), "--out", str(tmp_path / "im.yaml"))
    assert code == 3 and "damaged" in one_error_line(err)
    assert not (tmp_path / "im.yaml").exists()
    code, err = run_cli(capsys, "log", "recover", str(bad), "-o", str(tmp_path / "r.mcap"))
    assert code == 1 and "not read: byte" in err and "the chunk there" in err
    recovered = read_log(tmp_path / "r.mcap")
    assert recovered.complete and 0 < len(recovered.topic(TICK_TOPIC)) < 250


@pytest.mark.parametrize(("content", "message"), [
    (b"", "empty file"),
    (b"hello world, not a log\n", "not an MCAP file"),
    (b"\x89MCAP", "not an MCAP file"),
    (b"\x89MCAP0\r\n", "unfinished"),
    (b"\x89MCAP0\r\n\x01\x00", "unfinished"),
    (b"\x89MCAP0\r\n" + os.urandom(5000), "no Header record"),
])
def test_files_that_are_not_logs(tmp_path, capsys, content, message):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(content)
    for argv in (["log", "info", str(bad)], ["replay", str(bad)],
                 ["log", "recover", str(bad), "-o", str(tmp_path / "o.mcap")],
                 ["train-im", str(bad), "--out", str(tmp_path / "im.yaml")],
                 ["sim", "identify", str(bad), "-o", str(tmp_path / "physics.yaml")]):
        code, err = run_cli(capsys, *argv)
        if argv[1] == "recover" and message == "unfinished":  # recover's job
            lost = len(content) > 8  # the half record after the magic
            assert code == (1 if lost else 0) and read_log(tmp_path / "o.mcap").complete, err
            assert ("not read: byte 8" in err) == lost and "unfinished" in err
            continue
        line = one_error_line(err)
        assert code == 3 and str(bad) in line and message in line, (argv, err)


def test_directories_and_missing_files(tmp_path, capsys):
    for argv in (["log", "info", str(tmp_path)], ["replay", str(tmp_path / "none.mcap")],
                 ["log", "recover", str(tmp_path / "none.mcap")]):
        code, err = run_cli(capsys, *argv)
        assert code == 3 and "runbot: error:" in err


def foreign_log(path: Path) -> None:
    """A valid MCAP file by the mcap library, not from runbot: other topics, a protobuf-like
    schemaless channel, metadata without our json key."""
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="someone else")
        schema = w.register_schema("pose", "jsonschema", b"{}")
        json_channel = w.register_channel("/pose", "json", schema)
        raw_channel = w.register_channel("/blob", "protobuf", 0)
        for i in range(20):
            w.add_message(json_channel, i * 1000, b'{"x": %d}' % i, i * 1000)
            w.add_message(raw_channel, i * 1000, bytes([0, 1, 2, 255]), i * 1000)
        w.add_metadata("robot", {"name": "other"})
        w.finish()


def test_a_foreign_mcap_file_is_reported_as_not_ours(tmp_path, capsys):
    other = tmp_path / "other.mcap"
    foreign_log(other)
    code, err = run_cli(capsys, "log", "info", str(other))
    assert code == 0
    info = describe(other)
    assert info["status"] == "complete" and not info["runbot_log"]
    assert info["topics"]["/blob"]["messages"] == 20
    code, err = run_cli(capsys, "replay", str(other))
    assert code == 3 and "no /runbot/tick messages" in one_error_line(err)
    code, err = run_cli(capsys, "train-im", str(other), "--out", str(tmp_path / "im.yaml"))
    assert code == 3
    code, err = run_cli(capsys, "sim", "identify", str(other), "-o", str(tmp_path / "p.yaml"))
    assert code == 3 and "lacks metadata calibration" in one_error_line(err)
    code, err = run_cli(capsys, "log", "recover", str(other), "-o", str(tmp_path / "r.mcap"))
    assert code == 0
    again = describe(tmp_path / "r.mcap")["topics"]
    assert {t: v["messages"] for t, v in again.items()} == \
        {t: v["messages"] for t, v in info["topics"].items()}


def test_no_command_overwrites_its_input(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    log.write_bytes(GOLDEN.read_bytes())
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    before = log.read_bytes()
    for argv in (["log", "recover", str(log), "-o", str(log)],
                 ["log", "recover", str(log), "-o", str(link)],
                 ["replay", str(log), "--out", str(log)],
                 ["replay", str(link), "--out", str(log)],
                 ["replay", str(log), "--csv", str(link)],
                 ["replay", str(log), "--plot", str(log)],
                 ["train-im", str(log), "--out", str(link)],
                 ["sim", "identify", str(log), "-o", str(link)],
                 ["sim", "identify", str(log), "-o", str(tmp_path / "p.yaml"), "--plot",
                  str(log)]):
        code, err = run_cli(capsys, *argv)
        assert code in (2, 3) and "input" in one_error_line(err), (argv, err)
        assert log.read_bytes() == before, argv
    im = SHIPPED / "calibration" / "im" / "paper-table2.yaml"
    copy = tmp_path / "im.yaml"
    copy.write_bytes(im.read_bytes())
    code, err = run_cli(capsys, "im", "export", str(copy), "--out", str(copy))
    assert code == 2 and copy.read_bytes() == im.read_bytes()


def test_outputs_that_are_directories_or_in_missing_folders(tmp_path, capsys):
    folder = tmp_path / "keep"
    folder.mkdir()
    (folder / "inside.txt").write_text("x")
    code, err = run_cli(capsys, "calibrate", "--board", "sim://?jig=1", "--auto",
                        "--out", str(folder))
    assert code == 2 and "is a directory" in err
    assert (folder / "inside.txt").read_text() == "x" and not (tmp_path / "keep.bak").exists()
    code, err = run_cli(capsys, "calibrate", "--board", "sim://?jig=1", "--auto",
                        "--out", str(tmp_path / "no" / "such" / "c.yaml"))
    assert code == 2 and "does not exist" in err and not (tmp_path / "no").exists()
    code, err = run_cli(capsys, "replay", str(GOLDEN), "--out", str(folder))
    assert code == 2 and "is a directory" in err
    code, err = run_cli(capsys, "log", "recover", str(GOLDEN), "-o", str(folder))
    assert code == 3 and "is a directory" in err
    code, err = run_cli(capsys, "sim", "--duration", "1", "--plot", str(tmp_path / "x" / "p.png"))
    assert code == 2 and not (tmp_path / "x").exists()
    code, err = run_cli(capsys, "run", "--config", MOCK, "--duration", "1", "--no-socket",
                        "--log-dir", str(tmp_path / "a" / "b"))
    assert code == 3 and "does not exist" in err and not (tmp_path / "a").exists()


def test_identify_needs_walks_with_their_settings(fresh_log, tmp_path, capsys):
    """A missing log, a log too short to walk in, and no logs or no output at all: one line
    each, 3 for a log, 2 for the command line."""
    out = str(tmp_path / "physics.yaml")
    code, err = run_cli(capsys, "sim", "identify", str(tmp_path / "none.mcap"), "-o", out)
    line = one_error_line(err)
    assert code == 3 and "none.mcap" in line and "no such log file" in line
    code, err = run_cli(capsys, "sim", "identify", str(fresh_log), "-o", out)
    line = one_error_line(err)
    assert code == 3 and str(fresh_log) in line and "not a walk" in line
    for argv in (["sim", "identify", "-o", out], ["sim", "identify", str(fresh_log)]):
        code, err = run_cli(capsys, *argv)
        assert code == 2 and "--protocol" in one_error_line(err)
    code, err = run_cli(capsys, "sim", "identify", str(fresh_log), "-o", out,
                        "--iterations", "0")
    assert code == 2 and "--iterations" in err
    assert not (tmp_path / "physics.yaml").exists()
