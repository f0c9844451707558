"""The USB-DUX driver against the emulated board, through pyusb's own calls."""

from __future__ import annotations

import struct

import pytest

from firmware_io import (
    BoardBusyError,
    BoardConfigError,
    BoardDisconnectedError,
    BoardProtocolError,
    open_board,
)
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.usbdux import protocol as p
from firmware_io.usbdux.driver import UsbDuxBoard
from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend
from runbot_hw.config.run_config import load_config
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
from runbot_hw.experiment.trial import run_trial

IMAGE = bytes(range(256)) * 7  # 1792 bytes: the emulator runs any image, like the FX2 loader


def board_with(emulated: EmulatedUsbDux, **kwargs) -> UsbDuxBoard:
    return UsbDuxBoard(backend=UsbDuxBackend(emulated), firmware=IMAGE, **kwargs)


@pytest.mark.parametrize(("channel", "range_index", "expected"), [
    (5, 0, 0x5C), (5, 1, 0x54), (5, 2, 0x58), (5, 3, 0x50), (0, 0, 0x0C), (7, 3, 0x70)])
def test_adc_control_byte(channel, range_index, expected):
    assert p.adc_control_byte(channel, range_index) == expected


def test_command_buffers():
    # §3.4 example: channels 0, 1, 2 at ±4.096 V
    assert p.mult_ai([0x0C, 0x1C, 0x2C]) == bytes([0, 3, 0x0C, 0x1C, 0x2C]) + bytes(21)
    # §5 example: channel 2, code 0x800; bits above 11 are masked off
    assert p.ao([(2, 0x800)])[:5] == bytes([1, 1, 0x00, 0x08, 0x80])
    assert p.ao([(2, 0xF800)])[:5] == bytes([1, 1, 0x00, 0x08, 0x80])
    assert len(p.ao([(0, 1)] * 4)) == p.CMD_SIZE


def test_ad_codes_bipolar_twos_complement_and_unipolar():
    assert p.decode_ai(0x7FF, 0) == pytest.approx(4.094)
    assert p.decode_ai(0x800, 0) == pytest.approx(-4.096)
    assert p.decode_ai(0xFFF, 0) == pytest.approx(-0.002)
    assert p.decode_ai(0x800, 2) == pytest.approx(2.048)
    for volts in (-4.0, -0.5, 0.0, 1.234, 4.0):
        assert p.decode_ai(p.encode_ai(volts, 0), 0) == pytest.approx(volts, abs=0.001)
    assert p.da_volts(p.da_code(0.0)) == pytest.approx(0.0)
    assert p.da_code(9.0) == 4095 and p.da_code(-9.0) == 0


def test_upload_sequence_and_live_check():
    emulated = EmulatedUsbDux()
    with board_with(emulated):
        assert emulated.alt == 3 and emulated.configured == 1 and emulated.claimed
        assert emulated.running and bytes(emulated.ram[:len(IMAGE)]) == IMAGE
        assert emulated.commands[0][:3] == bytes([3, 0, 0])  # the DIO live check
        assert emulated.commands[1][0] == p.CMD_MULT_AI and emulated.commands[1][1] == 7


def test_da_and_ad_round_trip():
    volts_in = {0: 0.5, 1: -1.25, 2: 2.0, 3: -0.004, 4: 0.1, 5: 3.3, 6: 1.65}
    written = {}
    emulated = EmulatedUsbDux(analog=lambda ch: volts_in.get(ch, 0.0),
                              on_da=lambda ch, v: written.__setitem__(ch, v))
    with board_with(emulated) as board:
        sample = board.read()
        assert sample.analog["lknee"] == pytest.approx(-1.25, abs=0.001)
        assert sample.analog["accel"] == pytest.approx(1.65, abs=0.001)
        board.write(RawCommand({"lhip": 1.0, "lknee": -2.2, "rhip": 0.0, "rknee": 4.5},
                               1500.0))
    assert written[0] == pytest.approx(1.0, abs=0.001)
    assert written[1] == pytest.approx(-2.2, abs=0.001)
    assert written[3] == pytest.approx(4.094)  # clamped to the converter's top


def test_replies_echo_and_stale_ones_are_skipped():
    emulated = EmulatedUsbDux()
    with board_with(emulated) as board:
        emulated.dio_in = 0x5A
        board._command(p.single_ai(p.adc_control_byte(0, 0)), "x")
        emulated.reply = struct.pack("<H", 3).ljust(16, b"\0")  # a stale DIO reply in EP8
        reply = board._reply(p.CMD_SINGLE_AI, "single AD")
        assert struct.unpack("<H", reply[:2])[0] == p.CMD_SINGLE_AI
        board._command(p.dio_bits(0x0F, 0x03), "dio")
        pins = board._reply(p.CMD_DIO_BITS, "dio")[2]
        assert pins == (0x03 & 0x0F) | (0x5A & 0xF0)


