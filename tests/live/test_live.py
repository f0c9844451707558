"""The live view: a WebSocket client speaking the Foxglove protocol subscribes to a running
daemon's /runbot/tick and decodes what arrives against the log's own schema."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
from dataclasses import replace

import pytest

from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.process import run_daemon
from runbot_hw.errors import ConfigError
from runbot_hw.live.view import LiveView, parse_address
from runbot_hw.recording.schemas import TICK_SCHEMA

websockets = pytest.importorskip("websockets")


def conforms(value, schema) -> bool:
    """The schema's declared types, checked recursively (the subset our schemas use)."""
    kinds = schema.get("type")
    if kinds is not None:
        names = kinds if isinstance(kinds, list) else [kinds]
        python = {"object": dict, "array": list, "integer": int, "number": (int, float),
                  "string": str, "null": type(None), "boolean": bool}
        if not any(isinstance(value, python[n]) for n in names):
            return False
    if isinstance(value, dict):
        for key, sub in schema.get("properties", {}).items():
            if key in value and not conforms(value[key], sub):
                return False
    return True


async def first_ticks(port: int, n: int) -> tuple[dict, list[dict]]:
    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1"]) as ws:
        channels: dict = {}
        while not channels:
            message = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if message["op"] == "advertise":
                channels = {c["topic"]: c for c in message["channels"]}
        tick = channels["/runbot/tick"]
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": 1, "channelId": tick["id"]}]}))
        ticks = []
        while len(ticks) < n:
            data = await asyncio.wait_for(ws.recv(), 5)
            if isinstance(data, bytes):
                op, subscription, _time = struct.unpack_from("<BIQ", data)
                assert op == 1 and subscription == 1
                ticks.append(json.loads(data[13:]))
        return tick, ticks


def test_a_foxglove_client_sees_live_ticks_with_the_logs_schema(tmp_path):
    live = LiveView(parse_address("0"))
    config = replace(load_config(SHIPPED / "config" / "mock.yaml"), log_dir=tmp_path)
    box = {}
    daemon = threading.Thread(target=lambda: box.setdefault(
        "r", asyncio.run(run_daemon(config, 3.0, live=live))))
    daemon.start()
    channel, ticks = asyncio.run(first_ticks(live.port, 20))
    daemon.join(15)
    live.close()
    assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
    assert json.loads(channel["schema"]) == TICK_SCHEMA
    assert all(conforms(t, TICK_SCHEMA) for t in ticks)
    numbers = [t["tick"] for t in ticks]
    assert numbers == sorted(numbers) and len(set(numbers)) == 20
    assert box["r"].loop.fault is None
    assert live.status()["published"] >= 20


def test_live_addresses():
    assert str(parse_address("8765")) == "127.0.0.1:8765"
    assert str(parse_address("0.0.0.0:9000")) == "0.0.0.0:9000"
    assert str(parse_address("[::1]:9000")) == "::1:9000"
    for bad in ("x", "1:2:x", "70000"):
        with pytest.raises(ConfigError, match="--live"):
            parse_address(bad)
    taken = LiveView(parse_address("0"))
    with pytest.raises(ConfigError, match="cannot serve there"):
        LiveView(parse_address(str(taken.port)))
    taken.close()


def test_sim_live_paces_in_real_time_unless_fast(tmp_path, capsys):
    import time

    from runbot_hw.cli import main

    assert main(["sim", "--live", "0", "--no-log", "--duration", "1"]) == 2
    assert "drop --no-log" in capsys.readouterr().err
    t0 = time.monotonic()
    assert main(["sim", "--live", "0", "--duration", "1", "--log-dir", str(tmp_path)]) == 0
    assert time.monotonic() - t0 >= 0.95  # 1 s of simulated time took 1 s
    assert "live view: ws://127.0.0.1:" in capsys.readouterr().err
    t0 = time.monotonic()
    assert main(["sim", "--live", "0", "--fast", "--duration", "3", "--log-dir",
                 str(tmp_path)]) == 0
    assert time.monotonic() - t0 < 2.5


def _layout_paths(node) -> list[str]:
    """Every message path a layout's panels name (Plot series' ``value``)."""
    if isinstance(node, dict):
        found = [s["value"] for s in node.get("paths", []) if isinstance(s, dict)]
        return found + [p for v in node.values() for p in _layout_paths(v)]
    if isinstance(node, list):
        return [p for v in node for p in _layout_paths(v)]
    return []


