"""``runbot log play``: a log served to a Foxglove-protocol client in its own time base and at
its own pace (or --speed times it)."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import pytest

from runbot_hw.cli import main
from runbot_hw.live.playback import play
from runbot_hw.live.view import LiveView, parse_address
from runbot_hw.recording.reader import messages

websockets = pytest.importorskip("websockets")


async def receive_ticks(port: int, subscribed: threading.Event, n: int) -> list[tuple]:
    """Subscribe to /runbot/tick; (log time, tick number, arrival) of the first ``n``."""
    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1"]) as ws:
        channels: dict = {}
        while "/runbot/tick" not in channels:
            message = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if message["op"] == "advertise":
                channels |= {c["topic"]: c for c in message["channels"]}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 7, "channelId": channels["/runbot/tick"]["id"]}]}))
        subscribed.set()
        got = []
        while len(got) < n:
            data = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(data, bytes):
                _op, _sub, log_ns = struct.unpack_from("<BIQ", data)
                got.append((log_ns, json.loads(data[13:])["tick"], time.monotonic()))
        return got


def test_a_client_sees_the_log_in_its_own_time_and_pace(simulated_walk):
    logged = [(m.log_ns, json.loads(m.data)["tick"])
              for m in messages(simulated_walk, {"/runbot/tick"})]
    assert len(logged) == 500 and logged[0][0] == 946684800000000000  # the simulated epoch
    view = LiveView(parse_address("0"))
    subscribed, box = threading.Event(), {}
    client = threading.Thread(target=lambda: box.setdefault("got", asyncio.run(
        receive_ticks(view.port, subscribed, len(logged)))))
    client.start()
    try:
        assert subscribed.wait(10)
        while not view.status()["subscriptions"]:
            time.sleep(0.05)
        start = time.monotonic()
        played, state = play(simulated_walk, view, speed=4.0)
        took = time.monotonic() - start
        client.join(15)
    finally:
        view.close()
    got = box["got"]
    assert [(t, n) for t, n, _ in got] == logged  # every tick, in order, at its log time
    assert state.problem is None and played.lost == 0 and played.skipped == 0
    assert played.log_s == pytest.approx(1.996)
    assert took >= 1.996 / 4 * 0.95  # paced: not sent as fast as possible
    assert got[-1][2] - got[0][2] >= 1.996 / 4 * 0.8


def test_the_command_plays_without_a_client_and_names_bad_input(simulated_walk, tmp_path,
                                                                capsys):
    from hostile import one_error_line, run_cli

    assert main(["log", "play", str(simulated_walk), "--live", "0", "--no-wait", "--speed", "50",
                 "--from", "1.5"]) == 0
    assert "played 0.5 s of log" in capsys.readouterr().out
    code, err = run_cli(capsys, "log", "play", str(simulated_walk), "--speed", "0")
    assert code == 2 and "--speed" in one_error_line(err)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    code, err = run_cli(capsys, "log", "play", str(junk), "--live", "0", "--no-wait")
    assert code == 3 and "junk.mcap" in one_error_line(err)
