"""The timed emulated USB-DUX in its own process (firmware_io.usbdux.remote): the driver runs
against it through pyusb as against the in-process emulator, and what the board saw comes back."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from firmware_io import BoardConfigError, BoardDisconnectedError
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.usbdux import protocol as p
from firmware_io.usbdux.driver import UsbDuxBoard
from firmware_io.usbdux.remote import (
    CODE_NS,
    EmulatorProcess,
    time_code_age_ns,
    time_code_volts,
)


@pytest.fixture(scope="module")
def emulator() -> Iterator[EmulatorProcess]:
    with EmulatorProcess() as em:
        yield em


def test_the_time_code_gives_a_samples_age_to_its_unit():
    t = 123_456_789_012
    for age in (0, 10_000, 1_234_567, 40_950_000):
        assert abs(time_code_age_ns(time_code_volts(t), t + age) - age) < CODE_NS
    assert abs(time_code_volts(t)) <= 4.096


def test_the_driver_streams_against_the_board_in_another_process(emulator):
    board = UsbDuxBoard(backend=emulator.backend(), firmware=bytes(1770), rate_hz=250.0).open()
    try:
        start = time.monotonic_ns()
        ages = []
        for k in range(75):  # 0.3 s at 250 Hz
            sample = board.read()
            ages.append(time_code_age_ns(sample.analog["accel"], time.monotonic_ns()))
            board.write(RawCommand(dict.fromkeys(JOINTS, 0.25 + 0.01 * (k % 3)), 1700.0))
            time.sleep(0.004)
        stop = time.monotonic_ns()
        frames, gaps = emulator.call("bus.pulse_record", stop)
        da_log = emulator.get("bus.da_log")
    finally:
        board.close()
    played = [(t, pat) for t, pat in frames if start <= t <= stop]
    assert len(played) >= 10  # 20 ms frames over 0.3 s
    assert not [g for g in gaps if g[1] > start and g[0] < stop]
    assert p.pwm_pulse_us(played[-1][1], 0, emulator.get("pwm_delay")) == \
        pytest.approx(1700.0, abs=20.0)  # what the control thread last wrote, as the servo saw it
    volts = {round(v, 2) for t, _ch, v in da_log if start <= t <= stop}
    assert volts >= {0.25, 0.26, 0.27}  # each written command reached the converters
    assert 0 < sorted(ages)[len(ages) // 2] < 5_000_000  # the newest scan, not a stale one


def test_an_unplug_in_the_other_process_reaches_the_driver_as_enodev():
    with EmulatorProcess() as em:
        board = UsbDuxBoard(backend=em.backend(), firmware=bytes(1770), rate_hz=250.0).open()
        board.read()
        em.set("plugged", False)
        with pytest.raises(BoardDisconnectedError, match="unplugged"):
            for _ in range(50):
                board.read()
                board.write(RawCommand(dict.fromkeys(JOINTS, 0.0), 1500.0))
                time.sleep(0.004)
        board.close()
        assert em.process.is_alive()
    assert not em.process.is_alive()  # closing the host side ends the child


def test_a_factory_that_fails_is_refused_in_one_line():
    with pytest.raises(BoardConfigError, match="no_such_factory"):
        EmulatorProcess("firmware_io.usbdux.remote:no_such_factory")
