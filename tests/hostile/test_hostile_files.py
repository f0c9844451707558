"""Hostile suite, files: what a second user on the machine, a damaged disk or a careless
operator can put where runbot reads and writes. Names planted before a log or an output is
written (a symlink, a file), file contents that would rewrite the terminal, decompression
bombs, damage that recover must report, FIFOs and devices given as inputs, logs of different
runs or rates, JSON and YAML nested past any format's depth. Every case ends in a correct
result or one clear error of the documented status; nothing is written through a planted
link, nothing hangs, nothing raises anything else."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import struct
import subprocess
import sys
import zlib
from collections.abc import Iterator
from pathlib import Path

import pytest
import zstandard
from hostile import one_error_line, run_cli
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import Chunk, DataEnd, Footer, Header
from mcap.writer import Writer
from project import PROJECT_ROOT

from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.errors import ConfigError, LogError
from runbot_hw.json_limits import MAX_DEPTH, NestedTooDeep, check_depth
from runbot_hw.offline.replay import replay
from runbot_hw.output_files import replacing
from runbot_hw.provenance import provenance
from runbot_hw.recording.reader import MAGIC, describe, messages, read_log
from runbot_hw.recording.schemas import EVENT_TOPIC, IM_TOPIC, TICK_TOPIC
from runbot_hw.recording.writer import Recorder
from runbot_hw.yaml_files import write_yaml

GOLDEN = PROJECT_ROOT / "tests" / "data" / "golden-sim-track1.mcap"
MOCK = str(SHIPPED / "config" / "mock.yaml")
GIB = 1 << 30


@contextlib.contextmanager
def no_hang(seconds: int = 20) -> Iterator[None]:
    """Fail, rather than wait forever, when the block blocks (a FIFO read with no writer)."""
    def expired(_signum: int, _frame: object) -> None:
        raise AssertionError(f"still blocked after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="module")
def fresh_log(tmp_path_factory) -> Path:
    """2 s on the mock board with online IM and w learning: ticks, events, learned weights."""
    from runbot_hw.cli import main

    folder = tmp_path_factory.mktemp("fresh")
    assert main(["run", "--config", MOCK, "--duration", "2", "--no-socket", "--learn-im",
                 "--learn-w", "--log-dir", str(folder)]) == 0
    (path,) = folder.glob("run-*.mcap")
    return path


def ticks_and_metadata(path: Path) -> tuple[list[bytes], dict]:
    log = read_log(path, {TICK_TOPIC}, {TICK_TOPIC: bytes})
    return log.topic(TICK_TOPIC), log.metadata


def copy_log(path: Path, out: Path, edit=None, metadata: dict | None = None) -> None:
    """``path``'s metadata and messages, in file order, rewritten by the mcap library's
    writer; ``edit`` maps (topic, data) to new data (None drops the message)."""
    with out.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="copy")
        for name, value in (read_log(path, set()).metadata if metadata is None
                            else metadata).items():
            w.add_metadata(name, {"json": json.dumps(value)})
        channels: dict[str, int] = {}
        for i, m in enumerate(messages(path)):
            data = edit(m.topic, m.data) if edit else m.data
            if m.topic not in channels:
                channels[m.topic] = w.register_channel(m.topic, "json", 0)
            if data is not None:
                w.add_message(channels[m.topic], i, data, i)
        w.finish()


# -- names planted before a file is written -------------------------------------------------


def test_a_planted_link_at_a_rotated_parts_name_is_never_written_through(tmp_path, pipeline):
    from firmware_io.mock import MockBoard
    from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer

    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (tmp_path / "run-001.mcap").symlink_to(victim)  # planted by someone else, first
    (tmp_path / "run-002.mcap").write_text("someone's file\n")
    recorder = Recorder(tmp_path / "run.mcap", {"config": {"w": 1}}, rotate_bytes=60_000)
    ControlLoop(MockBoard(lockstep=True).open(), pipeline, recorder, LockstepPacer(),
                max_ticks=1500).run()
    recorder.close()
    assert victim.read_text() == "precious\n"
    assert (tmp_path / "run-002.mcap").read_text() == "someone's file\n"
    assert [p.name for p in recorder.paths[:2]] == ["run.mcap", "run-003.mcap"]
    ticks, events = [], []
    for part in recorder.paths:
        log = read_log(part, strict=True)
        ticks += [t["tick"] for t in log.topic(TICK_TOPIC)]
        events += [e for e in log.topic(EVENT_TOPIC) if e["kind"] == "part_name_taken"]
    assert ticks == list(range(1500))  # nothing lost to the names that were taken
    assert {str(tmp_path / "run-001.mcap"), str(tmp_path / "run-002.mcap")} == \
        {e["message"].split(": ")[0] for e in events}


def test_a_planted_name_at_the_log_itself_is_refused_not_followed(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    for planted in ("link", "file", "dangling"):
        path = tmp_path / f"{planted}.mcap"
        if planted == "file":
            path.write_text("someone's\n")
        else:
            path.symlink_to(victim if planted == "link" else tmp_path / "nowhere")
        with pytest.raises(LogError, match=r"name is taken already.*neither overwritten nor "
                                           "followed") as info:
            Recorder(path)
        assert str(path) in str(info.value)
    assert victim.read_text() == "precious\n" and not (tmp_path / "nowhere").exists()
    assert (tmp_path / "file.mcap").read_text() == "someone's\n"


def test_outputs_replace_a_planted_link_and_never_write_through_it(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    outputs = {"export.csv": ["log", "export", str(GOLDEN), "-o"],
               "replay.csv": ["replay", str(GOLDEN), "--csv"],
               "replay.png": ["replay", str(GOLDEN), "--plot"],
               "replay.mcap": ["replay", str(GOLDEN), "-o"],
               "recovered.mcap": ["log", "recover", str(GOLDEN), "-o"],
               "merged.mcap": ["log", "merge", str(GOLDEN), "-o"]}
    for name, argv in outputs.items():
        out = tmp_path / name
        out.symlink_to(victim)
        # the old fixed temporary name, planted too: nothing may follow it either
        (tmp_path / f".{name}.partial").symlink_to(victim)
        code, err = run_cli(capsys, *argv, str(out))
        assert code == 0, (name, err)
        assert not out.is_symlink() and out.stat().st_size > 100, name
    write_yaml(tmp_path / "im.yaml", {"a": 1}, "header")  # calibrate's and train-im's writer
    (tmp_path / "w.yaml").symlink_to(victim)
    write_yaml(tmp_path / "w.yaml", {"a": 1}, "header")
    assert victim.read_text() == "precious\n"
    assert not (tmp_path / "w.yaml").is_symlink()
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.endswith(".partial")
                 and not p.is_symlink()]
    assert leftovers == []  # every private folder removed


def test_an_output_that_fails_leaves_nothing_and_the_old_file_whole(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    copy_log(GOLDEN, bad, lambda topic, data: b"\xff not json" if topic == TICK_TOPIC
             and b'"tick":150,' in data else data)
    out = tmp_path / "ticks.csv"
    out.write_text("the old export\n")
    code, err = run_cli(capsys, "log", "export", str(bad), "-o", str(out))
    assert code == 2 and "is not JSON" in one_error_line(err)
    assert out.read_text() == "the old export\n"
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(GOLDEN.read_bytes()[:100_000])
    code, err = run_cli(capsys, "log", "export", str(cut), "-o", str(tmp_path / "new.csv"))
    assert code == 3 and "unfinished" in one_error_line(err)
    assert not (tmp_path / "new.csv").exists()  # no CSV passing for the whole run
    with pytest.raises(RuntimeError), replacing(tmp_path / "x.txt") as partial:
        partial.write_text("half")
        raise RuntimeError("the writer failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.mcap", "cut.mcap", "ticks.csv"]


# -- text from files on the terminal --------------------------------------------------------

ESCAPES = "\x1b]0;owned\x07\x1b[2J\x1b[H\x9b31m\u202e"
CONTROLS = "\x1b\x07\x9b\u202e"


def test_terminal_escapes_in_a_log_are_printed_inert(tmp_path, capsys):
    from runbot_hw.cli import main

    path = tmp_path / f"run{ESCAPES[:5]}.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile=ESCAPES, library=f"lib{ESCAPES}")
        channel = w.register_channel(f"/topic{ESCAPES}", "json", 0)
        for i in range(3):
            w.add_message(channel, i, b"{}", i)
        w.add_metadata(f"meta{ESCAPES}", {"k": ESCAPES})
        w.add_attachment(0, 0, f"file{ESCAPES}", "text/plain", b"x")
        w.finish()
    assert main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert not any(c in out for c in CONTROLS), out
    assert r"\x1b]0;owned\x07" in out and r"\x9b31m\u202e" in out and "/topic" in out
    assert main(["log", "info", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and json.loads(out)["library"] == f"lib{ESCAPES}"
    bad = tmp_path / f"bad{ESCAPES}.mcap"
    bad.write_bytes(b"garbage\x1b[2J")
    for argv in (["log", "info", str(bad)], ["replay", str(bad)],
                 ["log", "recover", str(bad), "-o", str(tmp_path / "o.mcap")]):
        code, err = run_cli(capsys, *argv)
        assert code == 3 and not any(c in err for c in CONTROLS), err
        assert len(err.strip().splitlines()) == 1 and r"\x1b[2J" in err


def test_a_closed_stdout_pipe_ends_quietly_with_status_0():
    big = ["log", "cat", str(GOLDEN)]  # more than a pipe holds
    for argv in (["log", "info", "--json", str(GOLDEN)], ["log", "info", str(GOLDEN)], big,
                 ["--help"], ["replay", str(GOLDEN)]):
        child = subprocess.Popen([sys.executable, "-m", "runbot_hw.cli", *argv],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        assert child.stdout is not None and child.stderr is not None
        child.stdout.close()  # the reader is gone before the first write
        err = child.stderr.read().decode()
        assert child.wait(60) == 0 and err.strip() == "", (argv, err)
    child = subprocess.Popen([sys.executable, "-m", "runbot_hw.cli", *big],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert child.stdout is not None and child.stderr is not None
    first = child.stdout.readline()  # `| head -1`: one line read, then the pipe closed
    child.stdout.close()
    err = child.stderr.read().decode()
    assert json.loads(first)["topic"] and child.wait(60) == 0 and err == ""


# -- decompression bombs and oversized records ----------------------------------------------


@pytest.fixture(scope="module")
def zstd_bomb() -> bytes:
    """One zstd frame of 1 GiB of zeros: 33 KB, its content size in its header."""
    out = io.BytesIO()
    with zstandard.ZstdCompressor(level=19).stream_writer(out, closefd=False, size=GIB) as w:
        block = bytes(1 << 20)
        for _ in range(1024):
            w.write(block)
    return out.getvalue()


def mcap_with_chunk(path: Path, data: bytes, declared: int, compression: str = "zstd",
                    crc: int = 0) -> int:
    """A minimal MCAP file: header, one chunk as given, data end, footer; the chunk's
    offset."""
    b = RecordBuilder()
    b.write(MAGIC)
    Header(profile="", library="bomb").write(b)
    offset = b.count
    Chunk(compression=compression, data=data, message_start_time=0, message_end_time=0,
          uncompressed_crc=crc, uncompressed_size=declared).write(b)
    DataEnd(0).write(b)
    Footer(0, 0, 0).write(b)
    b.write(MAGIC)
    path.write_bytes(b.end())
    return offset


def peak_rss_mib(argv: list[str]) -> tuple[int, float, str]:
    """``runbot ARGV`` in a fresh process: its exit status, its peak resident memory (VmHWM:
    ru_maxrss would carry the peak of the test process across the exec), stderr."""
    code = ("import re, sys\nfrom runbot_hw.cli import main\ncode = main(sys.argv[1:])\n"
            "hwm = re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1)\n"
            "print(int(hwm) / 1024, code)")
    done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          timeout=120)
    rss, status = done.stdout.split()[-2:]
    return int(status), float(rss), done.stderr


def test_a_zstd_bomb_is_refused_without_decompressing_it(tmp_path, capsys, zstd_bomb):
    assert len(zstd_bomb) < 40_000
    declared = tmp_path / "declared.mcap"  # the chunk says what it holds: 1 GiB
    at = mcap_with_chunk(declared, zstd_bomb, GIB)
    lying = tmp_path / "lying.mcap"  # the chunk says 64 KiB; the frame says (and holds) 1 GiB
    mcap_with_chunk(lying, zstd_bomb, 1 << 16)
    messages = {declared: "more than the limit of 64 MiB (--max-chunk-mb raises it)",
                lying: "decompresses to more than the 65536 bytes it declares"}
    for path, message in messages.items():
        for argv in (["log", "info", str(path)], ["replay", str(path)],
                     ["log", "export", str(path), "-o", str(tmp_path / "x.csv")],
                     ["train-im", str(path), "-o", str(tmp_path / "im.yaml")],
                     ["log", "merge", str(path), "-o", str(tmp_path / "m.mcap")]):
            code, err = run_cli(capsys, *argv)
            line = one_error_line(err)
            assert code == 3 and f"byte {at}" in line and message in line, (argv, err)
        code, err = run_cli(capsys, "log", "recover", str(path), "-o", str(tmp_path / "r.mcap"))
        assert code == 1 and f"not read: byte {at}: the chunk there: it " in err
        status, rss, err = peak_rss_mib(["log", "recover", str(path), "-o",
                                         str(tmp_path / "r.mcap")])
        assert status == 1 and rss < 250, (rss, err)  # the bomb alone would be 1024 MiB
    code, err = run_cli(capsys, "log", "info", str(lying), "--max-chunk-mb", "2048")
    assert code == 3 and "decompresses to more than" in err  # a bigger limit: still no lie


def test_the_size_limit_is_a_flag(tmp_path, capsys):
    data = bytes(range(256)) * 12_288  # 3 MiB, in a chunk of its own and as an attachment
    inner = struct.pack("<BQ", 0x7F, len(data) - 9) + data[9:]  # a record type chunks skip
    path = tmp_path / "big.mcap"
    at = mcap_with_chunk(path, zstandard.ZstdCompressor().compress(inner), len(inner),
                         crc=zlib.crc32(inner))
    assert describe(path)["status"] == "complete"
    code, err = run_cli(capsys, "log", "info", str(path), "--max-chunk-mb", "2")
    assert code == 3 and f"byte {at}" in err and "more than the limit of 2 MiB" in err
    assert run_cli(capsys, "log", "info", str(path), "--max-chunk-mb", "4")[0] == 0
    attached = tmp_path / "attached.mcap"
    with attached.open("wb") as f:
        w = Writer(f)
        w.start()
        w.add_attachment(0, 0, "blob", "application/octet-stream", data)
        w.finish()
    code, err = run_cli(capsys, "log", "info", str(attached), "--max-chunk-mb", "1")
    assert code == 3 and "a record of" in err and "more than the limit of 1 MiB" in err
    assert run_cli(capsys, "log", "info", str(attached))[0] == 0


# -- recover says what it lost ---------------------------------------------------------------


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


def test_recover_lists_every_chunk_it_could_not_read_and_exits_1(tmp_path, capsys):
    chunks = chunk_offsets(GOLDEN)
    raw = bytearray(GOLDEN.read_bytes())
    damaged = [chunks[2], chunks[7]]
    for start, length in damaged:
        raw[start + length - 5] ^= 0xFF  # inside the compressed data
    bad = tmp_path / "two.mcap"
    bad.write_bytes(bytes(raw))
    out = tmp_path / "r.mcap"
    code, err = run_cli(capsys, "log", "recover", str(bad), "-o", str(out))
    assert code == 1 and "2 part(s)" in one_error_line(err) and "--allow-loss" in err
    listed = [line for line in err.splitlines() if "not read: byte" in line]
    assert [int(line.split("not read: byte ")[1].split(":")[0]) for line in listed] == \
        [start for start, _ in damaged]
    whole = read_log(GOLDEN).topic(TICK_TOPIC)
    kept = read_log(out, strict=True).topic(TICK_TOPIC)
    assert 0 < len(kept) < len(whole) and all(t in whole for t in kept)
    code, err = run_cli(capsys, "log", "recover", str(bad), "-o", str(out), "--allow-loss")
    assert code == 0 and "accepted (--allow-loss)" in err
    code, err = run_cli(capsys, "log", "recover", str(GOLDEN), "-o", str(out))
    assert code == 0 and "not read" not in err


# -- inputs that are not regular files -------------------------------------------------------


def test_fifos_and_devices_as_inputs_are_refused_at_once(tmp_path, capsys):
    fifo = tmp_path / "fifo.mcap"
    os.mkfifo(fifo)
    yaml_fifo = tmp_path / "fifo.yaml"
    os.mkfifo(yaml_fifo)
    out = str(tmp_path / "o")
    for special, kind in ((fifo, "a FIFO"), (Path("/dev/zero"), "a character device")):
        for argv in (["log", "info", str(special)], ["log", "cat", str(special)],
                     ["log", "export", str(special), "-o", out + ".csv"],
                     ["log", "merge", str(GOLDEN), str(special), "-o", out + ".mcap"],
                     ["log", "recover", str(special), "-o", out + ".mcap"],
                     ["replay", str(special)], ["train-im", str(special), "-o", out + ".yaml"]):
            with no_hang():
                code, err = run_cli(capsys, *argv)
            line = one_error_line(err)
            assert code == 2 and f"{special}: is {kind}" in line, (argv, err)
    for argv in (["run", "--config", str(yaml_fifo), "--duration", "1", "--no-socket"],
                 ["sim", "--calibration", str(yaml_fifo), "--duration", "1", "--no-log"],
                 ["replay", str(GOLDEN), "--im", str(yaml_fifo)],
                 ["sim", "--config", "/dev/zero", "--duration", "1", "--no-log"]):
        with no_hang():
            code, err = run_cli(capsys, *argv)
        assert code == 2 and ": is a" in one_error_line(err), (argv, err)


# -- runs, rates and what replay checks ------------------------------------------------------


def test_merge_refuses_parts_of_different_runs_unless_forced(tmp_path, capsys, pipeline):
    from firmware_io.mock import MockBoard
    from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer

    def run(name: str, ticks: int, rotate: int | None = None) -> list[Path]:
        rec = Recorder(tmp_path / name, {"config": {"rate_hz": 250}, "provenance": provenance()},
                       rotate_bytes=rotate)
        ControlLoop(MockBoard(lockstep=True).open(), pipeline, rec, LockstepPacer(),
                    max_ticks=ticks).run()
        rec.close()
        return rec.paths

    parts = run("a.mcap", 1200, rotate=60_000)
    (other,) = run("b.mcap", 100)
    out = tmp_path / "m.mcap"
    assert run_cli(capsys, "log", "merge", *map(str, parts), "-o", str(out))[0] == 0
    code, err = run_cli(capsys, "log", "merge", str(parts[0]), str(other), "-o", str(out))
    line = one_error_line(err)
    assert code == 2 and f"{other}: is not of the run of {parts[0]}" in line
    assert "run id" in line and "--force" in line
    code, err = run_cli(capsys, "log", "merge", str(parts[0]), str(other), "-o", str(out),
                        "--force")
    assert code == 0
    # logs from before the run id: told apart by their start metadata
    twin, stranger = tmp_path / "twin.mcap", tmp_path / "stranger.mcap"
    twin.write_bytes(GOLDEN.read_bytes())
    _, metadata = ticks_and_metadata(GOLDEN)
    copy_log(GOLDEN, stranger, metadata={**metadata, "controller": {"w": 0.5}})
    assert run_cli(capsys, "log", "merge", str(GOLDEN), str(twin), "-o", str(out))[0] == 0
    code, err = run_cli(capsys, "log", "merge", str(GOLDEN), str(stranger), "-o", str(out))
    assert code == 2 and "start metadata" in one_error_line(err)


def many_channels(path: Path, n: int, first: int) -> None:
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        for i in range(n):
            w.add_message(w.register_channel(f"/t{first + i}", "json", 0), i, b"{}", i)
        w.finish()


def test_merge_of_more_channels_than_mcap_holds_is_one_line(tmp_path, capsys):
    a, b, out = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "m.mcap"
    many_channels(a, 40_000, 0)
    many_channels(b, 40_000, 40_000)
    code, err = run_cli(capsys, "log", "merge", str(a), str(b), "-o", str(out))
    assert code == 2 and "more than 65535 distinct channels" in one_error_line(err)
    assert not out.exists()
    copy = tmp_path / "a-copy.mcap"  # the same channels again: matched, not added
    copy.write_bytes(a.read_bytes())
    code, err = run_cli(capsys, "log", "merge", str(a), str(copy), "-o", str(out))
    assert code == 0 and describe(out)["topics"]["/t39999"]["messages"] == 2


def test_replay_check_compares_every_field_and_the_learned_records(tmp_path, capsys,
                                                                   fresh_log):
    code, err = run_cli(capsys, "replay", str(fresh_log), "--check")
    assert code == 0, err
    nudged = tmp_path / "nudged.mcap"  # one interneuron of tick 300, a field no output shows

    def nudge(topic: str, data: bytes) -> bytes:
        if topic != TICK_TOPIC or not data.startswith(b'{"tick":300,'):
            return data
        tick = json.loads(data)
        tick["leg"]["u_ei"]["lknee"] = tick["leg"]["u_ei"]["lknee"] + 1e-12
        return json.dumps(tick, separators=(",", ":")).encode()

    copy_log(fresh_log, nudged, nudge)
    result, _, _ = replay(nudged)
    assert result.first_diff_tick == 300 and result.first_diff.startswith("leg.u_ei.lknee: ")
    from runbot_hw.cli import main

    assert main(["replay", str(nudged), "--check"]) == 1
    assert "DIFFERENT from the log from tick 300 (leg.u_ei.lknee" in capsys.readouterr().out
    for topic, what in ((IM_TOPIC, "learned IM weights"), (EVENT_TOPIC, "learned w")):
        edited = tmp_path / f"{what}.mcap"

        def change(t: str, data: bytes, topic: str = topic) -> bytes:
            body = json.loads(data)
            if t != topic or (t == EVENT_TOPIC and body["kind"] != "w"):
                return data
            if t == IM_TOPIC:
                body["hidden"][0][0] += 1e-9
            else:
                body["data"]["w"] += 1e-9
            return json.dumps(body).encode()

        copy_log(fresh_log, edited, change)
        result, _, _ = replay(edited)
        assert result.first_diff is not None and result.first_diff.startswith(f"{what}: "), \
            result.first_diff
    dropped = tmp_path / "dropped.mcap"
    copy_log(fresh_log, dropped, lambda t, d: None if t == IM_TOPIC else d)
    result, _, _ = replay(dropped)
    assert result.first_diff == "learned IM weights: replayed, not in the log"


def test_train_im_takes_the_rate_from_the_log_and_refuses_mixed_rates(tmp_path, capsys):
    from runbot_hw.offline.im_training import load_dataset

    ticks, metadata = ticks_and_metadata(GOLDEN)
    logs = {}
    for rate in (100, 250):
        path = tmp_path / f"{rate}.mcap"
        # the UBC held at its zero, as training needs: n_ubc 1, the logged value kept aside
        fixed = iter([t.replace(b'"n_ubc":', b'"n_ubc":1.0,"was":') for t in ticks])
        copy_log(GOLDEN, path, lambda topic, data, fixed=fixed: next(fixed)
                 if topic == TICK_TOPIC else data,
                 {**metadata, "config": {**metadata["config"], "rate_hz": rate}})
        logs[rate] = path
    for rate, path in logs.items():
        data = load_dataset([path], skip_s=1.0)
        assert data.rate_hz == rate and len(data.y) == len(ticks) - rate - 1
    code, err = run_cli(capsys, "train-im", str(logs[250]), str(logs[100]), "-o",
                        str(tmp_path / "im.yaml"), "--epochs", "2", "--restarts", "1",
                        "--skip", "0.5")
    line = one_error_line(err)
    assert code == 2 and f"{logs[100]}: recorded at 100 Hz" in line and "250 Hz" in line
    assert not (tmp_path / "im.yaml").exists()


# -- nesting ---------------------------------------------------------------------------------

DEEP = "[" * 100_000 + "]" * 100_000


def test_deeply_nested_log_metadata_and_messages_are_errors_naming_where(tmp_path, capsys):
    _, metadata = ticks_and_metadata(GOLDEN)
    for case, extra in (("value", {"config": {"json": DEEP}}),
                        ("path", {"config": {".".join(["k"] * 5000): "1"}})):
        path = tmp_path / f"{case}.mcap"
        copy_log(GOLDEN, path)
        with path.open("wb") as f:  # the golden metadata, one record made deep
            w = Writer(f)
            w.start()
            for name, value in {**metadata, "config": None}.items():
                w.add_metadata(name, extra[name] if name in extra else
                               {"json": json.dumps(value)})
            w.finish()
        with pytest.raises(LogError, match=f"metadata record 'config': key .*nested deeper "
                                           f"than {MAX_DEPTH} levels"):
            read_log(path)
        code, err = run_cli(capsys, "replay", str(path))
        assert code == 3 and "metadata record 'config'" in one_error_line(err)
        assert run_cli(capsys, "log", "info", str(path))[0] == 0  # names only: not parsed
    deep_event = tmp_path / "event.mcap"
    copy_log(GOLDEN, deep_event, lambda t, d: DEEP.encode() if t == EVENT_TOPIC else d)
    code, err = run_cli(capsys, "replay", str(deep_event))
    assert code == 3 and "an event is not JSON" in one_error_line(err) and "nested" in err
    code, err = run_cli(capsys, "log", "export", str(deep_event), "--topic", EVENT_TOPIC,
                        "-o", str(tmp_path / "e.csv"))
    assert code == 2 and "nested deeper" in one_error_line(err)
    code, err = run_cli(capsys, "log", "cat", str(deep_event), "--topics", EVENT_TOPIC)
    assert code == 0 and "printed as data_base64" in err and err.count("warning") == 1


@pytest.mark.parametrize("what", ["config", "calibration"])
def test_deeply_nested_yaml_is_an_error_naming_the_line(tmp_path, capsys, what):
    bad = tmp_path / "deep.yaml"
    for text, at in (("version: 1\nrobot:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 300))
                      + "  " * 300 + "1\n", "line 17"),  # the 16th key nests the 17th level
                     ("version: 1\nrobot: " + "{a: " * 50_000 + "1" + "}" * 50_000, "line 2")):
        bad.write_text(text)
        code, err = run_cli(capsys, "sim", f"--{what}", str(bad), "--duration", "1", "--no-log")
        line = one_error_line(err)
        assert code == 2 and str(bad) in line and "nested deeper than 16 levels" in line
        assert f"{at}:" in line, line


def test_the_json_depth_check_names_where_and_never_recurses():
    line = b'{"cmd": "set", "args": ' + b"[" * 200_000 + b"]" * 200_000 + b"}"
    # the object is level 1; the 64th '[' (byte 23 + 63) opens level 65
    with pytest.raises(NestedTooDeep, match=r"request: nested deeper than 64 levels at byte "
                                            r"86$"):
        check_depth(line, "request")
    check_depth(b'{"cmd": "status", "s": "' + b"[" * 5000 + b'"}', "request")  # in a string
    check_depth(b'{"s": "\\"' + b"[" * 5000 + b'"}', "request")
    with pytest.raises(NestedTooDeep):
        check_depth(b'["\\\\"' + b",[" * 70 + b"]" * 71, "request")
    assert issubclass(NestedTooDeep, ValueError) and not issubclass(NestedTooDeep, ConfigError)


def test_a_live_client_asking_for_thousands_of_channels_is_one_line(capfd):
    websockets = pytest.importorskip("websockets")
    import asyncio

    from runbot_hw.live.view import LiveView, parse_address

    async def client(port: int, payloads: list[str]) -> None:
        async with websockets.connect(f"ws://127.0.0.1:{port}",
                                      subprotocols=["foxglove.sdk.v1"]) as ws:
            await asyncio.wait_for(ws.recv(), 10)
            for payload in payloads:
                await ws.send(payload)
            with contextlib.suppress(Exception):  # the SDK may drop a client that floods
                while True:
                    await asyncio.wait_for(ws.recv(), 2)

    live = LiveView(parse_address("127.0.0.1:0"))
    try:
        subscribe = {"op": "subscribe", "subscriptions": [{"id": i, "channelId": 1000 + i}
                                                          for i in range(5000)]}
        asyncio.run(client(live.port, [json.dumps(subscribe), DEEP,
                                       '{"op": "subscribe", "subscriptions": ' + DEEP + "}"]))
        assert live.status()["running"]  # the server survived all of it
    finally:
        live.close()
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if "live view" in line]
    assert len(lines) <= 6, lines
    assert any("4999 more like" in line for line in lines), lines
