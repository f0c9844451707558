"""Board read + write per tick through pyusb and the emulated USB-DUX.

    .venv/bin/python benchmarks/bench_usbdux.py [--ticks 20000]

A tick is read() (one iso AD packet, decoded) + write() (the UBC PWM pattern on EP 0x04 and
one command 1 with four DA triples). The emulator answers at once, so this is the host-side
cost of the driver and pyusb; a real board adds the USB (micro)frame timing.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from firmware_io.samples import JOINTS, RawCommand
from firmware_io.usbdux.driver import UsbDuxBoard
from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=20_000)
    args = parser.parse_args()
    # synchronous reads: the emulator answers at once, so a reader thread would only spin
    board = UsbDuxBoard(backend=UsbDuxBackend(EmulatedUsbDux(analog=lambda ch: 0.1 * ch)),
                        firmware=bytes(1770), threaded=False).open()
    command = RawCommand(dict.fromkeys(JOINTS, 0.5), 1500.0)
    read_us, write_us = [], []
    clock = time.perf_counter_ns
    for _ in range(args.ticks):
        a = clock()
        board.read()
        b = clock()
        board.write(command)
        c = clock()
        read_us.append((b - a) / 1e3)
        write_us.append((c - b) / 1e3)
    board.close()
    tick = sorted(r + w for r, w in zip(read_us, write_us))
    print(f"machine: {platform.machine()}, python {platform.python_version()}, {args.ticks} ticks")
    print(f"read median {statistics.median(read_us):.1f} µs, write median "
          f"{statistics.median(write_us):.1f} µs; read+write median {statistics.median(tick):.1f}"
          f" µs, p99 {tick[int(0.99 * len(tick))]:.1f} µs "
          f"({statistics.median(tick) / 10:.1f} % of a 1 kHz period)")


if __name__ == "__main__":
    main()
