"""Hostile suite, inputs: YAML files, board URLs, FANN files, command-line numbers and control
socket lines. Each case must end in a clear error of the documented kind, or in a correct
result with every number finite; any other exception fails the test (a traceback for a
user)."""

from __future__ import annotations

import asyncio
import json
import re
import socket
import threading
import time
from dataclasses import replace

import pytest
from hostile import all_finite, one_error_line, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from project import PROJECT_ROOT

from firmware_io.board import Board, open_board
from firmware_io.errors import BoardConfigError
from runbot_hw.config.run_config import load_config, load_gaits, load_im
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.control_client import request
from runbot_hw.controller.calibration import load_calibration
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.command_table import BY_NAME, REQUESTS
from runbot_hw.daemon.control_socket import parse_request
from runbot_hw.errors import ConfigError
from runbot_hw.offline.fann_files import from_fann, load_fann, to_fann

CAL = SHIPPED / "calibration"
MOCK = SHIPPED / "config" / "mock.yaml"
FILES = {
    "calibration": (CAL / "sim.yaml", load_calibration),
    "gaits": (CAL / "gaits.yaml", load_gaits),
    "im": (CAL / "im" / "paper-table2.yaml", load_im),
}
HOSTILE_VALUES = [".nan", ".inf", "-.inf", "1e999", "-1e999", "-1", "0", "1e12", "-1e12",
                  "'text'", "true", "[]", "{}", "null", "999999999999999999999999999999999"]
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.])")

# -- YAML ------------------------------------------------------------------------------------


def mutate_number(text: str, index: int, value: str) -> str:
    matches = list(NUMBER.finditer(text))
    m = matches[index % len(matches)]
    return text[:m.start()] + value + text[m.end():]


@pytest.mark.parametrize("kind", FILES)
@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(index=st.integers(0, 10_000), value=st.sampled_from(HOSTILE_VALUES))
def test_yaml_number_mutations_are_refused_or_finite(tmp_path, kind, index, value):
    path, load = FILES[kind]
    bad = tmp_path / path.name
    bad.write_text(mutate_number(path.read_text(), index, value))
    refused_by_name_or_finite(load, bad)


def refused_by_name_or_finite(load, bad):
    """Loading ``bad`` is a ConfigError naming the file, or gives only finite numbers."""
    try:
        loaded = load(bad)
    except ConfigError as exc:
        assert str(bad) in str(exc)
        return
    all_finite(loaded)


@pytest.mark.parametrize("kind", FILES)
@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_yaml_byte_damage_is_refused_or_finite(tmp_path, kind, data):
    path, load = FILES[kind]
    raw = bytearray(path.read_bytes())
    how = data.draw(st.sampled_from(["flip", "truncate", "insert"]))
    at = data.draw(st.integers(0, len(raw) - 1))
    if how == "flip":
        raw[at] ^= data.draw(st.integers(1, 255))
    elif how == "truncate":
        del raw[at:]
    else:
        raw[at:at] = data.draw(st.binary(min_size=1, max_size=8))
    bad = tmp_path / path.name
    bad.write_bytes(bytes(raw))
    refused_by_name_or_finite(load, bad)


STRUCTURAL = {
    "not UTF-8": (b"version: 1\nrobot: \xff\xfe\n", "not UTF-8"),
    "duplicate key": (b"version: 1\nversion: 1\n", "appears twice"),
    "non-string key": (b"version: 1\n1: 2\n", "not a string"),
    "list key": (b"version: 1\n? [a, b]\n: 1\n", "not a string"),
    "deep nesting": (b"a: " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested"),
    "deep mappings": (b"".join(b"  " * i + b"k:\n" for i in range(40)) + b"  " * 40 + b"1\n",
                      "nested"),
    "not a mapping": (b"- 1\n- 2\n", "must be a YAML mapping"),
    "empty": (b"", "must be a YAML mapping"),
    "malformed": (b"a: [1, 2\n", "malformed YAML"),
    "alias bomb": (b"l0: &l0 [1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + b"".join(
        b"l%d: &l%d [" % (i, i) + b", ".join([b"*l%d" % (i - 1)] * 9) + b"]\n"
        for i in range(1, 12)), "key '"),
    "huge": (b"a: " + b"1" * (2 << 20) + b"\n", "bytes"),
}


