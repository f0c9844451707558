"""The bridge device running under CPython on one end of a pty, so the host driver is tested
through a real tty. Its signals come from any Board (the simulated RunBot, the mock): each
sample period the device writes the last command to that board (which advances a simulator by
one period) and reads it back.
"""

from __future__ import annotations

import os
import select
import threading
import time
from typing import Any

from firmware_io.board import Board
from firmware_io.samples import JOINTS, RawCommand
from firmware_io.serial_bridge import protocol
from firmware_io.serial_bridge.device import Device


class SourceIO:
    """The device's hardware, backed by a Board."""

    def __init__(self, source: Board) -> None:
        self.source = source
        self.motors: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.ubc_us = source.ubc_zero_pulse_us
        self.digital = 0

    def read_analog(self) -> list[float]:
        self.source.write(RawCommand(dict(zip(JOINTS, self.motors)), self.ubc_us))
        sample = self.source.read()
        return [sample.analog[name] for name in protocol.ANALOG_ORDER]

    def read_digital(self) -> int:
        return 0

    def set_motors(self, volts: tuple[float, ...]) -> None:
        self.motors = tuple(volts)

    def set_ubc(self, pulse_us: float) -> None:
        self.ubc_us = pulse_us

    def set_digital(self, bits: int) -> None:
        self.digital = bits


class PtyEmulator:
    """A Device on the master side of a pty; ``port`` is the slave's path for pyserial.

    ``realtime=False`` makes the device's clock advance one sample period per command
    received (lockstep, as fast as the host goes); otherwise it follows the wall clock.
    """

    def __init__(self, source: Board, *, version: int = protocol.VERSION,
                 realtime: bool = True, **device: Any) -> None:
        self.io = SourceIO(source)
        self.device = Device(self.io, ubc_zero_us=round(source.ubc_zero_pulse_us),
                             version=version, **device)
        self.realtime = realtime
        self.master, self.slave = os.openpty()
        os.set_blocking(self.master, False)  # a host that stops reading cannot stop the device
        self.port = os.ttyname(self.slave)
        self.dropped = 0
        """Bytes the device could not send (the host did not read: the pty was full)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bridge-emulator", daemon=True)
        self._t0 = time.monotonic_ns()
        self._virtual_us = 0

    def start(self) -> PtyEmulator:
        self.io.source.open()
        self._thread.start()
        return self

    def _now_us(self) -> int:
        if self.realtime:
            return (time.monotonic_ns() - self._t0) // 1000
        return self._virtual_us

    def _run(self) -> None:
        dev = self.device
        seen_commands = 0
        try:
            while not self._stop.is_set():
                wait = 0.002
                if dev.ready and dev.period_us and self.realtime:
                    wait = max(0.0, (dev.next_sample_us - self._now_us()) / 1e6)
                ready, _, _ = select.select([self.master], [], [], wait)
                if ready:
                    data = os.read(self.master, 4096)
                    if not data:
                        return
                    reply = dev.receive(data, self._now_us())
                    if reply:
                        self._send(reply)
                if not self.realtime and dev.ready and (
                        dev.counter == 0 or dev.commands > seen_commands):
                    # lockstep: the first sample after HELLO, then one per command received
                    seen_commands = dev.commands
                    self._virtual_us = dev.next_sample_us
                out = dev.tick(self._now_us())
                if out:
                    self._send(out)
        except OSError:
            return  # the pty went away: the device is unplugged

    def _send(self, data: bytes) -> None:
        """Write what fits; a real device's USB buffer drops the rest the same way."""
        try:
            sent = os.write(self.master, data)
        except BlockingIOError:
            sent = 0
        self.dropped += len(data) - sent

    def unplug(self) -> None:
        """Close the device's end, as pulling the USB cable would."""
        self._stop.set()
        os.close(self.master)
        self._thread.join(2)

    def close(self) -> None:
        if not self._stop.is_set():
            self.unplug()
        os.close(self.slave)
        self.io.source.close()
