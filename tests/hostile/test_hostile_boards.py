"""Hostile suite, boards and the control loop: nothing non-finite reaches a device, any
exception on a tick is a fault with safe-off, a failed open gives back what it took, the
serial host refuses malformed frames, faults that only a running robot shows (stuck sensors,
a board that disconnects)."""

from __future__ import annotations

import binascii
import math
import os
import struct
import threading
import time
from typing import ClassVar

import pytest
from hostile import one_error_line, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_io.board import Board, open_board, register_board
from firmware_io.errors import BoardCommandError, BoardProtocolError
from firmware_io.mock import MockBoard
from firmware_io.samples import JOINTS, RawCommand, zero_command
from firmware_io.serial_bridge import framing, protocol
from firmware_io.serial_bridge.driver import MAX_PENDING, SerialBridgeBoard
from firmware_io.serial_bridge.emulator import PtyEmulator
from firmware_io.usbdux.driver import UsbDuxBoard
from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.stages.internal_model import IMWeights
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
from runbot_hw.daemon.safety import SafetyMonitor
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import EVENT_TOPIC

MOCK_CONFIG = SHIPPED / "config" / "mock.yaml"
MOCK = str(MOCK_CONFIG)
NAN, INF = math.nan, math.inf
BAD_COMMANDS = [
    RawCommand({**dict.fromkeys(JOINTS, 0.0), "lknee": NAN}, 1500.0),
    RawCommand({**dict.fromkeys(JOINTS, 0.0), "rhip": INF}, 1500.0),
    RawCommand({**dict.fromkeys(JOINTS, 0.0), "lhip": -1e6}, 1500.0),
    RawCommand(dict.fromkeys(JOINTS, 0.0), NAN),
    RawCommand(dict.fromkeys(JOINTS, 0.0), -INF),
    RawCommand(dict.fromkeys(JOINTS, 0.0), 10_000.0),
]


def emulated_usbdux(**emulated) -> tuple[UsbDuxBoard, EmulatedUsbDux, dict]:
    written: dict = {}
    dev = EmulatedUsbDux(on_da=lambda ch, v: written.__setitem__(ch, v), **emulated)
    board = UsbDuxBoard(backend=UsbDuxBackend(dev), firmware=bytes(1770),
                        source=MockBoard(lockstep=True), threaded=False)
    return board, dev, written


def boards():
    """(name, open board, what the device last received)."""
    mock = MockBoard(lockstep=True).open()
    yield "mock", mock, lambda: list(mock.commands)
    emu = PtyEmulator(MockBoard(lockstep=True), realtime=False).start()
    serial = SerialBridgeBoard(port=emu.port, emulator=emu, rate_hz=250.0).open()
    yield "serial", serial, lambda: (emu.device.commands, emu.io.motors)
    usbdux, dev, written = emulated_usbdux()
    usbdux.open()
    yield "usbdux", usbdux, lambda: (len(dev.commands), dict(written))
    sim = open_board("sim://?track=level").open()
    yield "sim", sim, lambda: (sim.data.ctrl.copy().tolist(), sim._tick)


def test_no_board_lets_a_non_finite_or_absurd_command_through():
    for name, board, device in boards():
        try:
            board.read()
            board.write(RawCommand(dict.fromkeys(JOINTS, 0.25), 1500.0))
            time.sleep(0.01)
            before = device()
            for command in BAD_COMMANDS:
                with pytest.raises(BoardCommandError, match="refused to write"):
                    board.write(command)
            time.sleep(0.01)
            assert device() == before, name  # nothing reached the device
            board.safe_off()  # and the board is still fine
        finally:
            board.close()


def nan_im(pipeline) -> IMWeights:
    """IM weights with a NaN, as a bug upstream of the file checks would make them."""
    im = pipeline.im
    return IMWeights(im.name, im.inputs, ((NAN,) * len(im.hidden[0]), *im.hidden[1:]),
                     im.output, im.steepness_hidden, im.steepness_output, im.angle_range_deg)


@pytest.mark.parametrize("with_safety", [True, False])
def test_a_non_finite_output_latches_and_is_never_written(with_safety):
    from dataclasses import replace

    pipeline = build_pipeline(load_config(MOCK_CONFIG))
    pipeline = replace(pipeline, im=nan_im(pipeline))
    board = MockBoard(lockstep=True).open()
    safety = SafetyMonitor(pipeline.calibration, 250.0) if with_safety else None
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=50, safety=safety)
    result = loop.run()
    assert result.fault is not None and "refused output" in result.fault
    assert "UBC pulse width nan" in result.fault
    assert all(math.isfinite(c.ubc_pulse_us) for c in board.commands)
    assert board.commands[-1] == zero_command(board.ubc_zero_pulse_us)  # safe-off


