"""Foxglove as the console: a WebSocket client speaking the Foxglove protocol reads and sets the
run's parameters and calls its services; every change reaches the loop through the control
socket, is an event at its tick, and the run replays bit for bit."""

from __future__ import annotations

import json
import signal
import socket
import struct
import subprocess
import sys
import time
from typing import Any

import pytest
from processes import wait_for_log

from runbot_hw.cli import main
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.recording.reader import read_log

websockets = pytest.importorskip("websockets")
from websockets.sync.client import connect  # noqa: E402

MOCK = SHIPPED / "config" / "mock.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class FoxgloveClient:
    """The parts of the Foxglove WebSocket protocol a console uses: parameters (JSON ops)
    and service calls (binary op 2 out, op 3 back)."""

    def __init__(self, ws: object) -> None:
        self.ws: Any = ws
        self.info = self.next_op("serverInfo")
        self.services = {s["name"]: s for s in self.next_op("advertiseServices")["services"]}
        self.calls = 0

    def next_op(self, op: str) -> dict:
        while True:
            message = self.ws.recv(timeout=20)
            if isinstance(message, str) and json.loads(message)["op"] == op:
                return json.loads(message)

    def parameters(self, names: list[str]) -> dict:
        self.ws.send(json.dumps({"op": "getParameters", "parameterNames": names, "id": "g"}))
        return {p["name"]: p["value"] for p in self.next_op("parameterValues")["parameters"]}

    def set(self, name: str, value: object) -> dict:
        self.ws.send(json.dumps({"op": "setParameters", "id": "s",
                                 "parameters": [{"name": name, "value": value}]}))
        return {p["name"]: p["value"] for p in self.next_op("parameterValues")["parameters"]}

    def call(self, service: str, body: dict) -> dict:
        self.calls += 1
        encoding = b"json"
        self.ws.send(struct.pack("<BIII", 2, self.services[service]["id"], self.calls,
                                 len(encoding)) + encoding + json.dumps(body).encode())
        while True:
            message = self.ws.recv(timeout=20)
            if isinstance(message, bytes) and message[0] == 3:
                _, _, call, length = struct.unpack_from("<BIII", message)
                assert call == self.calls
                return json.loads(message[13 + length:])
            if isinstance(message, str) and json.loads(message)["op"] == "serviceCallFailure":
                return {"failure": json.loads(message)["message"]}


def test_w_set_three_times_from_foxglove_and_a_note_from_ctl_replay_bit_for_bit(tmp_path):
    port, sock = free_port(), tmp_path / "ctl.sock"
    daemon = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", str(MOCK), "--duration", "8",
         "--socket", str(sock), "--live", f"127.0.0.1:{port}", "--console", "--learn-im",
         "--log-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_log(tmp_path, "run-*.mcap", daemon)
        for _ in range(100):  # the socket is bound just after the log starts
            if sock.exists():
                break
            time.sleep(0.05)
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                     open_timeout=20) as ws:
            drive_the_console(FoxgloveClient(ws), sock)
    finally:
        _out, err = daemon.communicate(timeout=60)
    assert daemon.returncode == 0, err
    check_the_log(tmp_path)


def drive_the_console(client: FoxgloveClient, sock) -> None:
    """Three w from Foxglove, the IM's rate, a note from ctl and one from Foxglove, refusals."""
    assert {"parameters", "services"} <= set(client.info["capabilities"])
    assert set(client.services) == {"start", "stop", "estop", "reset", "note"}
    assert client.parameters(["w"]) == {"w": 0.05}
    for w in (0.06, 0.07, 0.08):
        assert client.set("w", w)["w"] == w
        time.sleep(0.3)
    assert client.set("im_learning_rate", 0.001)["im_learning_rate"] == 0.001
    assert main(["ctl", "--socket", str(sock), "note", "ctl", "note"]) == 0
    assert "tick" in client.call("note", {"text": "from Foxglove"})
    assert "failure" in client.call("note", {"text": ""})
    assert client.set("w", 5.0)["w"] == 0.08  # refused by the loop: unchanged


def check_the_log(folder) -> None:
    (log_path,) = folder.glob("run-*.mcap")
    events = list(read_log(log_path).topic("/runbot/events"))
    set_w = [e for e in events if e["kind"] == "set_w"]
    assert [e["data"]["w"] for e in set_w] == [0.06, 0.07, 0.08]
    assert [e["data"]["note"] for e in events if e["kind"] == "note"] == \
        ["ctl note", "from Foxglove"]
    assert [e["data"]["im_rate"] for e in events if e["kind"] == "set_im_rate"] == [0.001]
    assert all(isinstance(e["tick"], int) for e in set_w)
    assert [e["tick"] for e in set_w] == sorted(e["tick"] for e in set_w)
    assert main(["-q", "replay", "--check", str(log_path)]) == 0


def test_without_console_foxglove_watches_and_can_only_estop(tmp_path):
    port, sock = free_port(), tmp_path / "ctl.sock"
    daemon = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", str(MOCK), "--duration", "20",
         "--socket", str(sock), "--live", f"127.0.0.1:{port}", "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_log(tmp_path, "run-*.mcap", daemon)
        for _ in range(100):
            if sock.exists():
                break
            time.sleep(0.05)
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                     open_timeout=20) as ws:
            client = FoxgloveClient(ws)
            assert set(client.services) == {"estop"}
            assert client.parameters(["w"]) == {"w": 0.05}
            assert client.set("w", 0.07)["w"] == 0.05  # refused: read-only
            assert client.call("estop", {}) == {"state": "latched"}
        daemon.send_signal(signal.SIGTERM)
    finally:
        _out, err = daemon.communicate(timeout=60)
    assert daemon.returncode == 1, err  # ended latched in the estop's fault
    (log_path,) = tmp_path.glob("run-*.mcap")
    kinds = [e["kind"] for e in read_log(log_path).topic("/runbot/events")]
    assert "set_w" not in kinds and "fault" in kinds


def test_console_needs_live_and_a_socket(capsys):
    from hostile import one_error_line, run_cli

    code, err = run_cli(capsys, "run", "--config", str(MOCK), "--duration", "1", "--console")
    assert code == 2 and "--console needs --live" in one_error_line(err)


def test_without_a_control_socket_the_view_has_no_console(tmp_path):
    from runbot_hw.live.console import Console

    watcher = Console(tmp_path / "nobody.sock")
    assert "--console" in watcher.set("w", 0.1) and watcher.services == ("estop",)
    with pytest.raises(ValueError, match="--console"):
        watcher.call("start", b"")
    console = Console(tmp_path / "nobody.sock", control=True)
    assert console.values() == {}
    assert console.set("w", 0.1) is not None and "did not answer" in console.set("w", 0.1)
    assert console.set("speed", 1) == "unknown parameter 'speed'; parameters: w, gait, " \
        "im_learning_rate"
    with pytest.raises(ValueError, match="unknown service"):
        console.call("explode", b"{}")
