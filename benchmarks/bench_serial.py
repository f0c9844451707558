"""Frames per second and tick latency through a pty, host driver against the device emulator
(lockstep: one sample per command, as fast as both ends go).

    .venv/bin/python benchmarks/bench_serial.py [--ticks 5000]

A tick is read() (wait for the SAMPLE) + write(COMMAND): the round trip a 1 kHz loop needs
within 1 ms.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from firmware_io.mock import MockBoard
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.serial_bridge.driver import SerialBridgeBoard
from firmware_io.serial_bridge.emulator import PtyEmulator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=5000)
    args = parser.parse_args()
    emulator = PtyEmulator(MockBoard(lockstep=True), realtime=False).start()
    board = SerialBridgeBoard(port=emulator.port, emulator=emulator, rate_hz=1000.0).open()
    command = RawCommand(dict.fromkeys(JOINTS, 0.5), 1500.0)
    ticks = []
    t0 = time.perf_counter()
    for _ in range(args.ticks):
        a = time.perf_counter_ns()
        board.read()
        board.write(command)
        ticks.append((time.perf_counter_ns() - a) / 1e3)
    wall = time.perf_counter() - t0
    board.close()
    ticks.sort()
    print(f"machine: {platform.machine()}, python {platform.python_version()}")
    print(f"{args.ticks} ticks in {wall:.2f} s: {args.ticks / wall:.0f} ticks/s, "
          f"{2 * args.ticks / wall:.0f} frames/s (sample + command)")
    print(f"tick latency: median {statistics.median(ticks):.0f} µs, "
          f"p99 {ticks[int(0.99 * len(ticks))]:.0f} µs, max {ticks[-1]:.0f} µs; lost "
          f"{board.lost}, bad CRC {board.decoder.bad_crc}")


if __name__ == "__main__":
    main()