def test_every_path_the_shipped_layout_names_is_in_a_real_log(tmp_path):
    from project import PROJECT_ROOT

    from runbot_hw.cli import main
    from runbot_hw.live.layout import layout_json
    from runbot_hw.recording.panels import PANELS
    from runbot_hw.recording.reader import describe, read_log

    shipped = (PROJECT_ROOT / "runbot_hw" / "shipped" / "foxglove-layout.json").read_text()
    assert shipped == layout_json()  # regenerate: python -m runbot_hw.live.layout
    layout = json.loads(shipped)
    paths = _layout_paths(layout)
    assert len(paths) == sum(len(p.series) for p in PANELS) >= 16
    assert main(["-q", "sim", "--duration", "0.3", "--log-dir", str(tmp_path)]) == 0
    (path,) = tmp_path.glob("*.mcap")
    log = read_log(path)
    for message_path in paths:
        topic, *fields = message_path.split(".")
        messages = log.topic(topic)
        assert messages, f"{topic}: not in the log"
        for message in (messages[0], messages[-1]):
            node = message
            for key in fields:
                node = node[key]  # a KeyError names a field the log lacks
            assert isinstance(node, int | float), message_path
    assert '"panelType": "Log"' in shipped and "/runbot/events" in shipped
    schemas = {t: d["schema"] for t, d in describe(path)["topics"].items()}
    assert schemas["/runbot/events"] == "foxglove.Log"  # what the Log panel shows


async def stuck_client(port: int, subscribed: threading.Event, release: threading.Event):
    """Subscribes to every topic, then never reads again."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                  max_queue=1) as ws:
        channels: list = []
        while not channels:
            message = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if message["op"] == "advertise":
                channels = message["channels"]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]}))
        subscribed.set()
        while not release.is_set():
            await asyncio.sleep(0.05)


def wait_for(predicate, seconds: float = 10.0) -> bool:
    import time

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_a_stuck_client_loses_messages_and_status_counts_it():
    live = LiveView(parse_address("0"))
    subscribed, release = threading.Event(), threading.Event()
    client = threading.Thread(target=lambda: asyncio.run(
        stuck_client(live.port, subscribed, release)))
    client.start()
    try:
        assert subscribed.wait(10)
        from runbot_hw.recording.schemas import TOPIC_SCHEMAS

        assert wait_for(lambda: live.status()["subscriptions"] == len(TOPIC_SCHEMAS))
        data = json.dumps({"tick": 1, "pad": "x" * 4000}).encode()
        for i in range(20000):  # 80 MB: far past the client's backlog and socket buffers
            live.tap("/runbot/tick", data, i)
            if i % 500 == 0:
                import time
                time.sleep(0.01)  # let the server process take what it can
        assert wait_for(lambda: live.status()["client_overflows"] >= 1)
        status = live.status()
        assert status["sent"] + status["dropped"] == 20000
        assert status["published"] <= status["sent"]
        assert status["running"]
    finally:
        release.set()
        client.join(10)
        live.close()


def test_the_server_process_dying_never_reaches_the_writer():
    live = LiveView(parse_address("0"))
    live._server = {"subscriptions": 1}  # as if a client were subscribed
    live._next_poll = float("inf")
    live._process.kill()
    live._process.wait()
    for i in range(2000):  # must not raise, block or grow
        live.tap("/runbot/tick", b"{}", i)
    status = live.status()
    assert not status["running"]
    assert status["sent"] == 0 and status["errors"] == 1  # the first send found it gone
    live.close()


def test_the_server_process_ends_with_the_daemon(tmp_path):
    import subprocess
    import sys

    code = ("import sys, time; sys.path.insert(0, {root!r})\n"
            "from runbot_hw.live.view import LiveView, parse_address\n"
            "v = LiveView(parse_address('0')); print(v._process.pid, flush=True)\n"
            "time.sleep(60)\n")
    from project import PROJECT_ROOT

    parent = subprocess.Popen([sys.executable, "-c", code.format(root=str(PROJECT_ROOT))],
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    parent.kill()  # no close(): the server must notice its socket's end and go
    parent.wait()
    import os

    def gone() -> bool:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            return True
        with open(f"/proc/{child}/stat") as f:  # a zombie of an orphan counts as gone
            return f.read().split(")")[1].split()[0] == "Z"
    assert wait_for(gone, 10)
