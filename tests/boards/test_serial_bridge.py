"""The serial bridge: framing properties, and the host driver against the device emulator
through a real pty."""

from __future__ import annotations

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_io import BoardProtocolError, open_board
from firmware_io.mock import MockBoard
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.serial_bridge import framing
from firmware_io.serial_bridge.driver import SerialBridgeBoard
from firmware_io.serial_bridge.emulator import PtyEmulator
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
from runbot_hw.daemon.safety import SafetyMonitor

frames = st.tuples(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=200))


@given(frames)
def test_any_payload_survives(frame):
    kind, seq, body = frame
    wire = framing.encode_frame(kind, seq, body)
    assert wire.count(0) == 1 and wire.endswith(b"\x00")
    assert framing.Decoder().feed(wire) == [(kind, seq, body)]


@given(st.lists(frames, min_size=1, max_size=8), st.integers(1, 7))
def test_byte_by_byte_feeding_gives_the_same_frames(items, chunk):
    wire = b"".join(framing.encode_frame(*f) for f in items)
    decoder = framing.Decoder()
    out = []
    for i in range(0, len(wire), chunk):
        out += decoder.feed(wire[i:i + chunk])
    assert out == items


@settings(max_examples=300)
@given(st.binary(max_size=600), frames)
def test_garbage_never_crashes_and_the_next_good_frame_comes_through(garbage, good):
    decoder = framing.Decoder()
    decoder.feed(garbage)
    out = decoder.feed(b"\x00" + framing.encode_frame(*good))
    assert out[-1] == good


@settings(max_examples=300)
@given(frames, st.data())
def test_bit_flips_and_truncation_are_counted_not_delivered(frame, data):
    wire = bytearray(framing.encode_frame(*frame))
    if data.draw(st.booleans()):
        pos = data.draw(st.integers(0, len(wire) - 2))
        wire[pos] ^= 1 << data.draw(st.integers(0, 7))
        if wire[pos] == 0:  # the flip made a delimiter: two fragments, both bad
            wire[pos] = 1
    else:
        cut = data.draw(st.integers(1, len(wire) - 2))
        wire = wire[:cut] + b"\x00"
    decoder = framing.Decoder()
    out = decoder.feed(bytes(wire))
    if out:  # CRC-16 misses some corruptions only if it also changed nothing
        assert out == [frame]
    else:
        assert decoder.bad_crc + decoder.bad_cobs >= 1
    assert decoder.feed(framing.encode_frame(*frame)) == [frame]


def test_crc_check_value():
    assert framing.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE


def bridge(source=None, **emulator):
    emu = PtyEmulator(source or MockBoard(lockstep=True), **emulator).start()
    return SerialBridgeBoard(port=emu.port, emulator=emu, watchdog_ms=50, rate_hz=250.0)


def test_handshake_and_streaming_through_a_pty():
    with bridge(realtime=False) as board:
        assert board.info["version"] == 1 and board.info["analog"] == 7
        seqs = []
        for _ in range(300):
            sample = board.read()
            seqs.append(sample.seq)
            board.write(RawCommand(dict.fromkeys(JOINTS, 0.5), 1500.0))
        assert seqs == list(range(1, 301))
        assert board.lost == 0 and board.decoder.bad_crc == 0
        assert board.emulator.io.motors == (0.5, 0.5, 0.5, 0.5)


def wait_for(condition, timeout=2.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.002)
    return condition()


def test_device_watchdog_zeroes_the_motors_when_the_host_goes_quiet():
    with bridge(realtime=True) as board:
        board.read()
        board.write(RawCommand(dict.fromkeys(JOINTS, 1.0), 1500.0))
        io = board.emulator.io
        assert wait_for(lambda: io.motors == (1.0, 1.0, 1.0, 1.0))
        driven = time.monotonic()
        assert wait_for(lambda: io.motors == (0.0, 0.0, 0.0, 0.0))  # watchdog 50 ms
        assert time.monotonic() - driven >= 0.04  # not before the watchdog time
        assert board.emulator.device.watchdog_trips == 1


def test_an_unplug_reads_the_same_from_either_side():
    """Whether the reader thread or a write notices first, the error says the device is
    gone, in one line."""
    from firmware_io import BoardDisconnectedError

    board = bridge(realtime=False).open()
    board.read()
    board.emulator.unplug()
    with pytest.raises(BoardDisconnectedError, match="device gone") as error:
        for _ in range(100):
            board.write(RawCommand(dict.fromkeys(JOINTS, 0.0), 1500.0))
            time.sleep(0.01)
    assert "\n" not in str(error.value)
    board.close()


def test_version_mismatch_is_refused_clearly():
    board = bridge(version=2)
    with pytest.raises(BoardProtocolError, match="version 1 not supported; this board speaks 2"):
        board.open()
    board.close()


def test_unplugged_mid_run_latches_safe_off():
    pipeline = build_pipeline(load_config(SHIPPED / "config" / "mock.yaml"))
    board = bridge(realtime=False).open()
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=400, latch=True,
                       safety=SafetyMonitor(pipeline.calibration, 250.0))
    emulator = board.emulator

    def unplug_at_100(tick, _record):
        if tick == 100:
            emulator.unplug()

    loop.on_tick = unplug_at_100
    result = loop.run()
    assert result.fault is not None and "device gone" in result.fault
    assert loop.status()["state"] == "latched"
    # ticks 0..100 wrote commands (the 101st may still sit in the pty when it is closed);
    # nothing was driven after the unplug
    assert emulator.device.commands in (100, 101)
    board.close()


def test_the_simulated_robot_walks_through_the_tty():
    config = load_config()
    pipeline = build_pipeline(config)
    board = open_board("serial://emulate?source=sim&track=level&seed=1", rate_hz=250.0)
    assert board.calibration_kind == "sim"
    board.open()
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=750)
    result = loop.run()
    sim = board.emulator.io.source
    assert result.fault is None and not sim.fallen
    assert sim.outcome().distance_m > 0.8  # 3 s at ~0.39 m/s
    board.close()


def test_pyserial_urls_reach_the_driver(tmp_path):
    """spy:// wraps the real port and hexdumps the traffic; the driver does not notice."""
    emulator = PtyEmulator(MockBoard(lockstep=True), realtime=False).start()
    dump = tmp_path / "spy.txt"
    board = SerialBridgeBoard(port=f"spy://{emulator.port}?file={dump}", emulator=emulator,
                              rate_hz=250.0)
    with board:
        board.read()
        board.write(RawCommand(dict.fromkeys(JOINTS, 0.25), 1500.0))
        board.read()
    text = dump.read_text()
    assert "TX" in text and "RX" in text
    assert emulator.device.commands == 1


def test_lost_and_out_of_order_samples_are_counted():
    from firmware_io.serial_bridge import protocol

    board = SerialBridgeBoard(port="loop://")
    for counter in (1, 2, 5, 4, 5, 6):  # 3 and 4 lost, then a late 4 and a repeated 5
        board._dispatch(protocol.SAMPLE, protocol.pack_sample(counter * 4000, counter,
                                                              [0.1] * 7))
    assert board.lost == 2 and board.out_of_order == 2
    assert board._sample.seq == 6
