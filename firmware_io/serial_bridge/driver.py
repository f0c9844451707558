"""``serial://``: the host side of the bridge protocol over pyserial.

    serial:///dev/ttyACM0?baud=115200&watchdog_ms=100
    serial://loop://          (any pyserial URL after the scheme: loop://, spy://, socket://)
    serial://emulate?source=sim&track=1&seed=3   (a device emulator on a pty, for tests/demos)

The device streams samples on its own clock at the control rate, so the board is ``clocked``:
``read()`` blocks until the next sample. A reader thread decodes frames, keeps the newest
sample and counts bad CRC, lost and out-of-order frames. A frame of the wrong size for its
kind makes the next call fail with ``BoardProtocolError``; frames nobody asked for are kept
only up to :data:`MAX_PENDING` (and counted). ``close()`` ends and joins the reader thread.

A device path is locked while open: a lock file naming this process (firmware_io.locks) and
``flock`` on the device itself, so a second process gets ``BoardBusyError`` ("in use by pid
N"). Safe-off sends SAFE_OFF with the calibration's UBC zero pulse; the device goes there and
keeps it as its zero for its own watchdog (one SAFE_OFF goes out on open, after HELLO). Its
acknowledgement says which pulse it used (``describe()["safe_off_ubc_us"]``): a device whose
firmware predates the pulse acknowledges without one, and uses its own zero.
"""

from __future__ import annotations

import binascii
import os
import struct
import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

import serial

from firmware_io.board import Board, check_options, flag, open_source, option
from firmware_io.errors import (
    BoardBusyError,
    BoardConfigError,
    BoardDisconnectedError,
    BoardProtocolError,
    BoardTimeoutError,
)
from firmware_io.locks import BoardLock
from firmware_io.samples import RawCommand, RawSample
from firmware_io.serial_bridge import framing, protocol

MAX_PENDING = 16
"""Replies kept for a caller to collect; older ones are dropped (counted as unsolicited)."""
SAMPLE_SIZE = struct.calcsize(protocol.SAMPLE_FMT)
HELLO_REPLY_SIZE = struct.calcsize(protocol.HELLO_REPLY_FMT)


def _crc(data: bytes) -> int:
    """CRC-16/CCITT-FALSE from the standard library, identical to framing.crc16."""
    return binascii.crc_hqx(data, 0xFFFF)


