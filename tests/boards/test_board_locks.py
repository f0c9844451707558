"""Two processes cannot drive one board: the lock files and the device locks (flock on a
serial device, the USB-DUX interface claim); and the serial bridge's safe-off goes to the
calibration's zero pulse."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import time

import pytest

from firmware_io.errors import BoardBusyError, BoardError
from firmware_io.locks import LOCK_DIR_ENV, BoardLock, lock_dir, lock_name, probe
from firmware_io.mock import MockBoard
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.serial_bridge import framing, protocol
from firmware_io.serial_bridge.driver import SerialBridgeBoard
from firmware_io.serial_bridge.emulator import PtyEmulator
from firmware_io.usbdux.driver import UsbDuxBoard
from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend

HOLD = """
import sys, time
from firmware_io.locks import BoardLock
BoardLock(sys.argv[1], "test://").acquire()
print("held", flush=True)
time.sleep(60)
"""


def test_a_lock_names_the_pid_that_holds_it_and_dies_with_it(tmp_path):
    child = subprocess.Popen([sys.executable, "-c", HOLD, "/dev/ttyX9"],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline() == "held\n"
        assert probe("/dev/ttyX9").startswith(f"pid {child.pid} (")
        lock = BoardLock("/dev/ttyX9", "serial:///dev/ttyX9")
        with pytest.raises(BoardBusyError) as error:
            lock.acquire()
        message = str(error.value)
        assert message.startswith(f"board serial:///dev/ttyX9 is in use by pid {child.pid} (")
        assert "firmware_io.locks" in message  # its command line, so a person knows it
        assert "\n" not in message
    finally:
        child.kill()
        child.wait()
    assert probe("/dev/ttyX9") is None  # the kernel dropped it with the process
    lock.acquire()
    assert lock.held and probe("/dev/ttyX9") is not None
    lock.release()
    assert probe("/dev/ttyX9") is None


def test_a_planted_link_or_fifo_is_never_opened_as_a_lock(tmp_path, monkeypatch):
    monkeypatch.setenv(LOCK_DIR_ENV, str(tmp_path))
    target = tmp_path / "victim"
    target.write_text("keep me")
    os.symlink(target, tmp_path / lock_name("/dev/ttyL"))
    with pytest.raises(BoardError, match="cannot open it"):
        BoardLock("/dev/ttyL", "serial:///dev/ttyL").acquire()
    assert target.read_text() == "keep me"
    os.mkfifo(tmp_path / lock_name("/dev/ttyF"))
    with pytest.raises(BoardError, match="not a regular file"):
        BoardLock("/dev/ttyF", "serial:///dev/ttyF").acquire()  # and it did not hang


def test_the_private_lock_folder_is_refused_when_open_to_others(tmp_path, monkeypatch):
    monkeypatch.delenv(LOCK_DIR_ENV)
    monkeypatch.setattr("firmware_io.locks.SHARED_LOCK_DIR", tmp_path / "no-run-lock")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    folder = lock_dir()
    assert folder == tmp_path / f"runbot-locks-{os.getuid()}"
    folder.mkdir(mode=0o777)
    folder.chmod(0o777)
    with pytest.raises(BoardError, match="open to others"):
        BoardLock("/dev/ttyP", "serial:///dev/ttyP").acquire()
    folder.chmod(0o700)
    lock = BoardLock("/dev/ttyP", "serial:///dev/ttyP")
    lock.acquire()
    lock.release()


def emulator_on_a_pty(realtime: bool = False) -> PtyEmulator:
    return PtyEmulator(MockBoard(lockstep=not realtime), realtime=realtime).start()


def test_a_second_serial_board_on_one_device_is_refused_naming_this_pid():
    emulator = emulator_on_a_pty()
    try:
        first = SerialBridgeBoard(port=emulator.port, rate_hz=250.0).open()
        second = SerialBridgeBoard(port=emulator.port, rate_hz=250.0)
        with pytest.raises(BoardBusyError, match=f"is in use by pid {os.getpid()} "):
            second.open()
        assert not second.is_open
        first.read()  # the first one is untouched
        first.close()
        second.open()  # free again once closed
        second.close()
    finally:
        emulator.close()


def test_the_device_flock_holds_without_the_lock_files(monkeypatch, tmp_path):
    """Another user's daemon keeps its lock files elsewhere: the flock on the device itself
    still refuses a second opener."""
    emulator = emulator_on_a_pty()
    try:
        monkeypatch.setenv(LOCK_DIR_ENV, str(tmp_path / "a"))
        first = SerialBridgeBoard(port=emulator.port, rate_hz=250.0).open()
        monkeypatch.setenv(LOCK_DIR_ENV, str(tmp_path / "b"))
        with pytest.raises(BoardBusyError, match="in use by another process"):
            SerialBridgeBoard(port=emulator.port, rate_hz=250.0).open()
        first.close()
    finally:
        emulator.close()


def test_serial_safe_off_goes_to_the_calibrations_zero_pulse():
    emulator = emulator_on_a_pty(realtime=False)
    board = SerialBridgeBoard(port=emulator.port, emulator=emulator, rate_hz=250.0,
                              ubc_zero_pulse_us=1034.7)
    with board:
        assert emulator.device.own_zero_us == 1500
        board.read()
        board.write(RawCommand(dict.fromkeys(JOINTS, 0.8), 2000.0))
        board.read()
        assert emulator.io.ubc_us == 2000
        board.safe_off()
        deadline = time.monotonic() + 2
        while emulator.io.motors != (0.0,) * 4 and time.monotonic() < deadline:
            time.sleep(0.002)
        assert emulator.io.motors == (0.0,) * 4
        assert emulator.io.ubc_us == 1035  # the calibration's, not the device's 1500
        assert emulator.device.ubc_zero_us == 1035  # its watchdog's zero too
        assert board.describe()["safe_off_ubc_us"] == 1035


def test_an_older_device_acknowledges_safe_off_without_a_pulse():
    board = SerialBridgeBoard(port="loop://", ubc_zero_pulse_us=1034.7)
    board.info = {"ubc_zero_us": 1500}
    board._dispatch(protocol.SAFE_OFF_ACK, b"")
    assert board.safe_off_ubc_us == 1500  # its own zero, and describe() says so
    board._dispatch(protocol.SAFE_OFF_ACK, struct.pack("<H", 1035))
    assert board.safe_off_ubc_us == 1035


def test_the_device_refuses_a_zero_pulse_out_of_range_but_still_goes_safe():
    from firmware_io.serial_bridge.device import Device
    from firmware_io.serial_bridge.emulator import SourceIO

    device = Device(SourceIO(MockBoard(lockstep=True)))
    device.ready = device.motors_on = True
    reply = device._handle(protocol.SAFE_OFF, struct.pack("<H", 9000), 0)
    ((kind, _seq, body),) = framing.Decoder().feed(reply)
    assert kind == protocol.ERROR and b"outside 400-2600" in body
    assert not device.motors_on and device.ubc_zero_us == 1500 and device.io.ubc_us == 1500


def test_the_device_time_unwraps_past_its_32_bits():
    board = SerialBridgeBoard(port="loop://")
    times = []
    for counter, t_us in enumerate((0xFFFF_F000, 0xFFFF_FFA0, 0x0000_0F40, 0x0000_1EE0), 1):
        board._dispatch(protocol.SAMPLE, protocol.pack_sample(t_us, counter, [0.1] * 7))
        times.append(board._sample.t_ns)
    assert times == sorted(times) and times[2] - times[1] == (0x1_0000_0F40 - 0xFFFF_FFA0) * 1000


def test_the_device_emulator_keeps_its_clock_when_the_host_stops_reading():
    """The host process stopped: nobody reads the pty. The device must go on (its watchdog
    needs it), dropping what does not fit, as a USB device's buffer does."""
    emulator = emulator_on_a_pty(realtime=True)
    board = SerialBridgeBoard(port=emulator.port, emulator=emulator, watchdog_ms=50,
                              rate_hz=1000.0)
    board.open()
    board.write(RawCommand(dict.fromkeys(JOINTS, 1.0), 1500.0))
    board._stop.set()  # the reader stops reading, as a stopped process would
    assert board._thread is not None
    board._thread.join(2)
    counter = emulator.device.counter
    time.sleep(3.0)  # at 1 kHz, 29-byte samples: more than a pty holds
    assert emulator.device.counter - counter > 1500  # its clock went on
    assert emulator.dropped > 0 and emulator.device.watchdog_trips == 1
    board.close()