def test_motor_beyond_its_calibrated_limit_is_refused_by_the_monitor():
    pipeline = build_pipeline(load_config(MOCK_CONFIG))
    monitor = SafetyMonitor(pipeline.calibration, 250.0)
    limit = pipeline.calibration.motors[0].limit_v
    assert monitor.check_command(RawCommand(dict.fromkeys(JOINTS, limit), 1500.0)) is None
    cause = monitor.check_command(RawCommand(dict.fromkeys(JOINTS, limit * 1.01), 1500.0))
    assert cause and "beyond its calibrated limit" in cause
    cause = monitor.check_command(RawCommand(dict.fromkeys(JOINTS, 0.0), 500.0))
    assert cause and "outside the calibrated" in cause


class CrashingBoard(MockBoard):
    """A driver bug: an exception no board should raise, on tick 60."""

    def _read(self):
        if self._tick == 60:
            raise ZeroDivisionError("a driver bug")
        return super()._read()


class ThreadRecordingBoard(MockBoard):
    """Records which thread wrote each command, safe-off included."""

    writers: ClassVar[list[str]] = []

    def _write(self, command):
        type(self).writers.append(threading.current_thread().name)
        super()._write(command)


register_board("crashmock", CrashingBoard)
register_board("threadmock", ThreadRecordingBoard)


def test_any_exception_in_the_control_thread_is_a_fault_with_safe_off(tmp_path, capsys):
    code, err = run_cli(capsys, "run", "--config", MOCK, "--board", "crashmock://",
                        "--duration", "1", "--no-socket", "--exit-on-fault",
                        "--log-dir", str(tmp_path))
    assert code == 1 and "ZeroDivisionError: a driver bug" in one_error_line(err)
    (path,) = tmp_path.glob("run-*.mcap")
    log = read_log(path)
    assert log.complete
    events = log.topic(EVENT_TOPIC)
    fault = next(e for e in events if e["kind"] == "fault")
    assert fault["tick"] == 60 and "internal error" in fault["message"]
    kinds = [e["kind"] for e in events]
    assert kinds.index("safe_off") > kinds.index("fault") and kinds[-1] == "stop"
    # latched (the default): the daemon keeps ticking in safe-off until the duration ends
    code, err = run_cli(capsys, "run", "--config", MOCK, "--board", "crashmock://",
                        "--duration", "1", "--no-socket", "--log-dir", str(tmp_path))
    assert code == 1 and "latched" not in err


def test_every_write_including_the_final_safe_off_is_on_the_control_thread(tmp_path, capsys):
    ThreadRecordingBoard.writers.clear()
    code, _ = run_cli(capsys, "run", "--config", MOCK, "--board", "threadmock://",
                      "--duration", "0.5", "--no-socket", "--log-dir", str(tmp_path))
    assert code == 0
    assert len(ThreadRecordingBoard.writers) == 126  # 125 ticks and the final safe-off
    assert set(ThreadRecordingBoard.writers) == {"runbot-control"}


def test_the_simulator_failing_mid_run_is_a_fault_not_a_traceback(tmp_path, capsys):
    from firmware_io.sim.board import SimBoard

    class BrokenSim(SimBoard):
        def _read(self):
            if self._tick == 30:
                raise FloatingPointError("mj_step diverged")
            return super()._read()

    register_board("brokensim", BrokenSim)
    code, err = run_cli(capsys, "run", "--board", "brokensim://?track=level", "--duration",
                        "1", "--no-socket", "--exit-on-fault", "--log-dir", str(tmp_path))
    assert code == 1 and "FloatingPointError: mj_step diverged" in err


@pytest.mark.parametrize(("fault", "cause"), [
    ("stuck:lhip@100", "stuck sensor: the pot 'lhip'"),
    ("stuck:rknee@10", "stuck sensor: the pot 'rknee'"),
    ("stuck:accel@50", "stuck sensor: the accelerometer"),
])
def test_a_stuck_sensor_latches_within_its_documented_time(fault, cause):
    pipeline = build_pipeline(load_config(MOCK_CONFIG))
    board = open_board(f"mock://?lockstep=1&fault={fault}").open()
    safety = SafetyMonitor(pipeline.calibration, 250.0)
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=2000, safety=safety)
    result = loop.run()
    assert result.fault is not None and cause in result.fault
    at = int(fault.rsplit("@", 1)[1])
    # a second of driven ticks without movement (counted from when the value stopped
    # moving, which may be a tick or two before the fault), and not much more
    assert result.ticks >= safety.stuck_ticks
    assert at < result.ticks <= at + 2 * safety.stuck_ticks


def test_a_healthy_mock_walk_never_trips_the_stuck_detector():
    pipeline = build_pipeline(load_config(MOCK_CONFIG))
    board = MockBoard(lockstep=True, noise_v=0.002).open()
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=5000,
                       safety=SafetyMonitor(pipeline.calibration, 250.0))
    assert loop.run().fault is None


