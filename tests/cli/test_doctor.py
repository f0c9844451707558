"""``runbot doctor``: one line per check with its fix, exit 0 only when what the board needs is
ready, and never a traceback on a machine without systemd, libusb or serial ports."""

from __future__ import annotations

import os
import stat

import pytest
from hostile import run_cli

from runbot_hw.cli import doctor, main
from runbot_hw.config.shipped_files import SHIPPED

MOCK = str(SHIPPED / "config" / "mock.yaml")


def run_doctor(capsys, *args: str) -> tuple[int, list[str]]:
    code = main(["doctor", "--config", MOCK, *args])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.out.splitlines()


def line(lines: list[str], name: str) -> str:
    (found,) = [x for x in lines if x[8:].startswith(f"{name}:")]
    return found


def no_libusb(monkeypatch) -> None:
    import usb.backend.libusb0
    import usb.backend.libusb1
    import usb.backend.openusb

    for module in (usb.backend.libusb1, usb.backend.libusb0, usb.backend.openusb):
        monkeypatch.setattr(module, "get_backend", lambda *a, **k: None)


@pytest.fixture
def bare_machine(monkeypatch, tmp_path):
    """No libusb, an empty USB bus, no udev rules, no systemd."""
    no_libusb(monkeypatch)
    (tmp_path / "usb").mkdir()
    monkeypatch.setattr(doctor, "SYSFS_USB", tmp_path / "usb")
    monkeypatch.setattr(doctor, "UDEV_DIRS", (tmp_path / "rules.d",))
    monkeypatch.setattr(doctor.shutil, "which", lambda name: None)
    return tmp_path


def test_the_mock_is_ready_on_a_bare_machine_and_hardware_lines_only_warn(capsys,
                                                                           bare_machine):
    code, lines = run_doctor(capsys, "--board", "mock://", "--log-dir", str(bare_machine))
    assert code == 0, lines
    assert lines[0].startswith("runbot doctor: board mock://")
    for name in ("Python", "packages", "board", "log folder"):
        assert line(lines, name).startswith("  ok  ")
    assert line(lines, "libusb").startswith("  warn  libusb: pyusb finds no libusb-1.0 backend;"
                                            " fix: sudo apt install libusb-1.0-0")
    assert line(lines, "USB-DUX").startswith("  warn")
    assert line(lines, "service") == "  ok    service: no systemd here: run `runbot run` by hand"
    assert lines[-1].startswith("ready for mock://")
    assert len(lines) <= 24  # one screen


def test_usbdux_on_a_bare_machine_is_not_ready_with_each_fix(capsys, bare_machine):
    code, lines = run_doctor(capsys, "--board", f"usbdux://?firmware={bare_machine}/no.bin",
                             "--log-dir", str(bare_machine))
    assert code == 1
    assert line(lines, "libusb").startswith("  FAIL  libusb: pyusb finds no libusb-1.0 backend")
    assert "fix: plug it into a USB 2.0 port" in line(lines, "USB-DUX")
    assert "No such file or directory; fix: sudo apt install firmware-linux-free" in \
        line(lines, "USB-DUX firmware")
    assert line(lines, "udev rule").startswith("  warn  udev rule: 60-runbot-usbdux.rules is "
                                               "not installed; fix: `runbot service install`")
    assert lines[-1] == (f"not ready for usbdux://?firmware={bare_machine}/no.bin: libusb, "
                         "USB-DUX, USB-DUX firmware")


def fake_usb_device(root, name="1-1.2", product="0001", bus=1, num=5) -> None:
    dev = root / "usb" / name
    dev.mkdir(parents=True)
    for key, value in (("idVendor", "13d8"), ("idProduct", product), ("busnum", str(bus)),
                       ("devnum", str(num))):
        (dev / key).write_text(value + "\n")


