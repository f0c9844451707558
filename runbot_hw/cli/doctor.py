"""``runbot doctor``: one screen saying what is ready for a board and what is not, each line
with its fix.

Every check only looks (no board is opened, nothing moves) and never fails with an exception:
a machine without systemd, libusb or serial ports gets lines saying so. Each line is ``ok``,
``FAIL`` (needed by the board and not ready: the exit status is 1) or ``warn`` (not needed to
start, but it costs timing or comfort: real-time limits, the CPU governor, the clock source).
What each board needs is :data:`NEEDS`.
"""

from __future__ import annotations

import argparse
import grp
import hashlib
import importlib.metadata
import os
import pwd
import resource
import shutil
import stat
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import EXIT_FAULT, add_settings

PACKAGES = ("runbot_hw", "numpy", "mujoco", "pyusb", "pyserial", "mcap")
"""Shown with their versions."""
MORE_PACKAGES = ("foxglove-sdk", "PyYAML", "orjson", "msgspec", "matplotlib")
"""Checked, counted."""
USB_VENDOR, USB_PRODUCTS = "13d8", ("0001", "0002")
UDEV_DIRS = (Path("/etc/udev/rules.d"), Path("/run/udev/rules.d"), Path("/lib/udev/rules.d"),
             Path("/usr/lib/udev/rules.d"))
UDEV_RULES = {"usbdux": "60-runbot-usbdux.rules", "serial": "60-runbot-serial.rules"}
SYSFS_USB = Path("/sys/bus/usb/devices")
CPUFREQ = Path("/sys/devices/system/cpu")
CLOCKSOURCE = Path("/sys/devices/system/clocksource/clocksource0/current_clocksource")
SYSTEMD_RUN = Path("/run/systemd/system")
"""Present when systemd is the init system (sd_booted)."""
LOG_BYTES_PER_TICK = 600
"""A log's size per tick (560 B measured on the simulated robot at 250 Hz), for the hours of
log the free space holds."""
FIFO_PRIORITY = 50
"""The priority the daemon's control thread asks for (runbot_hw.daemon.realtime)."""
APT_LIBUSB = "sudo apt install libusb-1.0-0"
NEEDS = {
    "mock": "Python, the packages, a valid board URL, the log folder",
    "sim": "the same, with MuJoCo (the board's driver loads)",
    "serial": "the same, with the serial device present, yours to open and not in use (an "
              "emulated one: what its source board needs)",
    "usbdux": "the same, with libusb, the USB-DUX on the bus and yours to open, its firmware "
              "file, and the board not in use (an emulated one: what its source board needs)",
}
"""What each board needs ready; every other line is a warning, not a reason to fail."""


@dataclass
class Check:
    name: str
    ok: bool
    detail: str
    fix: str = ""
    needed: bool = True

    def line(self) -> str:
        mark = "ok  " if self.ok else "FAIL" if self.needed else "warn"
        text = f"  {mark}  {self.name}: {self.detail}"
        return text + (f"; fix: {self.fix}" if self.fix and not self.ok else "")


def register(sub: Any) -> None:
    doctor = sub.add_parser(
        "doctor", help="what is ready for a board and what is not, with the fixes",
        description="Check Python and the packages, the board's driver, libusb, the USB-DUX "
        "on the bus and its firmware, udev rules and groups, serial ports, real-time limits, "
        "the CPU governor, the clock source, the service and the log folder's free space; "
        "one line each, with the fix. Nothing is opened or moved. Exit status 0 when all "
        "that the board needs is ready, 1 otherwise, 2 for a board URL that is not one. "
        + " ".join(f"{scheme}:// needs {text}." for scheme, text in NEEDS.items()))
    add_settings(doctor, "config", "board", "log_dir")
    doctor.set_defaults(func=doctor_command)


# -- the machine -------------------------------------------------------------------------------

def check_python() -> Check:
    version = ".".join(map(str, sys.version_info[:3]))
    return Check("Python", sys.version_info >= (3, 11), f"{version} ({sys.executable})",
                 "Python 3.11 or newer (a venv made with it)")


def check_packages() -> Check:
    found, missing = [], []
    for name in (*PACKAGES, *MORE_PACKAGES):
        try:
            found.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            missing.append(name)
    if missing:
        return Check("packages", False, f"not installed: {', '.join(missing)}",
                     "pip install -r requirements-run.lock, then the runbot_hw wheel")
    return Check("packages", True, ", ".join(found[:len(PACKAGES)]) +
                 f" (and {len(MORE_PACKAGES)} more)")


