"""The bridge board's side of the protocol, as a state machine a microcontroller can run.

``Device`` does no I/O of its own: ``receive(data, now_us)`` takes bytes from the host and
returns bytes to send back; ``tick(now_us)`` is called from the board's timer and returns the
sample frame when one is due. The ``io`` object gives the hardware: ``read_analog()`` (7 volts
in protocol order), ``read_digital()``, ``set_motors(volts4)``, ``set_ubc(pulse_us)``,
``set_digital(bits)``. A device watchdog zeroes the motors when no COMMAND arrives within the
time the host asked for in HELLO. SAFE_OFF may carry the host's UBC zero pulse (its
calibration's): the device goes there and keeps it as its zero, for its watchdog too, until the
next HELLO.

Plain Python, no host-only imports: MicroPython runs it with framing.py and protocol.py.
"""

import struct

try:
    from firmware_io.serial_bridge import framing, protocol
except ImportError:  # on the board the three files sit side by side
    import framing  # type: ignore[no-redef,import-not-found]
    import protocol  # type: ignore[no-redef,import-not-found]


class Device:
    def __init__(self, io, board_id=b"runbot-bridge", ubc_zero_us=1500,
                 min_mv=-4096, max_mv=4096, version=protocol.VERSION):
        self.io = io
        self.version = version
        self.commands = 0
        self.board_id = board_id
        self.ubc_zero_us = ubc_zero_us
        self.own_zero_us = ubc_zero_us
        self.min_mv = min_mv
        self.max_mv = max_mv
        self.decoder = framing.Decoder()
        self.ready = False
        self.watchdog_us = 0
        self.period_us = 0
        self.last_command_us = 0
        self.next_sample_us = 0
        self.counter = 0
        self.seq = 0
        self.watchdog_trips = 0
        self.motors_on = False

    def _frame(self, kind, body=b""):
        self.seq = (self.seq + 1) & 0xFF
        return framing.encode_frame(kind, self.seq, body)

    def _error(self, code, text):
        return self._frame(protocol.ERROR, bytes([code]) + text.encode())

    def safe_off(self):
        self.io.set_motors((0.0, 0.0, 0.0, 0.0))
        self.io.set_ubc(self.ubc_zero_us)
        self.motors_on = False

    def receive(self, data, now_us):
        out = b""
        for kind, _seq, body in self.decoder.feed(data):
            out += self._handle(kind, body, now_us)
        return out

    def _handle(self, kind, body, now_us):
        if kind == protocol.HELLO:
            if len(body) != struct.calcsize(protocol.HELLO_FMT):
                return self._error(protocol.ERR_BAD_FRAME, "HELLO of the wrong size")
            version, watchdog_ms, period_us = struct.unpack(protocol.HELLO_FMT, body)
            if version != self.version:
                self.ready = False
                return self._error(protocol.ERR_VERSION,
                                   f"protocol version {version} not supported; "
                                   f"this board speaks {self.version}")
            self.watchdog_us = watchdog_ms * 1000
            self.period_us = period_us
            self.ubc_zero_us = self.own_zero_us
            self.ready = True
            self.last_command_us = now_us
            self.next_sample_us = now_us + period_us
            reply = struct.pack(protocol.HELLO_REPLY_FMT, self.version,
                                self.board_id[:16], protocol.N_ANALOG, 8, self.min_mv,
                                self.max_mv, self.ubc_zero_us)
            return self._frame(protocol.HELLO_REPLY, reply)
        if not self.ready:
            return self._error(protocol.ERR_NOT_READY, "send HELLO first")
        if kind == protocol.COMMAND:
            if len(body) != struct.calcsize(protocol.COMMAND_FMT):
                return self._error(protocol.ERR_BAD_FRAME, "COMMAND of the wrong size")
            values = struct.unpack(protocol.COMMAND_FMT, body)
            self.io.set_motors(tuple(v / 1000.0 for v in values[:4]))
            self.io.set_ubc(values[4])
            self.io.set_digital(values[5])
            self.last_command_us = now_us
            self.motors_on = True
            self.commands += 1
            return b""
        if kind == protocol.SAFE_OFF:
            return self._safe_off_frame(body)
        return self._error(protocol.ERR_BAD_FRAME, f"unknown message kind {kind}")

    def _safe_off_frame(self, body):
        if len(body) == struct.calcsize(protocol.PULSE_FMT):
            (pulse,) = struct.unpack(protocol.PULSE_FMT, body)
            lo, hi = protocol.PULSE_RANGE_US
            if not lo <= pulse <= hi:
                self.safe_off()  # still safe, at the zero it had
                return self._error(protocol.ERR_BAD_FRAME,
                                   f"UBC zero pulse {pulse} us outside {lo}-{hi} us")
            self.ubc_zero_us = pulse
        elif body:
            self.safe_off()
            return self._error(protocol.ERR_BAD_FRAME, "SAFE_OFF of the wrong size")
        self.safe_off()
        return self._frame(protocol.SAFE_OFF_ACK,
                           struct.pack(protocol.PULSE_FMT, self.ubc_zero_us))

    def tick(self, now_us):
        """Call often; returns a SAMPLE frame when one is due (else b"")."""
        if not self.ready:
            return b""
        if self.motors_on and self.watchdog_us and \
                now_us - self.last_command_us > self.watchdog_us:
            self.safe_off()
            self.watchdog_trips += 1
        if self.period_us and now_us >= self.next_sample_us:
            self.next_sample_us += self.period_us
            if now_us >= self.next_sample_us:  # late: skip ahead, do not burst
                self.next_sample_us = now_us + self.period_us
            self.counter += 1
            body = protocol.pack_sample(now_us, self.counter, self.io.read_analog(),
                                        self.io.read_digital())
            return self._frame(protocol.SAMPLE, body)
        return b""
