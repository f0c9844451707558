"""The stall table of docs/safety.md: `runbot run` stopped with SIGSTOP for a while, then
continued, on the mock, the simulated robot in real time and a serial bridge device; what
catches the stall and how long until safe-off is written.

    .venv/bin/python benchmarks/bench_stalls.py [--reps 3] [--stops 0.2,1,5]

For each board and stop: the daemon runs, gets SIGSTOP after 1.5 s, SIGCONT after the stop;
its log says whether the loop latched a ``stall`` fault, how long it measured, and when the
``safe_off`` event was written (its wall-clock time, against the SIGCONT's). The serial board
is a bridge device emulated in this process on a pty (serial:///dev/pts/N), so it keeps running
while the daemon is stopped: its device watchdog's trip is timed from the SIGSTOP. Then the
out-of-process guard the unit adds: the systemd watchdog's WATCHDOG=1 pings (read from a
NOTIFY_SOCKET this script binds) stop with the process; systemd acts WatchdogSec after the
last one and `runbot safe-off` (ExecStopPost) runs, whose time is measured too. And the
USB-DUX driver's own watchdog (a thread of the daemon: it covers a hung control thread, not a
stopped process), timed on the timed emulator.
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_io.mock import MockBoard
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.serial_bridge.emulator import PtyEmulator
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import EVENT_TOPIC

RUNBOT = [sys.executable, "-m", "runbot_hw.cli"]
MOCK_CONFIG = SHIPPED / "config" / "mock.yaml"
WARM_S = 1.5
WATCHDOG_SEC = 2.0
"""The unit's WatchdogSec."""


@dataclass
class Trial:
    detected: bool
    stall_s: float | None
    to_safe_off_ms: float | None
    device_trip_ms: float | None = None


@dataclass
class Row:
    board: str
    stop_s: float
    trials: list[Trial] = field(default_factory=list)


def event_ns(event: dict) -> int:
    return int(event["timestamp"]["sec"]) * 10**9 + int(event["timestamp"]["nsec"])


def wait_for_log(folder: Path, proc: subprocess.Popen[bytes]) -> Path:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        logs = sorted(folder.glob("run-*.mcap"))
        if logs:
            return logs[0]
        if proc.poll() is not None:
            raise SystemExit(f"the daemon ended before its log: {proc.communicate()[1]!r}")
        time.sleep(0.02)
    raise SystemExit("no log after 60 s")


def stop_and_continue(proc: subprocess.Popen[bytes], stop_s: float,
                      emulator: PtyEmulator | None) -> tuple[int, float | None]:
    """SIGSTOP, the stop, SIGCONT: the SIGCONT's wall-clock ns, and the device watchdog's trip
    after the SIGSTOP (ms) when there is a device."""
    trips = emulator.device.watchdog_trips if emulator else 0
    os.kill(proc.pid, signal.SIGSTOP)
    stopped = time.monotonic()
    trip_ms = None
    while time.monotonic() - stopped < stop_s:
        if emulator and trip_ms is None and emulator.device.watchdog_trips > trips:
            trip_ms = (time.monotonic() - stopped) * 1e3
        time.sleep(0.0005)
    resumed_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGCONT)
    return resumed_ns, trip_ms


