"""The USB-DUX driver against the emulated board with its bus in time (firmware_io.usbdux.bus):
EP4 fed at the PWM frame rate with no gap, the control thread never waiting on the bus, the
watchdog, an unplug while streaming, and the AD stream restarting after its command was lost.

These run in real time, a second or less each; they assert what happened, not how fast."""

from __future__ import annotations

import gc
import time
from collections.abc import Iterator

import pytest

from firmware_io import BoardDisconnectedError, BoardTimeoutError, open_board
from firmware_io.samples import JOINTS, RawCommand, zero_command
from firmware_io.usbdux import protocol as p
from firmware_io.usbdux.bus import MICROFRAME_NS, BusTiming, scan_period_ns
from firmware_io.usbdux.driver import UsbDuxBoard
from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend

IMAGE = bytes(1770)


def timed_board(emulated: EmulatedUsbDux | None = None, **kwargs) -> UsbDuxBoard:
    emulated = emulated or EmulatedUsbDux(bus=BusTiming())
    return UsbDuxBoard(backend=UsbDuxBackend(emulated), firmware=IMAGE, **kwargs)


def command(volts: float, pulse_us: float) -> RawCommand:
    return RawCommand(dict.fromkeys(JOINTS, volts), pulse_us)


def run_loop(board: UsbDuxBoard, seconds: float, rate_hz: float,
             pulse_us: float = 1500.0) -> list[float]:
    """A control loop at ``rate_hz``: read, then write; returns each write()'s duration."""
    costs = []
    period = 1.0 / rate_hz
    next_t = time.monotonic()
    end = next_t + seconds
    while next_t < end:
        board.read()
        t = time.perf_counter()
        board.write(command(0.5, pulse_us))
        costs.append(time.perf_counter() - t)
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    return costs


@pytest.fixture(autouse=True)
def daemon_gc() -> Iterator[None]:
    """The daemon's collector policy (runbot_hw.daemon.process) for every test here:
    start-up objects frozen, no automatic collection while the board runs. A full collection
    over the whole test run's heap holds the interpreter lock long enough to starve the PWM
    thread (a 2 ms gap was seen in a 5 ms-frame train); the daemon never runs one."""
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()


