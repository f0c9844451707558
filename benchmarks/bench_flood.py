"""Control-socket flood: does the loop keep its rate while local clients hammer the socket?

    .venv/bin/python benchmarks/bench_flood.py [--seconds 10] [--clients 0,50] [--rate 250]

For each client count, a real daemon (`runbot run` on the mock board, its own process, the
real-time measures it is granted) runs ``--seconds``; after one second a second process opens
N connections to its control socket and sends ``status`` on each as fast as the replies come
(plus a ``set w`` every 100 requests on one of them, which goes through the command queue).
The daemon's log then says what the loop did: ticks recorded, ticks missed and the lateness of
every tick (p50/p99/max), side by side with N = 0 in the same command. The flooding process
reports how many requests were answered.

Target: with 50 clients no more missed ticks than without, and p99
lateness within the machine's own noise (the N = 0 run).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import TICK_TOPIC


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] if values else float("nan")


async def flood(sock: str, clients: int, seconds: float) -> dict[str, int]:
    """N connections, each asking status back to back for ``seconds``."""
    counts = {"ok": 0, "error": 0}
    deadline = time.monotonic() + seconds

    async def one(i: int) -> None:
        reader, writer = await asyncio.open_unix_connection(sock)
        n = 0
        while time.monotonic() < deadline:
            n += 1
            line = ({"cmd": "set", "key": "w", "value": 0.05} if i == 0 and n % 100 == 0
                    else {"cmd": "status"})
            writer.write(json.dumps(line).encode() + b"\n")
            await writer.drain()
            reply = json.loads(await reader.readline())
            counts["ok" if reply.get("ok") else "error"] += 1
        writer.close()

    await asyncio.gather(*(one(i) for i in range(clients)))
    return counts


def flood_main(sock: str, clients: int, seconds: float) -> None:
    print(json.dumps(asyncio.run(flood(sock, clients, seconds))))


def run_case(clients: int, seconds: float, rate: float, workdir: Path) -> dict[str, float]:
    logs = workdir / f"logs-{clients}"
    logs.mkdir(parents=True)
    sock = workdir / f"ctl-{clients}.sock"
    daemon = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config",
         "mock", "--board", "mock://", "--rate", str(rate),
         "--duration", str(seconds), "--log-dir", str(logs), "--socket", str(sock)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for _ in range(500):
        if sock.exists():
            break
        time.sleep(0.01)
    served = {"ok": 0, "error": 0}
    if clients:
        time.sleep(1.0)
        out = subprocess.run(
            [sys.executable, __file__, "--flood", str(sock), str(clients), str(seconds - 2.0)],
            capture_output=True, text=True, check=True).stdout
        served = json.loads(out)
    try:
        _, err = daemon.communicate(timeout=seconds + 30)
    except subprocess.TimeoutExpired:
        daemon.send_signal(signal.SIGTERM)
        _, err = daemon.communicate()
    if daemon.returncode != 0:
        raise SystemExit(f"the daemon failed (exit {daemon.returncode}): {err.strip()}")
    (path,) = logs.glob("run-*.mcap")
    ticks = read_log(path, {TICK_TOPIC}).topic(TICK_TOPIC)
    late = [t["timing"]["lateness_us"] for t in ticks]
    missed = sum(t["timing"]["missed"] for t in ticks)
    return {"clients": clients, "ticks": len(ticks), "expected": round(seconds * rate),
            "missed": missed, "p50": pct(late, 0.5), "p99": pct(late, 0.99), "max": max(late),
            "answered": served["ok"], "refused": served["error"]}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--flood":
        flood_main(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--clients", default="0,50", help="comma-separated client counts")
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--rounds", type=int, default=2, help="each count this many times")
    args = ap.parse_args()
    counts = [int(c) for c in args.clients.split(",")]
    print(f"# {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d')}, {args.rate:g} Hz, {args.seconds:g} s per run")
    print("| clients | ticks / expected | missed | lateness p50 / p99 / max (µs) "
          "| requests answered (refused) |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for n in counts:
                c = run_case(n, args.seconds, args.rate, Path(tmp) / f"r{r}")
                print(f"| {c['clients']} | {c['ticks']} / {c['expected']} | {c['missed']} | "
                      f"{c['p50']:.0f} / {c['p99']:.0f} / {c['max']:.0f} | "
                      f"{c['answered']} ({c['refused']}) |", flush=True)


if __name__ == "__main__":
    main()
