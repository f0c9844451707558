"""Hostile suite, starting a board as a careless operator or a second user would: a channel
map the board cannot have, a machine without libusb, a board another daemon drives, a log
folder deleted under a run. Each ends in one line with the documented exit status, never a
traceback, and never leaves a robot driven."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from hostile import one_error_line, run_cli

from runbot_hw.config.shipped_files import SHIPPED

MOCK = str(SHIPPED / "config" / "mock.yaml")
SIM_CAL = str(SHIPPED / "calibration" / "sim.yaml")


@pytest.mark.parametrize(("url", "message"), [
    ("usbdux://?ad=lhip:8,lknee:1,rhip:2,rknee:3,lfoot:4,rfoot:5,accel:6", "channels must be "
     "distinct, 0–7"),
    ("usbdux://?ad=lhip:0,lknee:1,rhip:2,rknee:3,lfoot:4,rfoot:5,accel:15", "0–7"),
    ("usbdux://?da=lhip:0,lknee:1,rhip:2", "every motor needs its own DA channel"),
    ("usbdux://?da=lhip:0,lknee:1,rhip:2,rknee:4", "0–3"),
    ("usbdux://?emulate=sim&da=lhip:0", None),  # with emulate the options are the source's
])
@pytest.mark.parametrize("command", ["safe-off", "jog"])
def test_a_channel_map_the_board_cannot_have_is_refused_at_the_url(capsys, url, message,
                                                                    command):
    argv = [command, "--board", url, "--calibration", SIM_CAL]
    if command == "jog":
        argv += ["lhip", "0.5", "--hold-s", "0.1"]
    code, err = run_cli(capsys, *argv)
    assert code == 2, err
    line = one_error_line(err)
    if message is not None:
        assert message in line
    assert len(err.strip().splitlines()) == 1


def no_backend(monkeypatch: pytest.MonkeyPatch) -> None:
    """pyusb finds no backend, as on a machine without libusb."""
    import usb.backend.libusb0
    import usb.backend.libusb1
    import usb.backend.openusb

    for module in (usb.backend.libusb1, usb.backend.libusb0, usb.backend.openusb):
        monkeypatch.setattr(module, "get_backend", lambda *a, **k: None)


@pytest.mark.parametrize("command", [
    ["safe-off", "--board", "usbdux://?firmware=FW", "--calibration", SIM_CAL],
    ["jog", "--board", "usbdux://?firmware=FW", "--calibration", "CAL", "lknee", "0.5",
     "--hold-s", "0.1"],
])
def test_usbdux_without_libusb_is_one_line_and_exit_3(capsys, monkeypatch, tmp_path, command):
    firmware = tmp_path / "usbdux_firmware.bin"
    firmware.write_bytes(bytes(1770))
    calibration = tmp_path / "robot.yaml"  # a USB-DUX robot's (the mock's numbers)
    calibration.write_text((SHIPPED / "calibration" / "mock.yaml").read_text().replace(
        "board: mock", "board: usbdux"))
    no_backend(monkeypatch)
    argv = [a.replace("FW", str(firmware)).replace("CAL", str(calibration)) for a in command]
    code, err = run_cli(capsys, *argv)
    assert code == 3, err
    line = one_error_line(err)
    assert "libusb is not installed (pyusb finds no backend)" in line
    assert "apt install libusb-1.0-0" in line
    assert len(err.strip().splitlines()) == 1


def test_a_second_daemon_on_one_serial_board_is_one_line_and_exit_3(tmp_path):
    """The first daemon drives a bridge device on a pty; a second `runbot run` (and a jog)
    on the same device is refused naming the first's pid, and the first goes on."""
    from processes import wait_for_log

    from firmware_io.mock import MockBoard
    from firmware_io.serial_bridge.emulator import PtyEmulator

    calibration = tmp_path / "serial.yaml"  # the mock's robot behind a serial bridge
    calibration.write_text((SHIPPED / "calibration" / "mock.yaml").read_text().replace(
        "board: mock", "board: serial"))
    config = tmp_path / "serial-run.yaml"  # the device runs in this (busy) test process:
    config.write_text((SHIPPED / "config" / "mock.yaml").read_text() + "stall_ticks: 250\n")
    emulator = PtyEmulator(MockBoard(), realtime=True).start()
    url = f"serial://{emulator.port}"
    first = subprocess.Popen(
        [sys.executable, "-m", "runbot_hw.cli", "run", "--config", str(config), "--board", url,
         "--calibration", str(calibration), "--duration", "6", "--no-socket", "--log-dir",
         str(tmp_path / "a")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_log(tmp_path / "a", "run-*.mcap", first)
        for argv in (["run", "--duration", "1", "--no-socket", "--log-dir", str(tmp_path / "b")],
                     ["jog", "lhip", "0.5", "--hold-s", "0.2"]):
            second = subprocess.run(
                [sys.executable, "-m", "runbot_hw.cli", argv[0], "--config", MOCK, "--board",
                 url, "--calibration", str(calibration), *argv[1:]],
                capture_output=True, text=True, timeout=60)
            assert second.returncode == 3, second.stderr
            lines = second.stderr.strip().splitlines()
            assert lines[-1].startswith(f"runbot: error: board {url} is in use by pid "
                                        f"{first.pid} (")
            assert "Traceback" not in second.stderr
        assert first.poll() is None  # the first daemon was not disturbed
    finally:
        _out, err = first.communicate(timeout=60)
        emulator.close()
    assert first.returncode == 0, err
    assert not list((tmp_path / "b").glob("*.mcap"))  # refused before a log was started


def test_a_log_folder_made_unwritable_before_the_run_is_one_line(tmp_path, capsys):
    if os.geteuid() == 0:
        folder = tmp_path / "not-a-folder"
        folder.write_text("x")  # root writes anywhere: use a file where the folder should be
        log_dir = folder / "logs"
    else:
        log_dir = tmp_path / "ro" / "logs"
        (tmp_path / "ro").mkdir(mode=0o500)
    code, err = run_cli(capsys, "run", "--config", MOCK, "--board", "mock://", "--duration",
                        "0.5", "--no-socket", "--log-dir", str(log_dir))
    assert code == 3, err
    assert str(log_dir) in one_error_line(err)
