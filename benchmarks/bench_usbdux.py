"""The USB-DUX driver against the emulated board with its bus in time (firmware_io.usbdux.bus).

    .venv/bin/python benchmarks/bench_usbdux.py [--seconds 60] [--rates 250,1000]
        [--packets 1,2,8] [--frame-ms 20] [--emulators process,inline] [--no-sync] [--no-rt]

A control loop at each rate reads, spends 70 µs "computing" (the daemon's measured tick work)
and writes, run like the daemon's: on a thread of its own that takes the daemon's real-time
measures (SCHED_FIFO, mlockall, PM QoS, where permitted; ``--no-rt`` leaves them out), while
the board and its threads were opened on the main thread with normal scheduling; paced by
RealTimePacer with the daemon's GIL switch interval. The emulated board runs in a process of
its own (firmware_io.usbdux.remote), as a real board's firmware runs on its own chip, or
inline, where its Python shares the driver's interpreter lock. For each way of driving the
board it reports:

- write(): what it cost the control thread, p50 / p99 / max (µs);
- the pulse train the servo saw while the loop ran: frames played and gaps (§7: EP4 empty);
- the age of the sample read() returned: from the AD scan's conversion to read()'s return,
  p50 / p99 (ms); the emulated converter writes its scan time into the accel channel, so the
  age is measured end to end, not estimated;
- AD scans lost per second: skipped by the firmware (EP6 full, the host not polling) and
  received but never handed to the loop (``missed``);
- missed ticks of the loop.

"floor" is a board whose write() only keeps the command: what a call costs on this machine at
all (the base class's checks, the interpreter waking up). "sync" is the driver before it had
threads of its own (EP4 and the DA command written on the
control thread, one iso packet read per tick); "threads, K packets" is today's driver with
iso transfers of K microframes. Targets (issue "USB-DUX on a real bus"): write() p99 ≤ 50 µs,
no gap, age p99 ≤ 2 ms.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import threading
import time
from typing import Any

from firmware_io.board import Board
from firmware_io.errors import BoardError
from firmware_io.samples import JOINTS, RawCommand, RawSample
from firmware_io.usbdux import protocol as p
from firmware_io.usbdux.bus import BusTiming
from firmware_io.usbdux.driver import DEFAULT_AD, UsbDuxBoard
from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend
from firmware_io.usbdux.remote import (
    EmulatorProcess,
    time_code_age_ns,
    time_code_volts,
)
from runbot_hw.daemon.control_loop import RealTimePacer
from runbot_hw.daemon.realtime import SWITCH_INTERVAL_S, enter_realtime

COMPUTE_NS = 70_000


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] if values else float("nan")


class FloorBoard(Board):
    """The floor: a board whose write() only keeps the command (the base class's checks)."""

    def _open(self) -> None:
        self.last: RawCommand | None = None

    def _close(self) -> None:
        pass

    def _read(self) -> RawSample:
        return RawSample(time.monotonic_ns(), {"accel": time_code_volts(time.monotonic_ns())})

    def _write(self, command: RawCommand) -> None:
        self.last = command


class InlineBoard:
    """The timed emulator in this process, sharing the driver's interpreter lock; the same
    three questions as an EmulatorProcess answers."""

    def __init__(self) -> None:
        self.bus = BusTiming()
        accel = DEFAULT_AD["accel"]
        self.emulated = EmulatedUsbDux(
            lambda ch: time_code_volts(self.bus.converting_ns) if ch == accel else 0.0,
            bus=self.bus)

    def backend(self) -> UsbDuxBackend:
        return UsbDuxBackend(self.emulated)

    def get(self, path: str) -> Any:
        return {"bus.scans_skipped": self.bus.scans_skipped,
                "pwm_delay": self.emulated.pwm_delay}[path]

    def call(self, path: str, *args: Any) -> Any:
        assert path == "bus.pulse_record"
        return self.bus.pulse_record(*args)

    def close(self) -> None:
        pass


def run(rate: float, seconds: float, packets: int | None, frame_ms: float,
        emulator: str, realtime: bool, spin_ns: int | None = None) -> dict[str, float]:
    board: Board
    em = EmulatorProcess() if emulator == "process" and packets != 0 else InlineBoard()
    if packets == 0:
        board = FloorBoard(rate_hz=rate)
    else:
        board = UsbDuxBoard(backend=em.backend(), firmware=bytes(1770),
                            rate_hz=rate, threaded=packets is not None,
                            iso_packets=packets or 1, pwm_frame_ms=frame_ms)
    try:
        board.open()  # here, so the board's threads keep normal scheduling, as in the daemon
        results: list[dict[str, float]] = []

        def control() -> None:
            """The daemon's control thread: its real-time measures end with it."""
            if realtime:
                enter_realtime()
            results.append(measure(board, em, rate, seconds, spin_ns))

        thread = threading.Thread(target=control, name="control")
        thread.start()
        thread.join()
        if not results:
            raise SystemExit("the control loop failed (above)")
        return results[0]
    finally:
        board.close()
        em.close()


def measure(board: Board, em: Any, rate: float, seconds: float,
            spin_ns: int | None) -> dict[str, float]:
    pacer = RealTimePacer(rate, spin_ns=spin_ns)
    command = RawCommand(dict.fromkeys(JOINTS, 0.5), 1500.0)
    costs, ages, missed_ticks = [], [], 0
    errors: list[str] = []
    pacer.start()
    warm_until = time.monotonic_ns() + 1_000_000_000  # one second to start up
    start_ns = stop_at = 0
    skipped0 = missed0 = 0
    while not stop_at or time.monotonic_ns() < stop_at:  # wall time: "sync" ticks run long
        _lateness, skipped_ticks = pacer.wait()
        if not stop_at and time.monotonic_ns() >= warm_until:
            start_ns = time.monotonic_ns()
            stop_at = start_ns + round(seconds * 1e9)
            skipped0, missed0 = em.get("bus.scans_skipped"), getattr(board, "missed", 0)
        try:
            sample = board.read()
        except BoardError as exc:  # a late scan or the watchdog: counted, and on
            errors.append(str(exc))
            continue
        now = time.monotonic_ns()
        end = now + COMPUTE_NS
        while time.monotonic_ns() < end:
            pass
        t = time.perf_counter_ns()
        try:
            board.write(command)
        except BoardError as exc:
            errors.append(str(exc))
            continue
        cost = time.perf_counter_ns() - t
        if stop_at:
            missed_ticks += skipped_ticks
            costs.append(cost / 1e3)
            ages.append(time_code_age_ns(sample.analog["accel"], now) / 1e6)
    stop_ns = time.monotonic_ns()
    span = (stop_ns - start_ns) / 1e9
    frames, gaps = em.call("bus.pulse_record", stop_ns)
    skipped = em.get("bus.scans_skipped") - skipped0
    missed = getattr(board, "missed", 0) - missed0
    delay = em.get("pwm_delay")
    inside = [(a, b) for a, b in gaps if b > start_ns and a < stop_ns]
    pulses = [p.pwm_pulse_us(pat, 0, delay) for t, pat in frames if start_ns <= t <= stop_ns]
    return {"write_p50": pct(costs, 0.5), "write_p99": pct(costs, 0.99), "write_max": max(costs),
            "frames": len(pulses), "gaps": len(inside),
            "gap_ms": sum(min(b, stop_ns) - max(a, start_ns) for a, b in inside) / 1e6,
            "age_p50": statistics.median(ages), "age_p99": pct(ages, 0.99),
            "skipped_per_s": skipped / span, "missed_per_s": missed / span,
            "missed_ticks": missed_ticks, "errors": len(errors),
            "first_error": errors[0] if errors else ""}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rates", default="250,1000")
    ap.add_argument("--packets", default="1,2,8", help="iso packets per transfer to compare")
    ap.add_argument("--frame-ms", type=float, default=20.0, help="the PWM frame")
    ap.add_argument("--no-sync", action="store_true", help="skip the driver-before baseline")
    ap.add_argument("--emulators", default="process,inline",
                    help="where the emulated board runs: process (its own, as a real board "
                         "runs on its own chip) and/or inline (sharing the driver's GIL)")
    ap.add_argument("--spin-us", type=float,
                    help="the pacer's final busy-spin (default: the pacer's choice, 50 µs "
                         "under SCHED_FIFO, else 150 µs)")
    ap.add_argument("--no-rt", action="store_true",
                    help="without the daemon's real-time measures for the control thread "
                         "(SCHED_FIFO, mlockall, PM QoS, where permitted)")
    args = ap.parse_args()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    print(f"# {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d')}, {args.seconds:g} s per run, PWM frame "
          f"{args.frame_ms:g} ms, pacer spin "
          f"{'default' if args.spin_us is None else f'{args.spin_us:g} µs'}, control thread: "
          f"{'normal scheduling' if args.no_rt else ', '.join(probe_realtime())}")
    print("| rate | emulator | driver | write() p50 / p99 / max (µs) | frames / gaps (ms) | "
          "age p50 / p99 (ms) | scans skipped / missed per s | missed ticks | errors |")
    print("|---|---|---|---|---|---|---|---|---|")
    spin_ns = None if args.spin_us is None else round(args.spin_us * 1e3)
    ways: list[int | None] = [0] if args.no_sync else [0, None]
    ways += [int(k) for k in args.packets.split(",")]
    for rate in (float(r) for r in args.rates.split(",")):
        emulators = args.emulators.split(",")
        for emulator in emulators:
            for packets in ways:
                if packets == 0 and emulator != emulators[0]:
                    continue  # the floor has no emulator: once per rate
                r = run(rate, args.seconds, packets, args.frame_ms, emulator,
                        not args.no_rt, spin_ns)
                report(rate, emulator, packets, r)


def probe_realtime() -> list[str]:
    """What the daemon's real-time measures get on this machine (tried on a passing thread)."""
    notes: list[str] = []
    thread = threading.Thread(target=lambda: notes.extend(enter_realtime()))
    thread.start()
    thread.join()
    return notes


def report(rate: float, emulator: str, packets: int | None, r: dict[str, Any]) -> None:
    name = {0: "floor", None: "sync"}.get(packets, f"threads, {packets} packets")
    where = "–" if packets == 0 else emulator
    print(f"| {rate:g} Hz | {where} | {name} | {r['write_p50']:.1f} / {r['write_p99']:.1f} / "
          f"{r['write_max']:.0f} | {r['frames']} / {r['gaps']} ({r['gap_ms']:.1f}) | "
          f"{r['age_p50']:.2f} / {r['age_p99']:.2f} | {r['skipped_per_s']:.0f} / "
          f"{r['missed_per_s']:.0f} | {r['missed_ticks']} | {r['errors']} |", flush=True)
    if r["first_error"]:
        print(f"<!-- first error: {r['first_error']} -->", flush=True)


if __name__ == "__main__":
    main()
