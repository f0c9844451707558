import math

import pytest

from firmware_io import (
    Board,
    BoardConfigError,
    BoardDisconnectedError,
    BoardError,
    BoardStateError,
    BoardTimeoutError,
    RawCommand,
    RawSample,
    known_schemes,
    open_board,
    register_board,
)
from firmware_io.mock import MockBoard


def test_error_classes_are_also_builtins():
    assert issubclass(BoardTimeoutError, TimeoutError)
    assert issubclass(BoardDisconnectedError, ConnectionError)
    assert issubclass(BoardConfigError, ValueError)
    assert issubclass(BoardError, OSError)


def test_unknown_scheme_lists_known_ones():
    with pytest.raises(BoardConfigError) as err:
        open_board("nosuch://x")
    assert "nosuch" in str(err.value) and "mock" in str(err.value)


def test_url_without_scheme_is_refused():
    with pytest.raises(BoardConfigError, match="no scheme"):
        open_board("just-a-path")


def test_mock_url_options_and_overrides():
    board = open_board("mock://?seed=7&noise=0.01&lockstep=1", noise_v=0.0)
    assert isinstance(board, MockBoard)
    assert board.seed == 7 and board.noise_v == 0.0 and board.clocked


def test_bad_mock_option_names_key_and_value():
    with pytest.raises(BoardConfigError, match=r"seed='x'"):
        open_board("mock://?seed=x")
    with pytest.raises(BoardConfigError, match="colour"):
        open_board("mock://?colour=red")
    with pytest.raises(BoardConfigError, match="unknown mock fault"):
        open_board("mock://?fault=melt@3")


class _EchoBoard(Board):
    scheme = "echo"

    def _open(self): self.last = None
    def _close(self): pass
    def _read(self): return RawSample(0, {})
    def _write(self, command): self.last = command


def test_registered_board_is_found_and_listed():
    register_board("echo", _EchoBoard)
    assert "echo" in known_schemes()
    with open_board("echo://") as board:
        board.safe_off()
        assert board.last.motor_v == {"lhip": 0.0, "lknee": 0.0, "rhip": 0.0, "rknee": 0.0}
        assert board.last.ubc_pulse_us == board.ubc_zero_pulse_us
    assert not board.is_open
    board.close()  # idempotent


def test_entry_point_boards_are_registered(monkeypatch):
    import firmware_io.board as board_module

    class EP:
        name = "thirdparty"
        value = f"{__name__}:_EchoBoard"

    monkeypatch.setattr(board_module, "_entry_points_loaded", False)
    monkeypatch.setattr(board_module, "entry_points", lambda group: [EP()])
    monkeypatch.setattr(board_module, "_registry", {})
    assert "thirdparty" in known_schemes()
    assert board_module.board_class("thirdparty") is _EchoBoard


def test_closed_board_refuses_io():
    board = MockBoard()
    with pytest.raises(BoardStateError):
        board.read()


def _ticks(board, n):
    out = []
    for _ in range(n):
        out.append(board.read())
        board.write(RawCommand({}, 1500.0))
    return out


def test_mock_faults():
    board = open_board("mock://?lockstep=1&fault=nan:accel@3,stuck:lhip@2,timeout@5").open()
    samples = []
    for _ in range(5):
        samples.append(board.read())
        board.write(RawCommand({"lhip": 2.0}, 1500.0))
    assert math.isnan(samples[3].analog["accel"]) and not math.isnan(samples[2].analog["accel"])
    assert samples[2].analog["lhip"] == samples[4].analog["lhip"] != samples[1].analog["lhip"]
    with pytest.raises(BoardTimeoutError):
        board.read()
    board.read()  # a timeout is one read only


def test_mock_disconnect_and_stale():
    board = open_board("mock://?lockstep=1&fault=disconnect@2").open()
    _ticks(board, 2)
    with pytest.raises(BoardDisconnectedError):
        board.read()
    board = open_board("mock://?lockstep=1&fault=stale@2").open()
    s = _ticks(board, 4)
    assert s[1].seq == 1 and s[2] is s[1] and s[3] is s[1]


def test_mock_scripted_signal_and_recorded_commands():
    board = MockBoard(lockstep=True, signals={"accel": lambda t: 2 * t, "lfoot": [1.0, 2.0]})
    board.open()
    s = _ticks(board, 3)
    assert [x.analog["accel"] for x in s] == [0.0, 2 * 0.004, 2 * 0.008]
    assert [x.analog["lfoot"] for x in s] == [1.0, 2.0, 2.0]
    assert len(board.commands) == 3
    with pytest.raises(BoardConfigError, match="unknown channels"):
        MockBoard(signals={"nose": [0.0]})