def test_counters_read_and_write():
    emulated = EmulatedUsbDux()
    with board_with(emulated) as board:
        board._command(p.command(p.CMD_TIMER_WR, [1, 0x34, 0x12]), "counter write")
        board._command(p.command(p.CMD_TIMER_RD), "counter read")
        words = struct.unpack("<5H", board._reply(p.CMD_TIMER_RD, "counter read")[:10])
        assert words[2] == 0x1234


def test_missing_firmware_file_is_a_clear_error(tmp_path):
    board = UsbDuxBoard(backend=UsbDuxBackend(EmulatedUsbDux()),
                        firmware=tmp_path / "usbdux_firmware.bin")
    with pytest.raises(BoardConfigError, match="firmware-linux-free"):
        board.open()


def test_wrong_sha256_is_refused(tmp_path):
    image = tmp_path / "fw.bin"
    image.write_bytes(IMAGE)
    board = UsbDuxBoard(backend=UsbDuxBackend(EmulatedUsbDux()), firmware=image,
                        sha256="00" * 32)
    with pytest.raises(BoardConfigError, match="sha256"):
        board.open()


def test_old_firmware_without_echo_is_refused():
    with pytest.raises(BoardProtocolError, match="echoing command 3"):
        board_with(EmulatedUsbDux(echo=False)).open()


def test_kernel_driver_that_cannot_be_detached():
    emulated = EmulatedUsbDux(kernel_driver=True, kernel_driver_detachable=False)
    with pytest.raises(BoardBusyError, match="kernel driver"):
        board_with(emulated).open()
    detachable = EmulatedUsbDux(kernel_driver=True)
    with board_with(detachable):
        assert not detachable.kernel_driver


def test_no_device_and_unplug():
    emulated = EmulatedUsbDux()
    emulated.plugged = False
    with pytest.raises(Exception, match="no USB-DUX"):
        board_with(emulated).open()
    emulated.plugged = True
    board = board_with(emulated).open()
    board.read()
    emulated.plugged = False
    with pytest.raises(BoardDisconnectedError, match="unplugged"):
        for _ in range(100):  # a scan received before the unplug may still be handed out
            board.read()
    board.close()


def test_a_stall_gets_one_clear_halt_then_fails():
    emulated = EmulatedUsbDux()
    with board_with(emulated, threaded=False) as board:
        emulated.stall_next.add(p.EP_CMD)
        board.write(RawCommand(dict.fromkeys(JOINTS, 0.0), 1500.0))  # cleared once, retried
        assert p.EP_CMD not in emulated.halted
        emulated.halted.add(p.EP_CMD)
        emulated.stall_next.add(p.EP_CMD)

        def stall_again(*_):
            emulated.halted.add(p.EP_CMD)

        board.dev.clear_halt = stall_again  # the endpoint stays halted
        with pytest.raises(BoardProtocolError, match="DA write failed"):
            board.write(RawCommand(dict.fromkeys(JOINTS, 0.0), 1500.0))


def test_unplug_mid_run_latches_safe_off():
    config = load_config()
    pipeline = build_pipeline(config)
    board = open_board("usbdux://?emulate=sim&track=level&seed=1", rate_hz=250.0).open()
    emulated = board.backend.board
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=200, latch=True)
    loop.on_tick = lambda tick, _rec: setattr(emulated, "plugged", tick < 100)
    result = loop.run()
    assert result.fault is not None and "unplugged" in result.fault
    assert loop.status()["state"] == "latched"


def test_the_simulated_robot_walks_track_1_through_the_emulated_board():
    config = load_config().replace(w=0.0)
    pipeline = build_pipeline(config)
    direct = run_trial(config, track="1", seed=3, duration_s=40.0, log=False,
                       pipeline=pipeline).outcome
    board = open_board("usbdux://?emulate=sim&track=1&seed=3", rate_hz=250.0)
    assert board.calibration_kind == "sim"
    board.open()
    sim = board.source
    stop_when_done = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=40 * 250)
    stop_when_done.on_tick = lambda tick, _r: sim.done and stop_when_done.stop.set()
    stop_when_done.run()
    through = sim.outcome()
    board.close()
    assert through.fell == direct.fell and through.section == direct.section
    assert through.distance_m == pytest.approx(direct.distance_m, abs=0.1)


def test_pwm_period_and_patterns():
    assert p.pwm_period_s(195) == pytest.approx(0.020, abs=0.0001)  # "195 gives 50.007 Hz"
    delay = p.pwm_delay_for(0.005)
    pattern = p.pwm_pattern({0: 1500.0, 3: 600.0}, delay)
    assert len(pattern) == 512 and pattern[0] == 0b1001 and pattern[-1] == 0
    assert p.pwm_pulse_us(pattern, 0, delay) == pytest.approx(1500.0, abs=10.0)
    assert p.pwm_pulse_us(pattern, 3, delay) == pytest.approx(600.0, abs=10.0)