@pytest.mark.parametrize("kind", FILES)
@pytest.mark.parametrize("case", STRUCTURAL)
def test_yaml_structure_is_refused_naming_the_file(tmp_path, kind, case):
    text, message = STRUCTURAL[case]
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(text)
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        FILES[kind][1](bad)
    assert str(bad) in str(info.value)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("w", ".nan", "finite"), ("w", ".inf", "finite"), ("w", "5", "[-1, 1]"),
    ("rate_hz", ".nan", "finite"), ("rate_hz", "0", "rate"), ("rate_hz", "1e9", "rate"),
    ("log_rotate_mb", "0", "log_rotate_mb"), ("log_rotate_mb", ".inf", "finite"),
    ("log_rotate_min", "-1", "log_rotate_min"), ("board", "3", "a string"),
    ("gait", "[]", "a string"), ("calibration", "7", "a string"), ("surprise", "1", "unknown"),
])
def test_config_values_are_refused_naming_the_key(tmp_path, capsys, key, value, message):
    text = MOCK.read_text().replace("../", str(PROJECT_ROOT) + "/")
    lines = [line for line in text.splitlines() if not line.startswith(f"{key}:")]
    bad = tmp_path / "bad.yaml"
    bad.write_text("\n".join([*lines, f"{key}: {value}"]) + "\n")
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        build_pipeline(load_config(bad))
    assert str(bad) in str(info.value)
    code, err = run_cli(capsys, "run", "--config", str(bad), "--duration", "1", "--no-socket")
    assert code == 2 and str(bad) in one_error_line(err)


# -- board URLs ----------------------------------------------------------------------------

URL_KEYS = ["track", "seed", "robot", "noise", "irregularity", "realtime", "jig", "lean_deg",
            "lean_from_m", "lockstep", "kinematic", "fault", "baud", "watchdog_ms", "source",
            "emulate", "firmware", "sha256", "ad", "da", "trak", "sed", "physics", ""]
URL_VALUES = ["1", "0", "-1", "nan", "inf", "-inf", "1e999", "99999999999999999999999", "",
              "x", "level", "sim", "mock", "nan:accel@1", "stuck:lhip@-1", "disconnect@x",
              "lhip:0,lknee:1", "lhip:99", "%00", "1.5", "yes", "sim://", "foo"]


@settings(max_examples=300, deadline=None)
@given(scheme=st.sampled_from(["mock", "sim", "serial", "usbdux", "nope", ""]),
       location=st.sampled_from(["", "emulate", "/dev/null", "loop://", "x"]),
       pairs=st.lists(st.tuples(st.sampled_from(URL_KEYS), st.sampled_from(URL_VALUES)),
                      max_size=4))
def test_board_url_mutations_are_refused_by_name_or_build_a_finite_board(scheme, location,
                                                                          pairs):
    query = "&".join(f"{k}={v}" for k, v in pairs)
    url = f"{scheme}://{location}" + (f"?{query}" if query else "")
    try:
        board = open_board(url, rate_hz=250.0)
    except BoardConfigError as exc:
        assert str(exc)
        return
    assert isinstance(board, Board) and not board.is_open
    all_finite({k: v for k, v in vars(board).items() if isinstance(v, float)})
    board.close()


@pytest.mark.parametrize(("url", "message"), [
    ("mock://?seed=1&seed=2", "more than once"),
    ("sim://?trak=1", "does not understand"),
    ("serial:///dev/ttyS0?buad=9600", "does not understand"),
    ("usbdux://?frimware=x", "does not understand"),
    ("sim://?noise=nan", "not a finite number"),
    ("sim://?lean_deg=inf", "not a finite number"),
    ("sim://?seed=-1", "expected a value in"),
    ("mock://?noise=-1", "expected a value in"),
    ("serial:///dev/ttyS0?watchdog_ms=0", "expected a value in"),
    ("usbdux://?ad=lhip:0,lhip:1", "given twice"),
    ("usbdux://?da=lhip:9", "distinct, 0–3"),
    ("mock://?fault=stuck:lhip@-1", ">= 0"),
])
def test_board_url_errors_name_the_option(url, message):
    with pytest.raises(BoardConfigError, match=re.escape(message)):
        open_board(url)


