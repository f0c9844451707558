"""Hostile suite, the record tools: `log list`, `log plot` and `log play` handed forged
summaries, metadata of the wrong types, damaged starts, other programs' files, values no
sensor gives, floods of events, bad windows and outputs. Each ends in one line naming the
file and the problem with its exit status, or in a correct row or figure; none reads past
its bounds."""

from __future__ import annotations

import io
import json
import resource
import time
from pathlib import Path

import pytest
import zstandard
from hostile import one_error_line, run_cli
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, Footer, Header
from mcap.writer import Writer

from runbot_hw.live.playback import MAX_GAP_S, play, wait_for_client
from runbot_hw.live.view import LiveView, parse_address
from runbot_hw.offline.log_plot import MAX_EVENTS, collect
from runbot_hw.recording.catalog import entry
from runbot_hw.terminal import printable

MAGIC = b"\x89MCAP0\r\n"


def summary_bomb(path: Path, declared: int) -> None:
    """A small file whose footer points its summary at a zstd chunk declaring ``declared``
    bytes uncompressed (and the same chunk at the start)."""
    out = io.BytesIO()
    with zstandard.ZstdCompressor().stream_writer(out, size=declared, closefd=False) as w:
        for _ in range(declared // (1 << 20)):
            w.write(b"\0" * (1 << 20))
    builder = RecordBuilder()
    Header(profile="", library="forged").write(builder)
    chunk = Chunk(message_start_time=0, message_end_time=0, uncompressed_size=declared,
                  uncompressed_crc=0, compression="zstd", data=out.getvalue())
    chunk.write(builder)
    start = builder.end()  # end() hands the bytes over and empties the builder
    rest = RecordBuilder()
    chunk.write(rest)
    Footer(summary_start=len(MAGIC) + len(start), summary_offset_start=0,
           summary_crc=0).write(rest)
    path.write_bytes(MAGIC + start + rest.end() + MAGIC)


def runbot_like(path: Path, metadata: dict[str, dict[str, str]], ticks: list[object],
                events: list[object] = (), encoding: str = "json", gap_ns: int = 0) -> None:
    """A finished MCAP with runbot's topic names, flat metadata and the messages given."""
    with path.open("wb") as f:
        w = Writer(f)
        w.start("runbot", "forged")
        for name, record in metadata.items():
            w.add_metadata(name, record)
        schema = w.register_schema("x", "jsonschema", b"{}")
        tick = w.register_channel("/runbot/tick", encoding, schema)
        event = w.register_channel("/runbot/events", "json", schema)
        for n, data in enumerate(ticks):
            t = n * 4_000_000 + (gap_ns if n == len(ticks) - 1 else 0)
            body = data if isinstance(data, bytes) else json.dumps(data).encode()
            w.add_message(tick, t, body, t)
        for n, data in enumerate(events):
            w.add_message(event, n * 1000, json.dumps(data).encode(), n * 1000)
        w.finish()


def listed(capsys, *argv: str) -> tuple[int, str, str]:
    """``runbot log list ARGV``: its status, stdout and stderr (never a traceback)."""
    from runbot_hw.cli import main

    code = main(["log", "list", *argv])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.out, captured.err


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def test_a_forged_summary_is_refused_by_its_declared_size(tmp_path, capsys):
    bomb = tmp_path / "bomb.mcap"
    summary_bomb(bomb, 256 << 20)
    assert bomb.stat().st_size < 100_000
    before = peak_mib()
    for argv in (["log", "list", str(bomb)], ["log", "plot", str(bomb), "-o",
                                              str(tmp_path / "b.png")],
                 ["log", "play", str(bomb), "--live", "0", "--no-wait"]):
        code, err = run_cli(capsys, *argv)
        line = one_error_line(err)
        assert code == 3 and "bomb.mcap" in line and "more than the limit" in line, argv
    assert peak_mib() - before < 100  # nothing near the 256 MiB it declares was made
    assert not (tmp_path / "b.png").exists()


@pytest.mark.parametrize(("record", "value", "expected"), [
    ("controller", {"w": "1" + "0" * 400}, {"w": None}),
    ("controller", {"w": "NaN"}, {"w": None}),
    ("controller", {"w": "true"}, {"w": None}),
    ("controller", {"w": '"0.1"'}, {"w": None}),
    ("provenance", {"created_utc": '"yesterday"'}, {"start": None}),
    ("provenance", {"created_utc": "12345"}, {"start": None}),
    ("provenance", {"created_utc": '"2026-12-22T05:00:00"'},
     {"start": "2026-12-22T05:00:00+00:00"}),
    ("provenance", {"created_utc": '"2026-12-22T05:00:00+05:00"'},
     {"start": "2026-12-22T00:00:00+00:00"}),
    ("provenance", {"created_utc": '"0001-01-01T00:00:00+01:00"'}, {"start": None}),  # < year 1
    ("provenance", {"created_utc": '"9999-12-31T23:59:59-01:00"'}, {"start": None}),
    ("run", {"tags": "[1, 2]", "note": "5"}, {"tags": {}, "note": "5"}),
])
def test_metadata_of_the_wrong_type_is_unknown_not_a_crash(tmp_path, capsys, record, value,
                                                             expected):
    log = tmp_path / "odd.mcap"
    runbot_like(log, {record: value}, [{"a_as": 0.1}])
    row = entry(log).as_dict()
    assert {k: row[k] for k in expected} == expected
    assert row["complete"]
    code, out, _err = listed(capsys, str(tmp_path), "--since", "2026-01-01")
    assert code == 0
    assert ("odd.mcap" in out) == (expected.get("start") is not None)
    code, out, _err = listed(capsys, str(tmp_path), "--json")
    assert code == 0 and json.loads(out, parse_constant=pytest.fail)  # strict: no NaN


def test_damage_at_the_start_is_named_and_another_programs_file_is_complete(tmp_path, capsys):
    for name, data in (("zeros.mcap", MAGIC + b"\0" * 200),
                       ("noise.mcap", MAGIC + bytes(range(256)) * 3)):
        (tmp_path / name).write_bytes(data)
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as f:
        w = Writer(f)
        w.start()
        channel = w.register_channel("/other", "json", w.register_schema("x", "jsonschema",
                                                                          b"{}"))
        w.add_message(channel, 0, b"{}", 0)
        w.add_message(channel, 2_000_000_000, b"{}", 0)
        w.finish()
    row = entry(foreign)
    assert row.complete and row.duration_s == 2.0 and row.outcome is None
    code, out, err = listed(capsys, str(tmp_path))
    assert code == 3 and "foreign.mcap" in out
    assert "zeros.mcap" in err and "noise.mcap" in err and "foreign.mcap" not in err


def test_a_limit_below_a_logs_records_is_an_error_not_an_unfinished_row(simulated_walk,
                                                                        capsys):
    code, out, err = listed(capsys, str(simulated_walk), "--max-chunk-mb", "0.001")
    assert code == 3 and "more than the limit" in one_error_line(err)
    assert out.strip() == "no logs match"


def test_a_plot_survives_what_no_sensor_sends(tmp_path, capsys):
    log = tmp_path / "a $\\frac$ b \udcff.mcap"
    events = [{"kind": "note", "message": "a $\\frac$ b \x1b[2J"}, [1, 2, 3], "text",
              *({"kind": "stall", "message": f"stall {n}"} for n in range(5000))]
    runbot_like(log, {"gait": {"max_hip": "1e308", "min_hip": "Infinity"}},
                [{"a_as": 0.1, "a_im": 1e308}, {"a_as": 0.2, "a_im": -1e300}, {"a_as": 0.3}],
                events)
    traces, state = collect(log)
    assert state.problem is None and traces.out_of_range == 2
    assert len(traces.events) == MAX_EVENTS and traces.events_not_marked == 5001 - MAX_EVENTS
    from runbot_hw.cli import main

    out = tmp_path / "odd.png"
    assert main(["log", "plot", str(log), "-o", str(out)]) == 0
    assert out.read_bytes().startswith(b"\x89PNG")
    printed = capsys.readouterr().out
    assert printed.startswith("plot: ") and printed.encode("utf-8")


@pytest.mark.parametrize(("argv", "words", "status"), [
    (["-o", "{d}/plot.txt"], "ending in .png", 2),
    (["-o", "{d}/noext"], "ending in .png", 2),
    (["-o", "{d}/p.png", "--from", "5", "--to", "1"], "is not after", 2),
    (["-o", "{d}/p.png", "--from", "1e300"], "--start/--from", 2),
    (["-o", "{d}/loop.png"], "", 0),  # a link loop at the output: replaced, not followed
])
def test_bad_outputs_and_windows_are_one_line(simulated_walk, tmp_path, capsys, argv, words,
                                              status):
    (tmp_path / "loop.png").symlink_to(tmp_path / "loop.png")
    argv = [a.format(d=tmp_path) for a in argv]
    code, err = run_cli(capsys, "log", "plot", str(simulated_walk), *argv)
    assert code == status, err
    if words:
        assert words in one_error_line(err)


def test_play_skips_what_it_cannot_serve_and_shortens_gaps(tmp_path):
    log = tmp_path / "odd.mcap"
    runbot_like(log, {}, [b"\xff\xfe not json"] * 3, encoding="cdr")
    view = LiveView(parse_address("0"))
    try:
        played, _ = play(log, view, speed=100.0)
        assert played.sent == 0 and played.skipped == 3
        liar = tmp_path / "liar.mcap"  # says json, is not, or nests past any decoder
        runbot_like(liar, {}, [b"\xff\xfe not json", b"[" * 100_000, {"a_as": 0.1}])
        played, _ = play(liar, view, speed=100.0)
        assert played.sent == 1 and played.skipped == 2
        gap = tmp_path / "gap.mcap"
        runbot_like(gap, {}, [{"a_as": 0.1}] * 3, gap_ns=10**18)  # a 31-year pause
        start = time.monotonic()
        played, _ = play(gap, view, speed=1.0)
        took = time.monotonic() - start
        assert played.sent == 3 and played.gaps == 1 and played.log_s > 1e8
        assert MAX_GAP_S * 0.9 <= took < MAX_GAP_S + 3  # the pause, played as MAX_GAP_S
    finally:
        view.close()


def test_play_ends_when_its_server_is_gone(tmp_path):
    from runbot_hw.errors import RunbotError

    view = LiveView(parse_address("0"))
    view._process.kill()
    with pytest.raises(RunbotError, match="server process ended"):
        wait_for_client(view, lambda: None, poll_s=0.05)
    view.close()


def test_the_url_of_an_ipv6_view_has_its_brackets_and_names_print_safely():
    view = LiveView(parse_address("[::1]:0"))
    try:
        assert view.url.startswith("ws://[::1]:")
    finally:
        view.close()
    assert printable("bad\udcffname\x1b") == "bad\\udcffname\\x1b"


def test_a_huge_integer_rate_is_refused_not_a_crash():
    from runbot_hw.daemon.command_table import CommandRefused, check_rate

    for value in (10**400, float("nan"), True, "0.001", -1.0):
        with pytest.raises(CommandRefused, match="learning rate"):
            check_rate(value)
    assert check_rate(0.001) == 0.001 and check_rate(2) == 2.0 and isinstance(check_rate(2), float)


def test_the_longest_note_fits_one_request_line_however_it_is_encoded():
    from runbot_hw.daemon.command_table import NOTE_MAX_CHARS, check_note
    from runbot_hw.daemon.control_socket import MAX_LINE

    for char in ("x", "中", "😀"):
        text = check_note(char * NOTE_MAX_CHARS)
        for ascii_only in (True, False):
            line = json.dumps({"cmd": "note", "text": text}, ensure_ascii=ascii_only)
            assert len(line.encode()) + 1 <= MAX_LINE, (char, ascii_only)


def test_paths_from_a_config_are_escaped_on_the_terminal(tmp_path, capfd):
    from runbot_hw.cli import main
    from runbot_hw.config.shipped_files import SHIPPED

    config = tmp_path / "c.yaml"  # the shipped config, logging into a folder named to attack
    config.write_text((SHIPPED / "config" / "runbot.yaml").read_text()
                      + f'\nlog_dir: "{tmp_path}/logs\\x1b]0;PWNED\\x07"\n')
    assert main(["sim", "--duration", "0.1", "--config", str(config)]) == 0
    assert main(["run", "--board", "sim://", "--fast", "--duration", "0.1", "--no-socket",
                 "--config", str(config)]) == 0
    captured = capfd.readouterr()
    assert "\x1b" not in captured.out + captured.err and "\x07" not in captured.err
    assert "\\x1b]0;PWNED\\x07" in captured.out


def test_log_info_json_is_strict_json_whatever_the_metadata_holds(tmp_path, capsys):
    from runbot_hw.cli import main

    log = tmp_path / "nan.mcap"
    runbot_like(log, {"run": {"note": "NaN"}, "time": {"base": "Infinity"},
                      "result": {"ticks": "1e400"}}, [{"a_as": 0.1}])
    assert main(["log", "info", "--json", str(log)]) == 0
    info = json.loads(capsys.readouterr().out, parse_constant=pytest.fail)
    assert info["run"]["note"] is None and info["time"]["base"] is None
    assert main(["log", "cat", str(log)]) == 0
    json.loads(capsys.readouterr().out.splitlines()[0], parse_constant=pytest.fail)


def test_merge_takes_each_part_once_and_never_writes_over_one(simulated_walk, tmp_path, capsys):
    for argv in ([str(simulated_walk), str(simulated_walk)],
                 [str(simulated_walk), "-o", str(simulated_walk)]):
        if "-o" not in argv:
            argv += ["-o", str(tmp_path / "m.mcap")]
        code, err = run_cli(capsys, "log", "merge", *argv)
        assert code == 2 and str(simulated_walk) in one_error_line(err), argv
    assert not (tmp_path / "m.mcap").exists()


def test_a_replay_of_a_simulated_log_keeps_its_time_and_has_its_own_provenance(
        simulated_walk, tmp_path):
    from runbot_hw.cli import main
    from runbot_hw.recording.reader import log_metadata, messages

    outs = [tmp_path / f"r{n}.mcap" for n in range(2)]
    for out in outs:
        assert main(["-q", "replay", str(simulated_walk), "-o", str(out)]) == 0
    first, second = ([(m.topic, m.log_ns, m.data) for m in messages(out)] for out in outs)
    assert first == second and first[0][1] == 946684800000000000  # the simulated epoch
    record = log_metadata(outs[0])["provenance"]
    assert record["command"].startswith("runbot -q replay")
    assert record["files"]["log"]["path"] == str(simulated_walk)
    assert log_metadata(outs[0])["time"]["base"] == "simulated"


def test_a_bad_tag_names_itself_shortly(capsys):
    code, err = run_cli(capsys, "sim", "--no-log", "--tag", "k=" + "\x07" * 100_000)
    assert code == 2 and len(one_error_line(err)) < 400


def test_a_fifo_or_a_device_given_to_plot_is_refused_before_anything_reads_it(tmp_path):
    """Its provenance hashes the log: that read must not wait for a FIFO's writer or run
    through an endless device."""
    import os
    import subprocess
    import sys

    from runbot_hw.provenance import file_digest

    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    assert file_digest(fifo)["sha256"] is None and file_digest(Path("/dev/zero"))["sha256"] is None
    for given in (fifo, Path("/dev/zero")):
        done = subprocess.run([sys.executable, "-m", "runbot_hw.cli", "log", "plot", str(given),
                               "-o", str(tmp_path / "p.png")], capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 2, done.stderr
        assert "not a MCAP log" in one_error_line(done.stderr)


@pytest.mark.parametrize("argv", [
    ["log", "list", "--until", "0001-01-01T00:00+01:00"],
    ["log", "list", "--since", "9999-12-31T23:59:59-01:00"],
    ["log", "list", "--since", ""],
    ["log", "list", "--until", ""],
    ["log", "list", ""],
    ["log", "plot", "", "-o", "x.png"],
])
def test_times_past_the_calendar_and_empty_values_are_one_line(capsys, argv):
    code, err = run_cli(capsys, *argv)
    assert code == 2 and one_error_line(err)


def test_play_of_an_empty_window_says_so(simulated_walk, capsys):
    for window in (["--from", "100"], ["--to", "0"]):
        code, err = run_cli(capsys, "log", "play", str(simulated_walk), "--no-wait", "--live",
                            "127.0.0.1:0", *window)
        assert code == 3 and "no message from" in one_error_line(err)
    code, err = run_cli(capsys, "log", "play", str(simulated_walk), "--no-wait", "--live", "")
    assert code == 2 and "--live" in one_error_line(err)


def test_play_of_a_window_whose_messages_are_all_skipped_says_that_not_empty(tmp_path, capsys):
    log = tmp_path / "cdr.mcap"
    runbot_like(log, {}, [b"\x00\x01"] * 3, encoding="cdr")
    from runbot_hw.cli import main

    code = main(["log", "play", str(log), "--no-wait", "--live", "127.0.0.1:0"])
    assert code == 0 and "3 skipped" in capsys.readouterr().out


def test_an_output_name_of_legal_length_is_written(simulated_walk, tmp_path, capsys):
    """The private folder it is written in beside it takes a shorter name than the output."""
    for name in ("x" * 240 + ".png", "é" * 125 + ".png"):  # 244 and 254 bytes
        out = tmp_path / name
        code, err = run_cli(capsys, "log", "plot", str(simulated_walk), "-o", str(out))
        assert code == 0, err
        assert out.read_bytes().startswith(b"\x89PNG")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ("x" * 240 + ".png", "é" * 125 + ".png"))  # no private folder left behind


def test_a_log_named_twice_is_listed_once(simulated_walk, capsys):
    folder = simulated_walk.parent
    code, out, _err = listed(capsys, str(folder), str(folder), str(simulated_walk))
    assert code == 0
    assert sum(simulated_walk.name in line for line in out.splitlines()) == 1
