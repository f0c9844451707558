"""``runbot jog``: the dead-man holds the output only while input keeps coming (or for
--hold-s without a terminal), stops at the next tick after, refuses values beyond the
calibration, and always ends in safe-off. Against the mock board, which keeps every command
it is given."""

from __future__ import annotations

import io
import math
import os
import threading
import time
from typing import ClassVar

import pytest
from hostile import one_error_line, run_cli

from firmware_io import board as boards
from firmware_io.mock import MockBoard
from firmware_io.samples import JOINTS, RawCommand, RawSample
from runbot_hw.cli import main
from runbot_hw.cli.jog import FIRST_KEY_S, KEY_GAP_S, DeadMan, TerminalKeys, check_value, jog
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.calibration import load_calibration
from runbot_hw.daemon.control_loop import RealTimePacer

MOCK = str(SHIPPED / "config" / "mock.yaml")
CALIBRATION = load_calibration(SHIPPED / "calibration" / "mock.yaml")


class TimedMock(MockBoard):
    """The mock, keeping when each command was written; the last one made is kept in
    ``made`` for the test to look at after the command closed it."""

    made: ClassVar[list[TimedMock]] = []

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.written: list[tuple[float, RawCommand]] = []
        TimedMock.made.append(self)

    @property
    def calibration_kind(self) -> str:
        return "mock"

    def _write(self, command: RawCommand) -> None:
        self.written.append((time.monotonic(), command))
        super()._write(command)


class NanMock(TimedMock):
    def _read(self) -> RawSample:
        sample = super()._read()
        if self._tick > 20:
            return RawSample(sample.t_ns, {**sample.analog, "lhip": math.nan}, seq=sample.seq)
        return sample


@pytest.fixture
def jog_board(monkeypatch):
    TimedMock.made = []
    monkeypatch.setitem(boards._registry, "jogmock", TimedMock)
    monkeypatch.setitem(boards._registry, "nanmock", NanMock)


def is_safe(command: RawCommand, zero_us: float) -> bool:
    return all(command.motor_v[j] == 0.0 for j in JOINTS) and command.ubc_pulse_us == zero_us


def test_the_dead_man_holds_while_keys_come_and_stops_after_a_gap_or_the_timeout():
    dead = DeadMan(hold_s=2.0)
    assert not dead.active(0.0)
    dead.feed(1.0)  # a first press: the keyboard's repeat delay follows
    assert dead.active(1.0 + FIRST_KEY_S - 0.01)
    for t in (1.5, 1.53, 1.56):  # repeats
        dead.feed(t)
        assert dead.active(t + KEY_GAP_S - 0.01)
    assert not dead.active(1.56 + KEY_GAP_S + 0.001)  # released: off at once
    dead.feed(3.0)
    for i in range(100):  # held for ever: the timeout ends it 2 s after the press
        t = 3.0 + i * 0.03
        dead.feed(t)
        assert dead.active(t) == (t - 3.0 < 2.0)
    dead.feed(6.0)
    assert not dead.active(6.0)  # still held since the timeout: stays off
    assert not dead.active(6.0 + KEY_GAP_S + 0.01)
    dead.feed(6.5)  # let go, pressed again: a new hold
    assert dead.active(6.5)


def test_without_a_terminal_the_output_is_held_for_hold_s_then_safe_off(jog_board, capsys):
    code = main(["jog", "--config", MOCK, "--board", "jogmock://", "--calibration", "mock",
                 "lhip", "0.5", "--hold-s", "0.4"])
    assert code == 0
    board = TimedMock.made[-1]
    held = [c for _t, c in board.written if c.motor_v["lhip"] == 0.5]
    assert 80 <= len(held) <= 100  # 0.4 s at 250 Hz, fewer when ticks were skipped
    for _t, c in board.written[:len(held)]:  # only lhip moves; the UBC stays at its zero
        assert c.motor_v["lhip"] == 0.5 and c.ubc_pulse_us == board.ubc_zero_pulse_us
        assert all(c.motor_v[j] == 0.0 for j in JOINTS if j != "lhip")
    assert len(board.written) == len(held) + 1  # the next write is the safe-off
    assert is_safe(board.written[-1][1], CALIBRATION.ubc_zero_pulse_us)
    assert not board.is_open
    out = capsys.readouterr().out
    readings = [line for line in out.splitlines() if line.startswith("lhip  pot")]
    angles = [float(line.split("V")[1].split("°")[0]) for line in readings]
    assert len(readings) >= 3 and angles == sorted(angles) and angles[-1] > angles[0] + 10
    assert f"held {len(held)} of" in out and "safe-off written" in out