class SerialBridgeBoard(Board):
    scheme = "serial"
    clocked = True

    def __init__(self, *, port: str = "", baud: int = 115200, watchdog_ms: int = 100,
                 timeout_s: float = 0.5, protocol_version: int = protocol.VERSION,
                 emulator: Any = None, emulate: Board | None = None,
                 emulate_realtime: bool = False, **base: Any) -> None:
        super().__init__(**base)
        if not port and emulator is None and emulate is None:
            raise BoardConfigError("serial:// needs a port")
        self.port_name = port
        self.baud = baud
        self.watchdog_ms = watchdog_ms
        self.timeout_s = timeout_s
        self.protocol_version = protocol_version
        self.emulator = emulator
        self.emulate = emulate
        """The board a device emulator relays, started on open (serial://emulate)."""
        self.emulate_realtime = emulate_realtime
        self.simulated_time = (emulator is not None and not emulator.realtime) or \
            (emulate is not None and not emulate_realtime)
        """A lockstep device emulator's clock advances one period per command."""
        self.decoder = framing.Decoder(crc=_crc)
        self.unsolicited = 0
        self.malformed = 0
        self.lost = 0
        self.out_of_order = 0
        self.info: dict[str, Any] = {}
        self._seq = 0
        self._port: serial.SerialBase | None = None
        self._cond = threading.Condition()
        self._sample: RawSample | None = None
        self._fresh = False
        self._replies: deque[tuple[int, bytes]] = deque()
        self._error: str | None = None
        self._bad_frame: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_counter: int | None = None
        self._last_t_us = 0
        self._t_wraps = 0
        """The device's time is a u32 of µs (71.6 min): unwrapped, sample times never go back."""
        self._lock: BoardLock | None = None
        self.safe_off_ubc_us: int | None = None
        """The UBC pulse the device acknowledged its last safe-off with (None: not yet)."""

    @classmethod
    def from_url(cls, location: str, options: Mapping[str, str],
                 overrides: Mapping[str, Any]) -> Board:
        kwargs: dict[str, Any] = {
            "baud": option(options, "baud", int, 115200, 50, 20_000_000),
            "watchdog_ms": option(options, "watchdog_ms", int, 100, 1, 65535),
        }
        if location == "emulate":  # the other options are the source board's
            kwargs["emulate"] = open_source(options.get("source", "sim"), options,
                                            {"source", "baud", "watchdog_ms", "realtime"},
                                            float(overrides.get("rate_hz", 250.0)))
            kwargs["emulate_realtime"] = option(options, "realtime", flag, False)
        elif location:
            check_options("serial", "", options, {"baud", "watchdog_ms"})
            kwargs["port"] = location
        else:
            raise BoardConfigError("serial:// needs a device, e.g. serial:///dev/ttyACM0, "
                                   "serial://loop:// or serial://emulate?source=sim")
        kwargs.update(overrides)
        return cls(**kwargs)

    # -- transport ------------------------------------------------------------------------

    def _send(self, kind: int, body: bytes = b"") -> None:
        assert self._port is not None
        self._seq = (self._seq + 1) & 0xFF
        try:
            self._port.write(framing.encode_frame(kind, self._seq, body, _crc))
        except (serial.SerialException, OSError) as exc:
            # the same words as the reader thread's, whichever notices the unplug first
            raise BoardDisconnectedError(f"{self.port_name}: device gone ({exc})") from None

    def _reader(self) -> None:
        port = self._port
        assert port is not None
        try:
            while not self._stop.is_set():
                data = port.read(port.in_waiting or 1)
                if not data:
                    continue
                for kind, _seq, body in self.decoder.feed(data):
                    self._dispatch(kind, body)
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            with self._cond:
                self._error = f"{self.port_name}: device gone ({exc})"
                self._cond.notify_all()

    def _dispatch(self, kind: int, body: bytes) -> None:
        if kind == protocol.SAMPLE and len(body) != SAMPLE_SIZE:
            with self._cond:
                self.malformed += 1
                self._bad_frame = (f"{self.port_name}: malformed SAMPLE frame ({len(body)} "
                                   f"bytes, expected {SAMPLE_SIZE})")
                self._cond.notify_all()
            return
        if kind == protocol.SAMPLE:
            values = struct.unpack(protocol.SAMPLE_FMT, body)
            t_us, counter = self._unwrap(values[0]), values[1]
            if self._last_counter is not None:
                gap = (counter - self._last_counter) & 0xFFFFFFFF
                if gap == 0 or gap > 0x7FFFFFFF:
                    self.out_of_order += 1
                    return
                self.lost += gap - 1
            self._last_counter = counter
            analog = {name: mv / 1000.0 for name, mv in zip(protocol.ANALOG_ORDER, values[2:9])}
            sample = RawSample(t_ns=t_us * 1000, analog=analog, digital=values[9], seq=counter)
            with self._cond:
                self._sample, self._fresh = sample, True
                self._cond.notify_all()
        elif kind == protocol.SAFE_OFF_ACK:  # never awaited: safe-off cannot wait
            self.safe_off_ubc_us = struct.unpack(protocol.PULSE_FMT, body)[0] \
                if len(body) == struct.calcsize(protocol.PULSE_FMT) else self.info.get(
                    "ubc_zero_us")
        else:
            with self._cond:
                if len(self._replies) >= MAX_PENDING:
                    self._replies.popleft()
                    self.unsolicited += 1
                self._replies.append((kind, bytes(body)))
                self._cond.notify_all()

    def _unwrap(self, t_us: int) -> int:
        if t_us < self._last_t_us - 0x8000_0000:
            self._t_wraps += 1
        self._last_t_us = t_us
        return t_us + (self._t_wraps << 32)

    def _await_reply(self, kinds: tuple[int, ...], what: str) -> tuple[int, bytes]:
        deadline = time.monotonic() + 2.0
        with self._cond:
            while True:
                for i, (kind, body) in enumerate(self._replies):
                    if kind in kinds or kind == protocol.ERROR:
                        del self._replies[i]
                        return kind, body
                left = deadline - time.monotonic()
                if self._error or left <= 0:
                    raise BoardTimeoutError(f"{self.port_name}: no {what} from the device"
                                            + (f" ({self._error})" if self._error else ""))
                self._cond.wait(left)

    # -- Board ----------------------------------------------------------------------------

    def _open(self) -> None:
        if self.emulate is not None and self.emulator is None:
            from firmware_io.serial_bridge.emulator import PtyEmulator

            self.emulator = PtyEmulator(self.emulate, realtime=self.emulate_realtime).start()
            self.port_name = self.emulator.port
        self._open_port()
        self._stop.clear()
        self._last_counter, self._last_t_us, self._t_wraps = None, 0, 0
        self._error = self._bad_frame = None
        self._replies.clear()
        self._thread = threading.Thread(target=self._reader, name="serial-bridge", daemon=True)
        self._thread.start()
        period_us = round(1e6 / self.rate_hz)
        self._send(protocol.HELLO, protocol.pack_hello(self.watchdog_ms, period_us,
                                                        self.protocol_version))
        kind, body = self._await_reply((protocol.HELLO_REPLY,), "HELLO reply")
        if kind == protocol.ERROR:
            raise BoardProtocolError(
                f"{self.port_name}: the device refused the handshake: "
                f"{body[1:].decode(errors='replace')}"
            )
        if len(body) != HELLO_REPLY_SIZE:
            raise BoardProtocolError(f"{self.port_name}: malformed HELLO reply ({len(body)} "
                                     f"bytes, expected {HELLO_REPLY_SIZE})")
        version, board_id, n_analog, n_digital, min_mv, max_mv, zero_us = struct.unpack(
            protocol.HELLO_REPLY_FMT, body)
        if version != self.protocol_version:
            raise BoardProtocolError(f"{self.port_name}: the device speaks protocol version "
                                     f"{version}, not {self.protocol_version}")
        self.info = {"version": version, "board_id": board_id.rstrip(b"\0").decode(),
                     "analog": n_analog, "digital": n_digital, "range_mv": [min_mv, max_mv],
                     "ubc_zero_us": zero_us}
        self._send_safe_off()  # from a known state; the device learns the calibration's zero

    def _open_port(self) -> None:
        """The port, and for a device path its lock and ``flock``: another process that
        drives it is named, not fought."""
        device = self.emulator is None and "://" not in self.port_name
        if device:
            self._lock = BoardLock(os.path.realpath(self.port_name),
                                   f"serial://{self.port_name}")
            self._lock.acquire()
        try:
            self._port = serial.serial_for_url(self.port_name, baudrate=self.baud, timeout=0.05,
                                               **({"exclusive": True} if device else {}))
        except (serial.SerialException, OSError, ValueError) as exc:
            if "exclusively lock" in str(exc):
                raise BoardBusyError(f"board serial://{self.port_name} is in use by another "
                                     "process (the device is locked; another user's?)") from None
            raise BoardConfigError(f"{self.port_name}: cannot open: {exc}") from None

    def _close(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(2.0)  # its reads time out every 50 ms
        if self._port is not None:
            port, self._port = self._port, None
            port.close()
        if self.emulator is not None:
            self.emulator.close()
            self.emulator = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _read(self) -> RawSample:
        with self._cond:
            deadline = time.monotonic() + self.timeout_s
            extended = False
            while not self._fresh:
                if self._error:
                    raise BoardDisconnectedError(self._error)
                if self._bad_frame:
                    bad, self._bad_frame = self._bad_frame, None
                    raise BoardProtocolError(bad)
                left = deadline - time.monotonic()
                if left <= 0 and not extended and self._bytes_waiting():
                    # the device did send: this process was stopped, not the device (the loop
                    # reports the stall); wait once more for the reader to catch up
                    extended, deadline = True, time.monotonic() + self.timeout_s
                    continue
                if left <= 0:
                    raise BoardTimeoutError(
                        f"{self.port_name}: no sample for {self.timeout_s:g} s")
                self._cond.wait(left)
            self._fresh = False
            assert self._sample is not None
            return self._sample

    def _bytes_waiting(self) -> bool:
        try:
            return self._port is not None and self._port.in_waiting > 0
        except (serial.SerialException, OSError):
            return False

    def _write(self, command: RawCommand) -> None:
        if self._error:
            raise BoardDisconnectedError(self._error)
        motors = [command.motor_v.get(name, 0.0) for name in protocol.MOTOR_ORDER]
        self._send(protocol.COMMAND, protocol.pack_command(motors, command.ubc_pulse_us,
                                                            command.digital))

    def safe_off(self) -> None:
        self._require_open("safe_off")
        self._send_safe_off()

    def _send_safe_off(self) -> None:
        """SAFE_OFF with the calibration's zero pulse (not awaited: the control thread does
        not wait on the device)."""
        self._send(protocol.SAFE_OFF, struct.pack(protocol.PULSE_FMT,
                                                  round(self.ubc_zero_pulse_us)))

    @property
    def calibration_kind(self) -> str:
        if self.emulator is not None:
            return self.emulator.io.source.calibration_kind
        return self.emulate.calibration_kind if self.emulate is not None else self.scheme

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "port": self.port_name, **self.info,
                "bad_crc": self.decoder.bad_crc, "bad_cobs": self.decoder.bad_cobs,
                "lost": self.lost, "out_of_order": self.out_of_order,
                "malformed": self.malformed, "unsolicited": self.unsolicited,
                "safe_off_ubc_us": self.safe_off_ubc_us}