@pytest.mark.parametrize(("text", "message"), [
    ("hip_gear: 1.1\n", "unknown physical parameter 'hip_gear'"),
    ("hip_gear_nm: fast\n", "hip_gear_nm: expected a number"),
    ("hip_gear_nm: true\n", "hip_gear_nm: expected a number"),
    ("hip_gear_nm: .nan\n", "hip_gear_nm=nan is outside"),
    ("hip_gear_nm: 9\n", "hip_gear_nm=9.0 is outside 0.2–1.5"),
    ("hip_gear_nm: 1.1\nhip_gear_nm: 1.2\n", "line 2: 'hip_gear_nm' appears twice"),
    ("hip_gear_nm: [1, 2]\n", "line 1: expected name: number"),
    ("a: &x [1]\nb: *x\n", "line 1: expected name: number"),
    ("- 1\n- 2\n", "must be a mapping"),
    ("hip_gear_nm: [\n", "not a YAML physics file"),
    ("hip_gear_nm: !!python/object:os.system 1\n", "not a YAML physics file"),
    ("x: 1\n" * 20000, "larger than"),
])
def test_physics_files_are_refused_naming_the_file_and_key(tmp_path, text, message):
    path = tmp_path / "robot-physics.yaml"
    path.write_text(text)
    with pytest.raises(BoardConfigError) as exc:
        open_board(f"sim://?physics={path}")
    assert str(exc.value).startswith(str(path)) and message in str(exc.value), exc.value


def test_a_physics_file_that_cannot_be_read_is_one_error_line(tmp_path, capsys):
    path = tmp_path / "robot-physics.yaml"
    path.write_bytes(b"\xff\xfe\x00binary")
    for bad, message in ((tmp_path / "none.yaml", "No such file"), (tmp_path, "directory"),
                         (path, "not a YAML physics file"),
                         (tmp_path / ("x" * 300), "File name too long")):
        code, err = run_cli(capsys, "sim", "--physics", str(bad), "--duration", "0.1",
                            "--no-log")
        line = one_error_line(err)
        assert code == 2 and str(bad) in line and message in line, err


def test_non_finite_ubc_zero_pulse_is_refused_by_every_board():
    for url in ("mock://", "sim://", "serial:///dev/ttyS0", "usbdux://"):
        for bad in (float("nan"), float("inf"), 50.0, 1e9):
            with pytest.raises(BoardConfigError, match="ubc_zero_pulse_us"):
                open_board(url, ubc_zero_pulse_us=bad)


# -- FANN ----------------------------------------------------------------------------------

FANN_TEXT = to_fann(load_im(CAL / "im" / "paper-table2.yaml"))


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_fann_mutations_are_refused_or_finite(data):
    lines = FANN_TEXT.splitlines()
    how = data.draw(st.sampled_from(["drop line", "truncate", "number", "flip"]))
    if how == "drop line":
        del lines[data.draw(st.integers(0, len(lines) - 1))]
        text = "\n".join(lines)
    elif how == "truncate":
        text = FANN_TEXT[:data.draw(st.integers(0, len(FANN_TEXT)))]
    elif how == "number":
        text = mutate_number(FANN_TEXT, data.draw(st.integers(0, 10_000)),
                             data.draw(st.sampled_from(["nan", "1e999", "-1", "0", "x", "2",
                                                        "13", "1.5", "99999"])))
    else:
        at = data.draw(st.integers(0, len(FANN_TEXT) - 1))
        text = FANN_TEXT[:at] + data.draw(st.characters(max_codepoint=127)) + FANN_TEXT[at + 1:]
    try:
        weights = from_fann(text, "m.net", "m")
    except ConfigError as exc:
        assert "m.net" in str(exc)
        return
    all_finite(weights)
    assert not weights.shape_problems()