def main_jog(capsys, *args: str) -> int:
    code, _err = run_cli(capsys, "jog", "--config", MOCK, "--board", "jogmock://",
                         "--calibration", "mock", *args)
    return code


def test_the_ubc_is_jogged_in_microseconds(jog_board, capsys):
    assert main_jog(capsys, "ubc", "1800", "--hold-s", "0.1") == 0
    written = [c for _t, c in TimedMock.made[-1].written]
    assert written[0].ubc_pulse_us == 1800 and all(v == 0.0 for v in written[0].motor_v.values())
    assert is_safe(written[-1], CALIBRATION.ubc_zero_pulse_us)


@pytest.mark.parametrize(("args", "message"), [
    (("lknee", "4.9"), "jog lknee 4.9 V: beyond the calibrated limit ±4.8 V of "
     "motors.lknee.limit_v in"),
    (("rhip", "-5"), "beyond the calibrated limit ±4.8 V"),
    (("ubc", "2500"), "jog ubc 2500: outside the calibrated UBC pulse widths 600–2400 µs"),
    (("ubc", "500"), "600–2400 µs"),
    (("lhip", "nan"), "expected a finite number"),
    (("hip", "1"), "invalid choice: 'hip'"),
])
def test_values_beyond_the_calibration_are_refused_before_the_board_opens(jog_board, capsys,
                                                                          args, message):
    code, err = run_cli(capsys, "jog", "--config", MOCK, "--board", "jogmock://",
                        "--calibration", "mock", *args, "--hold-s", "0.1")
    assert code == 2
    assert message in one_error_line(err)
    assert TimedMock.made == []  # no board was even made


def test_a_fault_while_jogging_is_safe_off_and_exit_1(jog_board, capsys):
    code, err = run_cli(capsys, "jog", "--config", MOCK, "--board", "nanmock://",
                        "--calibration", "mock", "lhip", "0.5", "--hold-s", "1")
    assert code == 1
    assert "fault, board put in safe-off: analog channel 'lhip' reads nan" in err
    board = TimedMock.made[-1]
    assert len(board.written) == 20 + 1  # 20 good reads and writes, then the safe-off
    assert is_safe(board.written[-1][1], CALIBRATION.ubc_zero_pulse_us)


def test_on_a_terminal_the_output_stops_within_a_tick_of_the_keys_stopping():
    """A pty as the terminal: two bursts of key repeats (30 ms apart) with a pause between,
    then q. Output is held during each burst and off within the release gap and a tick of
    its last key; safe-off at the end."""
    master, slave = os.openpty()
    board = TimedMock(ubc_zero_pulse_us=CALIBRATION.ubc_zero_pulse_us).open()
    hold = check_value("lhip", 0.5, CALIBRATION)
    bursts: list[list[float]] = []

    def keyboard() -> None:
        time.sleep(0.2)
        for n in (20, 10):
            bursts.append([])
            for _ in range(n):
                bursts[-1].append(time.monotonic())  # before: the jog cannot see it earlier
                os.write(master, b" ")
                time.sleep(0.03)
            time.sleep(0.6)
        os.write(master, b"q")

    out = io.StringIO()
    feeder = threading.Thread(target=keyboard)
    with TerminalKeys(slave) as keys:
        feeder.start()
        result = jog(board, "lhip", hold, CALIBRATION, 5.0, keys, out, RealTimePacer(250.0))
    feeder.join()
    os.close(master)
    os.close(slave)
    writes = board.written
    held = [t for t, c in writes if c.motor_v["lhip"] == 0.5]
    assert result.held_ticks == len(held) > 0
    period = 1 / 250
    for burst in bursts:
        during = [t for t in held if burst[0] <= t <= burst[-1] + KEY_GAP_S + period + 0.2]
        assert during and during[0] - burst[0] < 0.2  # it moved once the key came
        assert during[-1] - burst[-1] <= KEY_GAP_S + period + 0.2
    # nothing held between the bursts or after the second, bar the release gap
    first_end, second_start = bursts[0][-1], bursts[1][0]
    assert not [t for t in held if first_end + KEY_GAP_S + 0.2 < t < second_start]
    assert not [t for t in held if t > bursts[1][-1] + KEY_GAP_S + 0.2]
    assert is_safe(writes[-1][1], CALIBRATION.ubc_zero_pulse_us)
    assert "lhip  pot" in out.getvalue() and "\r" in out.getvalue()