def test_the_ubc_pulse_reaches_the_board_as_pwm():
    seen = []
    emulated = EmulatedUsbDux(on_pwm=lambda pattern, delay: seen.append(
        p.pwm_pulse_us(pattern, 0, delay)))
    with board_with(emulated, threaded=False) as board:
        assert emulated.pwm_on
        board.write(RawCommand(dict.fromkeys(JOINTS, 0.0), 1234.0))
    assert seen == [pytest.approx(1234.0, abs=40.0)]  # a slot of the 20 ms frame is 39 µs


def test_full_speed_board_refuses_clearly():
    with pytest.raises(BoardConfigError, match="high-speed"):
        board_with(EmulatedUsbDux(high_speed=False)).open()


def test_single_conversion_and_channel_map_from_the_url():
    board = open_board("usbdux://?ad=accel:0,lhip:1,lknee:2,rhip:3,rknee:4,lfoot:5,rfoot:6",
                       backend=UsbDuxBackend(EmulatedUsbDux(analog=lambda ch: 0.25 * ch)),
                       firmware=IMAGE)
    with board:
        assert board.convert("rknee") == pytest.approx(1.0, abs=0.002)
        assert board.read().analog["accel"] == pytest.approx(0.0, abs=0.002)
    with pytest.raises(BoardConfigError, match="ad='lhip'"):
        open_board("usbdux://?ad=lhip")


@pytest.mark.parametrize("threaded", [False, True])
def test_ad_read_times_out_when_the_firmware_stops(threaded):
    from firmware_io import BoardTimeoutError

    emulated = EmulatedUsbDux()
    board = board_with(emulated, threaded=threaded).open()
    board.read()
    emulated.running = False  # e.g. the board was reset under us
    with pytest.raises(BoardTimeoutError, match=r"(AD read|UBC PWM) timed out"):
        for _ in range(100):  # threaded: scans read before the stop may still be handed out
            board.read()
    board.close()


def test_reader_thread_hands_out_the_newest_scan_and_counts_missed_ones():
    import time

    level = [0.0]

    def analog(channel):
        level[0] += 0.001
        return level[0] if channel == 0 else 0.0

    from firmware_io.usbdux.bus import BusTiming

    board = board_with(EmulatedUsbDux(analog=analog, bus=BusTiming())).open()
    first = board.read().analog["lhip"]
    # the thread keeps draining the stream meanwhile; on a loaded machine it may take a while
    # to be scheduled, so wait for it (a bounded wait) rather than a fixed time
    deadline = time.monotonic() + 10.0
    while board.missed < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    later = board.read().analog["lhip"]
    assert later > first + 0.002 and board.missed > 0
    board.close()


REAL_FIRMWARE = "/lib/firmware/usbdux_firmware.bin"
REAL_SHA256 = "cf5de50cf5160446c3b3c4db99706f2722f6f282c2f216dab9ca517aad7b0620"


def test_the_real_firmware_image_arrives_whole():
    from pathlib import Path

    if not Path(REAL_FIRMWARE).exists():
        pytest.skip("Debian's firmware-linux-free is not installed")
    emulated = EmulatedUsbDux()
    with UsbDuxBoard(backend=UsbDuxBackend(emulated), firmware=Path(REAL_FIRMWARE),
                     sha256=REAL_SHA256):
        assert emulated.firmware_size == 1770
        assert bytes(emulated.ram[:1770]) == Path(REAL_FIRMWARE).read_bytes()


def test_dio_config_and_pwm_off():
    emulated = EmulatedUsbDux()
    with board_with(emulated, threaded=False) as board:
        board._command(p.command(p.CMD_DIO_CFG, [0xF0]), "dio config")
        assert emulated.dio_dir == 0xF0
        board._command(p.command(p.CMD_PWM_OFF), "pwm off")
        assert not emulated.pwm_on
        with pytest.raises(Exception, match="UBC PWM timed out"):
            board.write(RawCommand(dict.fromkeys(JOINTS, 0.0), 1500.0))  # EP4 not drained


def test_nothing_answers_before_the_firmware_runs():
    import usb.core

    emulated = EmulatedUsbDux()
    backend = UsbDuxBackend(emulated)
    dev = usb.core.find(idVendor=p.VENDOR, idProduct=0x0001, backend=backend)
    dev.set_configuration()
    dev.set_interface_altsetting(0, 3)
    with pytest.raises(usb.core.USBTimeoutError):
        dev.write(p.EP_CMD, p.dio_bits(0, 0), 100)