def emulated_usbdux(dev: EmulatedUsbDux) -> UsbDuxBoard:
    """The real driver on its bus threads, as on hardware (no source board: locked)."""
    return UsbDuxBoard(backend=UsbDuxBackend(dev), firmware=bytes(1770), threaded=True)


def test_a_second_usbdux_driver_is_refused_by_the_lock_file_naming_the_pid():
    dev = EmulatedUsbDux()
    first = emulated_usbdux(dev).open()
    try:
        with pytest.raises(BoardBusyError) as error:
            emulated_usbdux(dev).open()
        assert str(error.value).startswith(
            f"board usbdux:// (USB-DUX on bus 1 port 1) is in use by pid {os.getpid()} (")
        assert dev.claimed  # the first one's claim is untouched
    finally:
        first.close()
    assert not dev.claimed
    emulated_usbdux(dev).open().close()


def test_the_usb_interface_claim_holds_without_the_lock_files(monkeypatch, tmp_path):
    dev = EmulatedUsbDux()
    monkeypatch.setenv(LOCK_DIR_ENV, str(tmp_path / "a"))
    first = emulated_usbdux(dev).open()
    try:
        monkeypatch.setenv(LOCK_DIR_ENV, str(tmp_path / "b"))
        with pytest.raises(BoardBusyError, match="interface 0 is claimed by another process"):
            emulated_usbdux(dev).open()
    finally:
        first.close()