@pytest.mark.parametrize(("edit", "message"), [
    (lambda t: t.replace("layer_sizes=13 4 2", "layer_sizes=13 4 3"), "layer_sizes"),
    (lambda t: t.replace("layer_sizes=13 4 2", "layer_sizes=5 4 2"), "layer_sizes"),
    (lambda t: t.replace("layer_sizes=13 4 2", "layer_sizes=13 x 2"), "malformed"),
    (lambda t: t.replace("layer_sizes=13 4 2", "layer_sizes=13 4"), "three layers"),
    (lambda t: t.replace("num_layers=3", "num_layers=4"), "3 layers"),
    (lambda t: t[: len(t) // 2], "lacks"),
    (lambda t: "garbage\n" + t, "not a FANN"),
])
def test_fann_files_of_another_shape_are_clear_errors(tmp_path, capsys, edit, message):
    assert "layer_sizes=13 4 2" in FANN_TEXT
    bad = tmp_path / "bad.net"
    bad.write_text(edit(FANN_TEXT))
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_fann(bad)
    code, err = run_cli(capsys, "im", "import", str(bad), "--out", str(tmp_path / "x.yaml"))
    assert code == 2 and str(bad) in one_error_line(err)
    assert not (tmp_path / "x.yaml").exists()


def test_fann_binary_and_directory_inputs(tmp_path):
    (tmp_path / "bin.net").write_bytes(b"\x00\xff" * 100)
    with pytest.raises(ConfigError, match="not ASCII"):
        load_fann(tmp_path / "bin.net")
    with pytest.raises(ConfigError, match="directory"):
        load_fann(tmp_path)


# -- command-line numbers ----------------------------------------------------------------

BAD_FLAGS = [
    ("run", "--duration", "inf"), ("run", "--duration", "nan"), ("run", "--duration", "-1"),
    ("run", "--cpu", "-1"), ("run", "--cpu", "x"), ("run", "--rate", "0"),
    ("run", "--rate", "5000"), ("run", "--w", "nan"), ("run", "--w", "7"),
    ("run", "--heartbeat", "0"), ("sim", "--seed", "-1"), ("sim", "--duration", "inf"),
    ("sim", "--lean", "nan"), ("sim", "--lean", "400"), ("sim", "--w", "inf"),
    ("train-im", "x.mcap", "--out", "o.yaml", "--epochs", "-1"),
    ("train-im", "x.mcap", "--out", "o.yaml", "--restarts", "0"),
    ("train-im", "x.mcap", "--out", "o.yaml", "--learning-rate", "nan"),
    ("train-im", "x.mcap", "--out", "o.yaml", "--max-patterns", "0"),
    ("experiment", "exp1", "--runs", "-1"), ("experiment", "exp1", "--jobs", "0"),
    ("experiment", "exp1", "--w", "0.1,nan"), ("experiment", "exp1", "--w", "0.1,,0.2"),
    ("replay", "x.mcap", "--w", "nan"), ("calibrate", "--drive", "inf"),
    ("run", "--ubc-start-deg", "nan"), ("sim", "--ubc-start-deg", "200"),
    ("sim", "--ubc-start-deg", "front"),
    ("experiment", "lean-map", "--leans", "200"), ("experiment", "lean-map", "--leans", "nan"),
    ("experiment", "lean-map", "--slopes", "1,x"),
]


@pytest.mark.parametrize("argv", BAD_FLAGS, ids=lambda a: " ".join(a))
def test_numeric_flags_are_usage_errors(capsys, argv):
    code, err = run_cli(capsys, *argv)
    assert code == 2 and "error: argument" in err


def test_ctl_exit_statuses(tmp_path, capsys):
    code, err = run_cli(capsys, "ctl", "status", "--socket", str(tmp_path / "none.sock"))
    assert code == 3 and "no daemon answers" in err
    code, err = run_cli(capsys, "ctl", "set", "w", "x")
    assert code == 2 and "not a number" in err
    code, err = run_cli(capsys, "ctl", "fly", "away")
    assert code == 2


# -- control socket ------------------------------------------------------------------------

json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=3),
    max_leaves=10)


@settings(max_examples=300, deadline=None)
@given(line=st.one_of(
    st.binary(max_size=200),
    json_values.map(lambda v: json.dumps(v).encode()),
    st.builds(lambda cmd, key, value: json.dumps({"cmd": cmd, "key": key, "value": value}
                                                 ).encode(),
              st.sampled_from([*sorted(REQUESTS), "fly", ""]),
              st.sampled_from(["w", "gait", "x"]), json_values)))
def test_socket_lines_parse_or_are_refused_with_a_reason(line):
    try:
        cmd, arg = parse_request(line)
    except ValueError as exc:
        assert str(exc)
        return
    assert cmd in BY_NAME
    if cmd == "set_w":
        assert -1.0 <= arg <= 1.0