def check_realtime() -> Check:
    """SCHED_FIFO tried on a thread of its own (its policy ends with it) and the limit."""
    result: list[str] = []

    def attempt() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            result.append("")
        except OSError as exc:
            result.append(exc.strerror or str(exc))

    thread = threading.Thread(target=attempt)
    thread.start()
    thread.join()
    soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    limit = "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
    if result and not result[0]:
        return Check("real-time", True, f"SCHED_FIFO {FIFO_PRIORITY} permitted "
                     f"(RLIMIT_RTPRIO {limit})", needed=False)
    return Check("real-time", False, f"SCHED_FIFO {FIFO_PRIORITY} not permitted "
                 f"(RLIMIT_RTPRIO {limit}): the loop runs with more jitter",
                 "the unit's LimitRTPRIO=90; at a shell: `@runbot - rtprio 90` in "
                 "/etc/security/limits.d/runbot.conf, log in again", needed=False)


def capabilities() -> int:
    """The process's effective capabilities (a bit mask; 0 where /proc says nothing)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("CapEff:"):
                return int(line.split()[1], 16)
    except (OSError, ValueError):
        pass
    return 0


def check_memlock() -> Check:
    soft, _hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    cap_ipc_lock = bool(capabilities() & (1 << 14))
    if soft == resource.RLIM_INFINITY or cap_ipc_lock:
        why = "unlimited" if soft == resource.RLIM_INFINITY else "CAP_IPC_LOCK"
        return Check("locked memory", True, f"mlockall permitted ({why})", needed=False)
    return Check("locked memory", False, f"RLIMIT_MEMLOCK {soft // 1024} KiB: mlockall fails, "
                 "page faults can reach the tick", "the unit's LimitMEMLOCK=infinity; at a "
                 "shell: `@runbot - memlock unlimited` in /etc/security/limits.d/runbot.conf",
                 needed=False)


def check_governor() -> Check:
    governors = set()
    for path in CPUFREQ.glob("cpu[0-9]*/cpufreq/scaling_governor"):
        try:
            governors.add(path.read_text().strip())
        except OSError:
            continue
    if not governors:
        return Check("CPU governor", True, "no cpufreq (a fixed clock or a virtual machine)",
                     needed=False)
    ok = governors == {"performance"}
    return Check("CPU governor", ok, ", ".join(sorted(governors)),
                 "sudo cpupower frequency-set -g performance (the clock changes add "
                 "latency)", needed=False)


def check_clocksource() -> Check:
    try:
        source = CLOCKSOURCE.read_text().strip()
    except OSError:
        return Check("clock source", False, "unknown (no sysfs clocksource)", needed=False)
    good = source in ("tsc", "arch_sys_counter", "kvm-clock")
    return Check("clock source", good, source, "a CPU counter (tsc): hpet and acpi_pm make "
                 "every clock read cost microseconds; see `dmesg | grep clocksource`",
                 needed=False)


def check_service() -> Check:
    if shutil.which("systemctl") is None or not SYSTEMD_RUN.is_dir():
        return Check("service", True, "no systemd here: run `runbot run` by hand", needed=False)
    try:
        state = subprocess.run(["systemctl", "is-active", "runbot"], capture_output=True,
                               text=True, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.TimeoutExpired) as exc:
        return Check("service", False, f"systemctl failed: {exc}", needed=False)
    if state == "active":
        return Check("service", True, "runbot.service is active: it holds the board (stop it "
                     "before jog or calibrate: sudo systemctl stop runbot)", needed=False)
    return Check("service", True, f"runbot.service is {state}", needed=False)


def check_log_folder(folder: Path, rate_hz: float) -> Check:
    """Writable (or creatable) and with room for at least an hour of log."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not os.access(existing, os.W_OK | os.X_OK) or not existing.is_dir():
        return Check("log folder", False, f"{folder}: {existing} is not a folder you can "
                     "write", "--log-dir DIR (or log_dir: in the config) on a folder you own")
    free = shutil.disk_usage(existing).free
    hours = free / (LOG_BYTES_PER_TICK * rate_hz * 3600)
    detail = f"{folder}: {free / 2**30:.1f} GiB free, {hours:.0f} h of log at {rate_hz:g} Hz"
    return Check("log folder", hours >= 1.0, detail, "free space, or --log-dir on another "
                 "disk (a run that fills the disk is a fault)")


# -- the board ---------------------------------------------------------------------------------

