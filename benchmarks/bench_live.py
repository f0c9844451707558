"""The live view's cost to the control loop: `runbot run` on the mock board with --live off,
on with no client, and on with one Foxglove client subscribed to every topic (and one that
subscribes and then never reads: a stuck client).

    .venv/bin/python benchmarks/bench_live.py [--seconds 10] [--rate 250]

The daemon's own log says what each tick cost the control thread (`compute_us` + `write_us`
+ `record_us`: everything the tick did after reading), its lateness and missed ticks; the
client reports how many messages reached it. Targets: ≤ 2 µs per tick more than --live off
with no client, ≤ 10 µs with one, no missed tick with a stuck client. By design the control
thread does nothing for the view (the log's writer thread hands it the encoded bytes), so the
expected difference is noise.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import TICK_TOPIC


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


async def client(port: int, seconds: float, read: bool) -> int:
    import websockets
    from websockets.typing import Subprotocol

    got = 0
    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=[Subprotocol("foxglove.sdk.v1")],
                                  max_queue=None if read else 1) as ws:
        channels: list[dict[str, Any]] = []
        while not channels:
            message = json.loads(await ws.recv())
            if message["op"] == "advertise":
                channels = message["channels"]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]}))
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if not read:  # stuck: subscribed, never reads again
                await asyncio.sleep(0.1)
                continue
            try:
                data = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            got += isinstance(data, bytes)
    return got


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_case(name: str, seconds: float, rate: float, folder: Path) -> dict[str, float]:
    logs = folder / name
    logs.mkdir(parents=True)
    port = free_port()
    argv = [sys.executable, "-m", "runbot_hw.cli", "-q", "run", "--config", "mock",
            "--rate", str(rate), "--duration", str(seconds), "--no-socket",
            "--log-dir", str(logs)]
    if name != "live off":
        argv += ["--live", str(port)]
    daemon = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    received = 0
    if name in ("one client", "stuck client"):
        time.sleep(1.0)
        received = asyncio.run(client(port, seconds - 2.0, read=name == "one client"))
    _, err = daemon.communicate(timeout=seconds + 30)
    if daemon.returncode != 0:
        raise SystemExit(f"{name}: the daemon failed: {err.strip()}")
    (path,) = logs.glob("run-*.mcap")
    ticks = read_log(path, {TICK_TOPIC}).topic(TICK_TOPIC)[round(rate):]  # after start-up
    work = [t["timing"]["compute_us"] + t["timing"]["write_us"] + t["timing"]["record_us"]
            for t in ticks]
    late = [t["timing"]["lateness_us"] for t in ticks]
    return {"work_p50": pct(work, 0.5), "work_p99": pct(work, 0.99),
            "late_p99": pct(late, 0.99), "missed": sum(t["timing"]["missed"] for t in ticks),
            "received": received}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    print(f"# {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d')}, {args.rate:g} Hz, {args.seconds:g} s per run")
    print("| case | tick work p50 / p99 (µs) | lateness p99 (µs) | missed | messages received |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name in ("live off", "no client", "one client", "stuck client"):
                c = run_case(name, args.seconds, args.rate, Path(tmp) / f"r{r}")
                print(f"| {name} | {c['work_p50']:.1f} / {c['work_p99']:.1f} | "
                      f"{c['late_p99']:.0f} | {c['missed']} | {c['received']} |", flush=True)


if __name__ == "__main__":
    main()