def test_scan_periods_follow_the_firmwares_table():
    assert [scan_period_ns(n) // MICROFRAME_NS for n in (1, 2, 3, 4, 5, 7, 8)] == \
        [1, 2, 4, 4, 8, 8, 8]
    assert scan_period_ns(7, high_speed=False) == 1_000_000


def test_the_pulse_train_has_no_gap_while_the_loop_runs_and_carries_its_pulse():
    emulated = EmulatedUsbDux(bus=BusTiming())
    board = timed_board(emulated).open()  # the default 20 ms frame: 60 ms of pulses queued
    start = time.monotonic_ns()
    run_loop(board, 1.0, 250.0, pulse_us=1800.0)
    stop = time.monotonic_ns()
    frames, gaps = emulated.bus.pulse_record(stop)
    board.close()
    played = [(t, pattern) for t, pattern in frames if start <= t <= stop]
    assert len(played) >= 1.0 / 0.020 * 0.9  # one frame per 20 ms
    assert [g for g in gaps if g[1] > start and g[0] < stop] == []
    later = [p.pwm_pulse_us(pattern, 0, emulated.pwm_delay) for t, pattern in played
             if t > start + 80_000_000]  # the loop's pulse within four frames
    assert later and all(abs(us - 1800.0) < 10.0 for us in later)
    assert emulated.commands[-1][0] == p.CMD_PWM_OFF  # close: stream cancelled, then cmd 8


def test_a_stopped_feed_shows_as_a_gap():
    """The record is not blind: EP4 left empty is a gap in the pulse train."""
    bus = BusTiming()
    bus.pwm_on(5_000_000)
    pattern = p.pwm_pattern({0: 1500.0}, p.pwm_delay_for(0.005))
    assert bus.ep4_write(pattern, 100_000_000)
    time.sleep(0.02)
    frames, gaps = bus.pulse_record()
    assert len(frames) == 1 and len(gaps) == 1
    assert gaps[0][1] - gaps[0][0] >= 10_000_000  # idle from the end of the first frame


def test_write_never_waits_on_the_bus():
    """With EP4 NAKing for ever (PWM stopped under the driver) write() still returns at once;
    the PWM thread's timeout is raised by a later call."""
    emulated = EmulatedUsbDux(bus=BusTiming())
    board = timed_board(emulated).open()
    board.write(command(0.0, 1500.0))
    emulated.command(p.command(p.CMD_PWM_OFF))  # the GPIF stops draining EP4
    worst = max(run_loop(board, 0.3, 250.0))
    assert worst < 0.1  # a blocked bulk write would take the full 1 s timeout
    with pytest.raises(BoardTimeoutError, match="UBC PWM timed out"):
        run_loop(board, 1.5, 250.0)
    board.close()


def test_the_watchdog_zeroes_the_motors_when_the_loop_stalls():
    emulated = EmulatedUsbDux(bus=BusTiming())
    board = timed_board(emulated, rate_hz=250.0).open()
    assert board.watchdog_s == pytest.approx(0.06)  # 5 periods, at least 60 ms
    run_loop(board, 0.3, 250.0)
    stalled = time.monotonic_ns()
    time.sleep(0.1)  # no write for 100 ms
    zeroed = [t for t, _ch, volts in emulated.bus.da_log if t > stalled and abs(volts) < 0.002]
    assert len(zeroed) == 4  # all four motors, once
    assert max(zeroed) - stalled <= 60_000_000 + 5_000_000  # within the timeout (+ slack)
    assert emulated.bus.pulse_record()[0][-1][1] == board._pattern_for(board.ubc_zero_pulse_us)
    board.write(zero_command(board.ubc_zero_pulse_us))  # the loop's safe-off goes out
    with pytest.raises(BoardTimeoutError, match="watchdog"):
        board.read()  # raised once: the loop latches
    board.read()  # and after its reset the board goes on
    board.write(command(0.5, 1500.0))
    board.write(zero_command(board.ubc_zero_pulse_us))
    time.sleep(0.05)  # a latched loop writes nothing: after the safe command, no trip
    board.read()
    assert board.trips == 1
    board.close()


def test_unplugging_while_streaming_is_raised_by_the_next_call():
    emulated = EmulatedUsbDux(bus=BusTiming())
    board = timed_board(emulated).open()
    run_loop(board, 0.1, 250.0)
    emulated.plugged = False
    with pytest.raises(BoardDisconnectedError, match="unplugged"):
        run_loop(board, 1.0, 250.0)
    threads = list(board._threads)
    t = time.monotonic()
    board.close()  # no thread left hanging on the gone device
    assert time.monotonic() - t < 2.0
    assert len(threads) == 2 and not any(th.is_alive() for th in threads)


def test_the_ad_stream_restarts_when_its_command_was_lost():
    emulated = EmulatedUsbDux(bus=BusTiming())
    emulated.lose_next.add(p.CMD_MULT_AI)  # the stream start never reaches the firmware
    board = timed_board(emulated).open()
    sample = None
    for _ in range(5):
        try:
            sample = board.read()
            break
        except BoardTimeoutError:
            continue
    assert sample is not None and board.restarts == 1
    assert [c[0] for c in emulated.commands].count(p.CMD_MULT_AI) == 1  # the restart's
    board.close()


def test_timed_emulation_by_url_needs_a_source_on_its_own_clock():
    board = open_board("usbdux://?emulate=mock&timed=1&pwm_frame_ms=5", rate_hz=250.0)
    assert board.threaded and board.pwm_frame_s == pytest.approx(0.005, abs=1e-4)
    with board:
        board.read()
    from firmware_io import BoardConfigError

    with pytest.raises(BoardConfigError, match="its own clock"):
        open_board("usbdux://?emulate=sim&timed=1")
    with pytest.raises(BoardConfigError, match="pwm_frame_ms"):
        open_board("usbdux://?pwm_frame_ms=1")


def test_the_control_loop_runs_on_the_timed_board_without_a_gap(tmp_path):
    """What the daemon runs on its control thread, against the timed bus: no fault, no gap in
    the pulse train, the loop's final safe-off on the DA outputs."""
    from runbot_hw.config.run_config import load_config
    from runbot_hw.config.shipped_files import SHIPPED
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.daemon.control_loop import ControlLoop, RealTimePacer

    config = load_config(SHIPPED / "config" / "mock.yaml")
    board = open_board("usbdux://?emulate=mock&timed=1", rate_hz=250.0).open()
    bus = board.backend.board.bus
    loop = ControlLoop(board, build_pipeline(config), None, RealTimePacer(250.0),
                       max_ticks=250)
    start = time.monotonic_ns()
    result = loop.run()
    stop = time.monotonic_ns()
    board.safe_off()
    board.close()
    assert result.fault is None
    frames, gaps = bus.pulse_record(stop)
    assert [g for g in gaps if g[1] > start and g[0] < stop] == []
    assert len([t for t, _ in frames if start <= t <= stop]) >= 0.9 * (stop - start) / 20e6
    last = {ch: volts for _t, ch, volts in bus.da_log}
    assert last == {0: pytest.approx(0.0, abs=0.002), 1: pytest.approx(0.0, abs=0.002),
                    2: pytest.approx(0.0, abs=0.002), 3: pytest.approx(0.0, abs=0.002)}


def test_runbot_run_against_the_timed_board(tmp_path):
    from runbot_hw.cli import main

    assert main(["-q", "run", "--board", "usbdux://?emulate=mock&timed=1", "--duration", "1",
                 "--no-socket", "--log-dir", str(tmp_path)]) == 0


@pytest.mark.parametrize(("url", "names"), [
    ("usbdux://?iso_packets=0", "iso_packets"), ("usbdux://?iso_packets=1.5", "iso_packets"),
    ("usbdux://?watchdog_ms=abc", "watchdog_ms"), ("usbdux://?pwm_frame_ms=30", "pwm_frame_ms"),
    ("usbdux://?emulate=mock&timed=maybe", "timed")])
def test_bad_bus_options_are_refused_by_name(url, names):
    from firmware_io import BoardConfigError

    with pytest.raises(BoardConfigError, match=names) as error:
        open_board(url)
    assert "\n" not in str(error.value)


def test_safe_off_reaches_the_da_after_a_bus_thread_failed():
    """EP4 stuck (the PWM thread times out): every later write fails, except the safe-off,
    which the driver then sends itself, so the motors do not keep their last volts."""
    emulated = EmulatedUsbDux(bus=BusTiming())
    board = timed_board(emulated).open()
    board.write(command(0.8, 1500.0))
    emulated.command(p.command(p.CMD_PWM_OFF))  # the GPIF stops draining EP4
    with pytest.raises(BoardTimeoutError, match="UBC PWM timed out"):
        run_loop(board, 1.5, 250.0)
    with pytest.raises(BoardTimeoutError):
        board.write(command(0.8, 1500.0))
    before = time.monotonic_ns()
    board.safe_off()
    zeroed = {ch for t, ch, volts in emulated.bus.da_log if t >= before and abs(volts) < 0.002}
    assert zeroed == {0, 1, 2, 3}
    board.close()


def test_iso_transfers_are_one_packet_from_500_hz_on_unless_given():
    assert UsbDuxBoard(backend=None, firmware=IMAGE, rate_hz=250.0).iso_packets == 2
    assert UsbDuxBoard(backend=None, firmware=IMAGE, rate_hz=1000.0).iso_packets == 1
    assert UsbDuxBoard(backend=None, firmware=IMAGE, rate_hz=1000.0,
                       iso_packets=4).iso_packets == 4
    board = open_board("usbdux://?emulate=mock&timed=1&iso_packets=3", rate_hz=1000.0)
    assert board.describe()["iso_packets"] == 3