def test_hostile_socket_lines_get_an_error_and_the_connection_stays_usable(tmp_path):
    from runbot_hw.daemon.process import run_daemon

    config = replace(load_config(MOCK), log_dir=tmp_path)
    sock = tmp_path / "ctl.sock"
    box = {}
    thread = threading.Thread(target=lambda: box.setdefault(
        "r", asyncio.run(run_daemon(config, 2.0, socket_path=sock))))
    thread.start()
    for _ in range(200):
        if sock.exists():
            break
        time.sleep(0.02)
    hostile = [
        b"[" * 2000 + b"]" * 2000,
        b'{"cmd": "set", "key": "w", "value": ' + b"9" * 400 + b"}",
        b'{"cmd": "set", "key": "w", "value": 1e999}',
        b'{"cmd": "set", "key": "w", "value": NaN}',
        b'{"cmd": "set", "key": "w", "value": 0.5e1}',
        b'{"cmd": "set", "key": "gait", "value": {"a": 1}}',
        b'{"cmd": {"cmd": "status"}}',
        b"\xff\xfe\x00",
    ]
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as raw:
        raw.connect(str(sock))
        stream = raw.makefile("rb")
        for line in hostile:
            raw.sendall(line + b"\n")
            reply = json.loads(stream.readline())
            assert reply["ok"] is False and reply["kind"] == "input", (line[:40], reply)
        raw.sendall(b'{"cmd": "status"}\n')
        assert json.loads(stream.readline())["result"]["state"] == "running"
    reply = request(sock, {"cmd": "status"})
    assert reply["ok"] and reply["result"]["w"] == config.w  # nothing reached the loop
    thread.join(10)
    assert box["r"].loop.fault is None


def test_socket_path_that_is_not_a_socket_is_never_replaced(tmp_path, capsys):
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    code, err = run_cli(capsys, "run", "--config", str(MOCK), "--duration", "1",
                        "--socket", str(precious), "--log-dir", str(tmp_path))
    assert code == 2 and "not a socket" in one_error_line(err)
    assert precious.read_text() == "keep me"
    code, err = run_cli(capsys, "run", "--config", str(MOCK), "--duration", "1",
                        "--socket", str(tmp_path / "no" / "dir" / "c.sock"),
                        "--log-dir", str(tmp_path))
    assert code == 2 and "does not exist" in err and not (tmp_path / "no").exists()
    assert not list(tmp_path.glob("*.mcap"))  # refused before anything started


def test_a_second_daemon_on_the_same_socket_is_refused(tmp_path, capsys):
    from runbot_hw.daemon.process import run_daemon

    config = replace(load_config(MOCK), log_dir=tmp_path / "a")
    (tmp_path / "a").mkdir()
    sock = tmp_path / "ctl.sock"
    thread = threading.Thread(target=lambda: asyncio.run(run_daemon(config, 2.0,
                                                                    socket_path=sock)))
    thread.start()
    for _ in range(200):
        if sock.exists():
            break
        time.sleep(0.02)
    code, err = run_cli(capsys, "run", "--config", str(MOCK), "--duration", "1",
                        "--socket", str(sock), "--log-dir", str(tmp_path))
    thread.join(10)
    assert code == 2 and "another daemon is running" in err
    # a socket left by a daemon that was killed is taken over
    left = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    left.bind(str(tmp_path / "dead.sock"))
    left.close()
    code, err = run_cli(capsys, "run", "--config", str(MOCK), "--duration", "0.2",
                        "--socket", str(tmp_path / "dead.sock"), "--log-dir", str(tmp_path))
    assert code == 0, err


def test_yaml_given_as_a_directory_or_missing(tmp_path):
    with pytest.raises(ConfigError, match="directory"):
        load_calibration(tmp_path)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "none.yaml")


@pytest.mark.parametrize(("argv", "message"), [
    (["run", "--config", "mok", "--duration", "0.1"], "shipped: mock, runbot"),
    (["sim", "--im", "papr", "--duration", "0.1"], "shipped: paper-table2, sim-level"),
    (["run", "--calibration", "simm", "--duration", "0.1", "--no-socket"],
     "shipped: mock, sim"),
    (["run", "--calibration", "gaits", "--duration", "0.1", "--no-socket"],
     "shipped: mock, sim"),
])
def test_a_misspelt_shipped_name_lists_the_shipped_ones(capsys, argv, message):
    code, err = run_cli(capsys, *argv)
    assert code == 2 and message in one_error_line(err)


def test_json_for_an_experiment_that_does_not_print_it_is_refused(capsys):
    """--json belongs to learn-w; exp1 refuses it rather than ignore it."""
    code, err = run_cli(capsys, "experiment", "exp1", "--runs", "1", "--json")
    assert code == 2 and "unrecognized arguments: --json" in err and "Traceback" not in err