def test_emulated_boards_of_a_process_take_no_lock(tmp_path, monkeypatch):
    """sim://, mock:// and the emulators are each process's own: two daemons on them are two
    robots, nothing to share."""
    from firmware_io.board import open_board

    monkeypatch.setenv(LOCK_DIR_ENV, str(tmp_path))
    with open_board("usbdux://?emulate=mock"), open_board("usbdux://?emulate=mock"), \
            open_board("serial://emulate?source=mock&lockstep=1"), open_board("mock://"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_a_read_that_timed_out_while_bytes_wait_was_this_process_stopped():
    """The device sent (bytes wait in the tty) but nobody read them: this process was
    stopped, not the device; the read waits once more before it calls the device silent."""
    emulator = emulator_on_a_pty(realtime=True)
    board = SerialBridgeBoard(port=emulator.port, emulator=emulator, rate_hz=250.0,
                              timeout_s=0.2)
    board.open()
    try:
        board.read()
        board._stop.set()  # the reader thread stops, as in a stopped process
        assert board._thread is not None
        board._thread.join(2)
        time.sleep(0.05)
        board._fresh = False
        t0 = time.monotonic()
        with pytest.raises(BoardError, match=r"no sample for 0\.2 s"):
            board.read()
        assert time.monotonic() - t0 >= 0.39  # two waits: the bytes were there
        emulator.device.period_us = 0  # now the device is silent: no bytes, one wait
        time.sleep(0.05)
        assert board._port is not None
        board._port.reset_input_buffer()
        t0 = time.monotonic()
        with pytest.raises(BoardError):
            board.read()
        assert time.monotonic() - t0 < 0.39
    finally:
        board.close()