def one_trial(argv: list[str], stop_s: float, emulator: PtyEmulator | None = None) -> Trial:
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        proc = subprocess.Popen([*RUNBOT, "run", *argv, "--duration", "5", "--no-socket",
                                 "--log-dir", str(logs)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE)
        path = wait_for_log(logs, proc)
        time.sleep(WARM_S)
        resumed_ns, trip_ms = stop_and_continue(proc, stop_s, emulator)
        proc.communicate(timeout=120)
        events = read_log(path).topic(EVENT_TOPIC)
    faults = [e for e in events if e["kind"] == "fault" and e["message"].startswith("stall")]
    if not faults:
        return Trial(False, None, None, trip_ms)
    safe_off = next(e for e in events if e["kind"] == "safe_off"
                    and e["message"].startswith("after fault: stall"))
    return Trial(True, faults[0]["data"]["stall_s"], (event_ns(safe_off) - resumed_ns) / 1e6,
                 trip_ms)


def serial_calibration(folder: Path) -> Path:
    path = folder / "serial.yaml"  # the mock's robot behind the bridge
    path.write_text((SHIPPED / "calibration" / "mock.yaml").read_text().replace(
        "board: mock", "board: serial"))
    return path


def run_rows(stops: list[float], reps: int, folder: Path) -> list[Row]:
    rows = []
    boards = {
        "mock://": ["--config", str(MOCK_CONFIG), "--board", "mock://"],
        "sim://?realtime=1": ["--board", "sim://?track=level&realtime=1"],
        "serial:// (device on a pty)": ["--config", str(MOCK_CONFIG), "--calibration",
                                        str(serial_calibration(folder))],
    }
    for name, argv in boards.items():
        for stop_s in stops:
            row = Row(name, stop_s)
            for _ in range(reps):
                if name.startswith("serial"):
                    emulator = PtyEmulator(MockBoard(), realtime=True).start()
                    try:
                        row.trials.append(one_trial(
                            [*argv, "--board", f"serial://{emulator.port}"], stop_s, emulator))
                    finally:
                        emulator.close()
                else:
                    row.trials.append(one_trial(argv, stop_s))
            rows.append(row)
            print(f"  {name} stop {stop_s:g} s: {row.trials}", file=sys.stderr)
    return rows


def spread(values: list[float]) -> str:
    if not values:
        return "–"
    return f"{statistics.median(values):.1f} (max {max(values):.1f})"


def print_table(rows: list[Row]) -> None:
    print("| board | SIGSTOP | detected | stall measured (s) | SIGCONT → safe-off written (ms) "
          "| device watchdog trip after SIGSTOP (ms) |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        detected = sum(t.detected for t in row.trials)
        stalls = [t.stall_s for t in row.trials if t.stall_s is not None]
        times = [t.to_safe_off_ms for t in row.trials if t.to_safe_off_ms is not None]
        trips = [t.device_trip_ms for t in row.trials if t.device_trip_ms is not None]
        stall = f"{statistics.median(stalls):.3f}" if stalls else "–"
        print(f"| {row.board} | {row.stop_s:g} s | {detected} of {len(row.trials)} | {stall} | "
              f"{spread(times)} | {spread(trips) if row.board.startswith('serial') else '–'} |")


def watchdog_pings(stop_s: float) -> tuple[float, float]:
    """The daemon under a NOTIFY_SOCKET with WatchdogSec=2: (ms from the last WATCHDOG=1 to
    the SIGSTOP, ms from the SIGSTOP to the watchdog's deadline)."""
    with tempfile.TemporaryDirectory() as tmp:
        address = str(Path(tmp) / "notify")
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        sock.bind(address)
        pings: list[float] = []

        def listen() -> None:
            while True:
                try:
                    data = sock.recv(4096)
                except OSError:
                    return
                if b"WATCHDOG=1" in data:
                    pings.append(time.monotonic())

        threading.Thread(target=listen, daemon=True).start()
        env = {**os.environ, "NOTIFY_SOCKET": address, "WATCHDOG_USEC": str(int(WATCHDOG_SEC
                                                                                 * 1e6))}
        env.pop("WATCHDOG_PID", None)
        logs = Path(tmp) / "logs"
        proc = subprocess.Popen([*RUNBOT, "run", "--config", str(MOCK_CONFIG), "--duration",
                                 "5", "--no-socket", "--log-dir", str(logs)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        wait_for_log(logs, proc)
        time.sleep(WARM_S)
        os.kill(proc.pid, signal.SIGSTOP)
        stopped = time.monotonic()
        time.sleep(stop_s)
        os.kill(proc.pid, signal.SIGCONT)
        proc.communicate(timeout=120)
        sock.close()
    last = max(p for p in pings if p <= stopped)
    return (stopped - last) * 1e3, (last + WATCHDOG_SEC - stopped) * 1e3


def safe_off_command_ms(board: list[str]) -> float:
    """`runbot safe-off` from start to exit: ExecStopPost's part of the systemd path."""
    t0 = time.monotonic()
    subprocess.run([*RUNBOT, "safe-off", *board], check=True, capture_output=True)
    return (time.monotonic() - t0) * 1e3


def usbdux_watchdog_ms() -> float:
    """The USB-DUX driver's watchdog on the timed emulator: writes stop (a hung control
    thread), the bus thread sets the safe outputs."""
    from firmware_io.board import open_board
    from firmware_io.usbdux.driver import UsbDuxBoard

    with open_board("usbdux://?emulate=mock&timed=1", rate_hz=250.0) as board:
        assert isinstance(board, UsbDuxBoard)
        for _ in range(20):
            board.read()
            board.write(RawCommand(dict.fromkeys(JOINTS, 0.5), 1500.0))
        last = time.monotonic()
        trips = board.trips
        while board.trips == trips:
            time.sleep(0.0002)
        return (time.monotonic() - last) * 1e3


def print_guards(reps: int) -> None:
    pings = [watchdog_pings(1.0) for _ in range(reps)]
    mock_off = [safe_off_command_ms(["--config", str(MOCK_CONFIG)]) for _ in range(reps)]
    sim_off = [safe_off_command_ms([]) for _ in range(reps)]
    usbdux = [usbdux_watchdog_ms() for _ in range(reps)]
    print()
    print("| guard | measured | ms |")
    print("|---|---|---|")
    print(f"| systemd watchdog | last WATCHDOG=1 before the SIGSTOP | "
          f"{spread([p[0] for p in pings])} |")
    print(f"| systemd watchdog | SIGSTOP → WatchdogSec={WATCHDOG_SEC:g} s deadline | "
          f"{spread([p[1] for p in pings])} |")
    print(f"| ExecStopPost | `runbot safe-off` start to exit, mock:// | {spread(mock_off)} |")
    print(f"| ExecStopPost | `runbot safe-off` start to exit, sim:// | {spread(sim_off)} |")
    print(f"| USB-DUX driver watchdog | last write() → safe outputs (timed emulator, 250 Hz) | "
          f"{spread(usbdux)} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--stops", default="0.2,1,5", help="SIGSTOP lengths, s")
    args = parser.parse_args()
    stops = [float(s) for s in args.stops.split(",")]
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}, load {os.getloadavg()[0]:.1f}; {args.reps} runs each; "
          "median (max)")
    with tempfile.TemporaryDirectory() as tmp:
        rows = run_rows(stops, args.reps, Path(tmp))
    print_table(rows)
    print_guards(args.reps)


if __name__ == "__main__":
    main()