def test_a_usbdux_on_the_bus_its_firmware_and_its_lock(capsys, bare_machine, monkeypatch):
    from firmware_io.locks import BoardLock

    fake_usb_device(bare_machine)
    firmware = bare_machine / "usbdux_firmware.bin"
    firmware.write_bytes(bytes(range(256)) * 7)
    (bare_machine / "rules.d").mkdir()
    (bare_machine / "rules.d" / "60-runbot-usbdux.rules").write_text("# rule\n")
    url = f"usbdux://?firmware={firmware}"
    lock = BoardLock("usb-1-1.2", "usbdux://")
    lock.acquire()
    try:
        code, lines = run_doctor(capsys, "--board", url, "--log-dir", str(bare_machine))
    finally:
        lock.release()
    assert code == 1
    usbdux = line(lines, "USB-DUX")
    assert "13d8:0001 at 1-1.2 (firmware not loaded yet" in usbdux
    assert "/dev/bus/usb/001/005 is not writable by you" in usbdux  # no such node here
    assert line(lines, "USB-DUX firmware").startswith(f"  ok    USB-DUX firmware: {firmware}, "
                                                      "1792 bytes, sha256 ")
    assert f"is in use by pid {os.getpid()} (" in line(lines, "in use")
    assert line(lines, "udev rule").startswith("  ok  ")
    code, lines = run_doctor(capsys, "--board", url + "&sha256=" + "0" * 64, "--log-dir",
                             str(bare_machine))
    assert "sha256" in line(lines, "USB-DUX firmware") and code == 1


def test_a_serial_device_present_free_then_in_use(capsys, bare_machine):
    from firmware_io.mock import MockBoard
    from firmware_io.serial_bridge.driver import SerialBridgeBoard
    from firmware_io.serial_bridge.emulator import PtyEmulator

    emulator = PtyEmulator(MockBoard(lockstep=True), realtime=False).start()
    url = f"serial://{emulator.port}"
    try:
        code, lines = run_doctor(capsys, "--board", url, "--log-dir", str(bare_machine))
        assert code == 0, lines
        assert line(lines, "serial device") == f"  ok    serial device: {emulator.port}"
        assert line(lines, "in use") == f"  ok    in use: {url} is free"
        with SerialBridgeBoard(port=emulator.port, rate_hz=250.0):
            code, lines = run_doctor(capsys, "--board", url, "--log-dir", str(bare_machine))
        assert code == 1
        assert f"{url} is in use by pid {os.getpid()} (" in line(lines, "in use")
        assert lines[-1] == f"not ready for {url}: in use"
    finally:
        emulator.close()
    code, lines = run_doctor(capsys, "--board", "serial:///dev/ttyNOPE9", "--log-dir",
                             str(bare_machine))
    assert code == 1
    assert "/dev/ttyNOPE9: No such file or directory; fix: plug the bridge in" in \
        line(lines, "serial device")


def test_the_service_state_comes_from_systemctl(capsys, tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    systemctl = bin_dir / "systemctl"
    systemctl.write_text("#!/bin/sh\necho active\n")
    systemctl.chmod(systemctl.stat().st_mode | stat.S_IXUSR)
    (tmp_path / "systemd").mkdir()
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setattr(doctor, "SYSTEMD_RUN", tmp_path / "systemd")
    check = doctor.check_service()
    assert check.ok and "runbot.service is active: it holds the board" in check.detail


def test_a_log_folder_that_cannot_be_written_or_is_full_is_not_ready(capsys, tmp_path,
                                                                      monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, lines = run_doctor(capsys, "--board", "mock://", "--log-dir", str(blocker / "logs"))
    assert code == 1 and "is not a folder you can write" in line(lines, "log folder")
    monkeypatch.setattr(doctor.shutil, "disk_usage",
                        lambda path: type("U", (), {"free": 100 * 2**20})())
    code, lines = run_doctor(capsys, "--board", "mock://", "--log-dir", str(tmp_path))
    assert code == 1 and "0.1 GiB free, 0 h of log at 250 Hz" in line(lines, "log folder")


def test_a_board_url_that_is_none_is_bad_input(capsys):
    for url in ("nope://", "mock://?seeds=1", "usbdux://?ad=lhip:9"):
        code, err = run_cli(capsys, "doctor", "--board", url)
        assert code == 2 and len(err.strip().splitlines()) == 1


def test_a_driver_that_cannot_be_imported_is_a_not_ready_line(capsys, monkeypatch, tmp_path):
    from firmware_io import board as boards

    monkeypatch.setitem(boards._registry, "broken", "no_such_module_anywhere:Board")
    code, lines = run_doctor(capsys, "--board", "broken://", "--log-dir", str(tmp_path))
    assert code == 1
    assert "needs no_such_module_anywhere, which cannot be imported" in line(lines, "board")


@pytest.mark.parametrize("check", doctor.CHECKS)
def test_every_machine_check_answers_with_a_line(check):
    result = check()
    assert isinstance(result, doctor.Check) and result.detail and "\n" not in result.line()