def check_board(url: str, rate_hz: float) -> tuple[Check, Any]:
    """The board's driver (and what it imports) loads. A URL that is not one (a bad scheme
    or option) is bad input, raised as for every command."""
    from firmware_io.board import board_class, known_schemes, parse_url
    from firmware_io.errors import BoardConfigError

    scheme, location, options = parse_url(url)
    if scheme not in known_schemes():
        board_class(scheme)  # raises, listing the schemes
    try:
        cls = board_class(scheme)
    except BoardConfigError as exc:  # its driver cannot be imported: not ready
        return Check("board", False, f"{url}: {exc}", "pip install -r requirements-run.lock, "
                     "then the runbot_hw wheel"), None
    board = cls.from_url(location, options, {"rate_hz": rate_hz})
    kind = "" if board.calibration_kind == board.scheme else \
        f", a '{board.calibration_kind}' robot behind it"
    return Check("board", True, f"{url}: {type(board).__name__}{kind}"), board


def check_libusb() -> Check:
    try:
        import usb.backend.libusb1
        backend = usb.backend.libusb1.get_backend()
    except Exception as exc:  # pyusb's own import or its ctypes lookup
        return Check("libusb", False, f"pyusb cannot look for it: {exc}", APT_LIBUSB)
    if backend is None:
        return Check("libusb", False, "pyusb finds no libusb-1.0 backend", APT_LIBUSB)
    name = getattr(getattr(backend, "lib", None), "_name", "libusb-1.0")
    return Check("libusb", True, f"{name}")


def usb_devices(vendor: str = USB_VENDOR) -> list[tuple[str, str, Path]]:
    """(sysfs name e.g. ``1-1.2``, product id, device node) of each device of ``vendor``."""
    found = []
    for dev in sorted(SYSFS_USB.glob("[0-9]*")):
        try:
            if (dev / "idVendor").read_text().strip() != vendor:
                continue
            product = (dev / "idProduct").read_text().strip()
            bus = int((dev / "busnum").read_text())
            num = int((dev / "devnum").read_text())
        except (OSError, ValueError):
            continue
        found.append((dev.name, product, Path(f"/dev/bus/usb/{bus:03d}/{num:03d}")))
    return found


def check_usbdux_on_bus() -> tuple[Check, str | None]:
    """The board on the bus, its state and whether its device node is ours to open; and the
    key of its lock."""
    boards = [d for d in usb_devices() if d[1] in USB_PRODUCTS]
    if not boards:
        return Check("USB-DUX", False, "no 13d8:0001 or 13d8:0002 on the USB bus",
                     "plug it into a USB 2.0 port (`lsusb` lists it as 13d8:0001)"), None
    name, product, node = boards[0]
    state = "firmware not loaded yet (the driver uploads it on open)" if product == "0001" \
        else "firmware running"
    bus, _, ports = name.partition("-")
    key = f"usb-{bus}-{ports}"
    if not os.access(node, os.R_OK | os.W_OK):
        return Check("USB-DUX", False, f"13d8:{product} at {name} ({state}), but {node} is "
                     "not writable by you", "the udev rule 60-runbot-usbdux.rules and the "
                     "group runbot (below)"), key
    return Check("USB-DUX", True, f"13d8:{product} at {name}, {node} ({state})"), key


def check_firmware(firmware: Any, sha256: str | None) -> Check:
    if isinstance(firmware, bytes):
        return Check("USB-DUX firmware", True, f"{len(firmware)} bytes given in code")
    path = Path(firmware)
    try:
        image = path.read_bytes()
    except OSError as exc:
        return Check("USB-DUX firmware", False, f"{path}: {exc.strerror}",
                     "sudo apt install firmware-linux-free (Debian; usbdux_firmware.bin), or "
                     "usbdux://?firmware=PATH")
    digest = hashlib.sha256(image).hexdigest()
    if sha256 and digest != sha256.lower():
        return Check("USB-DUX firmware", False, f"{path}: sha256 {digest[:16]}… is not the "
                     f"URL's {sha256[:16]}…", "the image the URL names, or its sha256")
    return Check("USB-DUX firmware", True, f"{path}, {len(image)} bytes, sha256 "
                 f"{digest[:16]}…")


def check_udev(scheme: str) -> Check:
    rule = UDEV_RULES[scheme]
    for folder in UDEV_DIRS:
        if (folder / rule).is_file():
            return Check("udev rule", True, f"{folder / rule}", needed=False)
    return Check("udev rule", False, f"{rule} is not installed",
                 "`runbot service install` writes it (with the unit), or `runbot service install "
                 "--dry-run` shows where", needed=False)


def check_groups(groups: tuple[str, ...]) -> Check:
    user = pwd.getpwuid(os.getuid()).pw_name
    if os.geteuid() == 0:
        return Check("groups", True, f"{user}: root opens every device", needed=False)
    mine = {grp.getgrgid(g).gr_name for g in os.getgroups()}
    missing = [g for g in groups if g not in mine]
    if not missing:
        return Check("groups", True, f"{user} is in {', '.join(groups)}", needed=False)
    return Check("groups", False, f"{user} is not in {', '.join(missing)}",
                 f"sudo usermod -aG {','.join(missing)} {user} (groupadd --system first if "
                 "it does not exist), then log in again", needed=False)