def test_several_mock_faults_in_one_url_all_take_effect():
    board = open_board("mock://?lockstep=1&fault=stuck:lhip@5,nan:accel@10,timeout@15,"
                       "disconnect@20").open()
    samples = []
    errors = []
    for _ in range(25):
        try:
            samples.append(board.read())
        except OSError as exc:
            errors.append(type(exc).__name__)
    lhip = {s.analog["lhip"] for s in samples[5:]}
    assert len(lhip) == 1  # stuck from 5
    assert all(math.isnan(s.analog["accel"]) for s in samples[10:])
    assert not any(math.isnan(s.analog["accel"]) for s in samples[:10])
    assert errors[0] == "BoardTimeoutError" and set(errors[1:]) == {"BoardDisconnectedError"}
    with pytest.raises(OSError, match="disconnected"):
        board.write(zero_command(1500.0))  # writes fail too, safe-off included
    with pytest.raises(OSError, match="disconnected"):
        board.safe_off()


# -- opening and closing -------------------------------------------------------------------

def test_a_failed_usbdux_open_gives_the_device_back():
    board, dev, _ = emulated_usbdux(echo=False, kernel_driver=True)
    with pytest.raises(BoardProtocolError, match="no reply echoing"):
        board.open()
    assert not board.is_open and board.dev is None
    assert not dev.claimed and dev.kernel_driver  # released, handed back to the kernel
    board.close()  # nothing left to do, and no error


def test_a_failed_serial_open_closes_port_thread_and_emulator():
    before = {t.name for t in threading.enumerate()}
    source = MockBoard(lockstep=True)
    emu = PtyEmulator(source, version=2, realtime=False).start()
    board = SerialBridgeBoard(port=emu.port, emulator=emu, rate_hz=250.0)
    with pytest.raises(BoardProtocolError):
        board.open()
    assert board._port is None and board.emulator is None and not source.is_open
    time.sleep(0.1)
    assert "serial-bridge" not in {t.name for t in threading.enumerate()} - before


def test_serial_close_joins_its_reader():
    board = open_board("serial://emulate?source=mock&lockstep=1", rate_hz=250.0).open()
    board.read()
    thread = board._thread
    board.close()
    assert thread is not None and not thread.is_alive()


class FakeDevice:
    """The device end of a pty, speaking frames by hand: a HELLO reply, then whatever a
    test wants to send."""

    def __init__(self, hello: bytes | None = None) -> None:
        self.master, slave = os.openpty()
        self.port = os.ttyname(slave)
        self.slave = slave
        self.hello = hello if hello is not None else struct.pack(
            protocol.HELLO_REPLY_FMT, 1, b"fake", 7, 8, -4096, 4096, 1500)

    def answer_hello(self) -> None:
        data = b""
        while b"\x00" not in data:
            data += os.read(self.master, 256)
        self.send(protocol.HELLO_REPLY, self.hello)

    def send(self, kind: int, body: bytes, seq: int = 0) -> None:
        os.write(self.master, framing.encode_frame(kind, seq, body))

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


def open_fake(device: FakeDevice) -> SerialBridgeBoard:
    board = SerialBridgeBoard(port=device.port, rate_hz=250.0)
    answer = threading.Thread(target=device.answer_hello)
    answer.start()
    try:
        board.open()
    finally:
        answer.join()
    return board


def test_serial_refuses_a_malformed_hello_reply():
    device = FakeDevice(hello=b"\x01\x02")
    with pytest.raises(BoardProtocolError, match="malformed HELLO reply"):
        open_fake(device)
    device.close()


def test_serial_refuses_a_malformed_sample_and_bounds_unsolicited_frames():
    device = FakeDevice()
    board = open_fake(device)
    try:
        device.send(protocol.SAMPLE, b"\x00" * 5)
        with pytest.raises(BoardProtocolError, match="malformed SAMPLE frame"):
            board.read()
        for i in range(200):
            device.send(0x7E, bytes([i % 256]) * 3)
        device.send(protocol.SAMPLE, protocol.pack_sample(1000, 1, [0.5] * 7))
        sample = board.read()
        assert sample.analog["lhip"] == pytest.approx(0.5)
        assert len(board._replies) <= MAX_PENDING
        assert board.unsolicited == 200 - MAX_PENDING
    finally:
        board.close()
        device.close()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_the_host_crc_is_the_device_crc(data):
    assert binascii.crc_hqx(data, 0xFFFF) == framing.crc16(data)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_the_frame_decoder_survives_any_bytes(data):
    decoder = framing.Decoder()
    for kind, seq, body in decoder.feed(data):
        assert 0 <= kind <= 255 and 0 <= seq <= 255 and isinstance(body, bytes)
    assert len(decoder.buffer) <= framing.MAX_FRAME + 2


def test_board_base_class_calls_close_after_a_failed_open():
    closed = []

    class Half(Board):
        scheme = "half"

        def _open(self):
            raise OSError("half way")

        def _close(self):
            closed.append(True)

        def _read(self):
            raise AssertionError

        def _write(self, command):
            raise AssertionError

    board = Half()
    with pytest.raises(OSError, match="half way"):
        board.open()
    assert closed == [True] and not board.is_open