def check_serial_ports() -> Check:
    try:
        from serial.tools import list_ports

        ports = [f"{p.device} ({p.description})" for p in list_ports.comports()]
    except Exception as exc:  # pyserial's scan of sysfs
        return Check("serial ports", False, f"cannot list them: {exc}", needed=False)
    link = Path("/dev/runbot-serial")
    if link.exists():
        ports.insert(0, f"{link} → {os.path.realpath(link)}")
    return Check("serial ports", True, ", ".join(ports) or "none", needed=False)


def check_serial_device(port: str) -> Check:
    try:
        mode = os.stat(port).st_mode
    except OSError as exc:
        return Check("serial device", False, f"{port}: {exc.strerror}", "plug the bridge in; "
                     "`runbot doctor` lists the serial ports; /dev/runbot-serial comes from "
                     "the udev rule")
    if not stat.S_ISCHR(mode):
        return Check("serial device", False, f"{port} is not a character device",
                     "the tty of the bridge, e.g. /dev/ttyACM0")
    if not os.access(port, os.R_OK | os.W_OK):
        return Check("serial device", False, f"{port} is not readable and writable by you",
                     "the udev rule 60-runbot-serial.rules and the groups below")
    return Check("serial device", True, port)


def check_free(key: str, label: str) -> Check:
    from firmware_io.locks import probe

    holder = probe(key)
    if holder is None:
        return Check("in use", True, f"{label} is free")
    return Check("in use", False, f"{label} is in use by {holder}", "stop that process "
                 "(runbot.service: sudo systemctl stop runbot)")




def usbdux_checks(board: Any) -> list[Check]:
    """libusb and the board on the bus: needed only by a real USB-DUX."""
    needed = board is not None and board.scheme == "usbdux" and board.source is None
    present, key = check_usbdux_on_bus()
    checks = [check_libusb(), present]
    if needed:
        checks.append(check_firmware(board.firmware, board.sha256))
        if key is not None:
            checks.append(check_free(key, "usbdux://"))
        checks.append(check_udev("usbdux"))
    for check in checks[:2]:
        check.needed = needed
    return checks


def serial_checks(board: Any) -> list[Check]:
    """The ports on the machine; for a serial:// device path, that device."""
    checks = [check_serial_ports()]
    if board is None or board.scheme != "serial" or board.emulate is not None:
        return checks
    port = board.port_name
    if not port or "://" in port:  # a pyserial URL (socket://, loop://): nothing local
        return checks
    checks.append(check_serial_device(port))
    checks.append(check_free(os.path.realpath(port), f"serial://{port}"))
    checks.append(check_udev("serial"))
    return checks


def collect(board_check: Check, board: Any, rate_hz: float, log_dir: Path) -> list[Check]:
    """Every check, in the order a person fixes them."""
    checks = [check_python(), check_packages(), board_check, check_log_folder(log_dir, rate_hz)]
    checks += usbdux_checks(board) + serial_checks(board)
    hardware = board is not None and board.scheme in ("usbdux", "serial")
    checks.append(check_groups(("runbot", "dialout") if hardware and board.scheme == "serial"
                               else ("runbot",)))
    checks += [check_realtime(), check_memlock(), check_governor(), check_clocksource(),
               check_service()]
    return checks


def doctor_command(args: argparse.Namespace) -> int:
    from runbot_hw.config.run_config import load_config
    from runbot_hw.config.shipped_files import resolve_file

    config = load_config(resolve_file("config", args.config) if args.config else None)
    url = args.board or config.board
    log_dir = args.log_dir or config.log_dir
    board_check, board = check_board(url, config.rate_hz)  # a URL that is none: exit 2
    print(f"runbot doctor: board {url} (config {config.source})")
    checks = collect(board_check, board, config.rate_hz, log_dir)
    for check in checks:
        print(check.line())
    failed = [c.name for c in checks if c.needed and not c.ok]
    if failed:
        print(f"not ready for {url}: {', '.join(failed)}")
        return EXIT_FAULT
    warned = sum(not c.ok for c in checks)
    print(f"ready for {url}" + (f" ({warned} warning(s): not needed by this board)"
                                if warned else ""))
    return 0


CHECKS: tuple[Callable[..., Any], ...] = (check_python, check_packages, check_realtime,
                                          check_memlock, check_governor, check_clocksource,
                                          check_service)
"""The machine's checks that take no argument (the tests run each alone)."""
