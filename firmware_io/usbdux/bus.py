"""The USB-DUX's high-speed bus in time, for the emulator (docs/usbdux-protocol.md).

:class:`BusTiming` is what the emulated board does between the host's calls, clocked in real
time (the calls that wait on the bus sleep until the moment the real bus would answer):

- microframes of 125 µs; every bulk or iso transaction completes on a microframe boundary;
- the AD stream: one scan of all N channels per scan period (§4's table: 125 µs for one
  channel, 1 ms for 5–8), into EP6's two buffers; a scan slot that finds both full is skipped
  and counted (``scans_skipped``), as the firmware skips the conversion;
- iso IN transfers of K packets cover K consecutive microframes from the next boundary; each
  packet takes EP6's oldest scan or is zero-length;
- EP4's FIFO of two 512-byte packets, drained by the GPIF one packet per PWM frame; a bulk write
  to a full EP4 is NAKed until a packet drains; an empty FIFO stops the pulses (a gap) until a
  packet arrives, and the GPIF restarts at once;
- a command on EP1 lands on the next boundary; its reply on EP8 is ready one microframe later.

It records what the servo would see (:attr:`frames`: each PWM frame's start and pulse width;
:attr:`gaps`), when each AD scan was converted (:attr:`scan_times`) and every DA update
(:attr:`da_log`). Times are integer nanoseconds of ``time.monotonic_ns``. The records keep
the newest :data:`RECORD` entries.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

MICROFRAME_NS = 125_000
RECORD = 1 << 20
EP6_BUFFERS = 2
EP4_PACKETS = 2


def scan_period_ns(channels: int, high_speed: bool = True) -> int:
    """§4: the firmware's scan period for N channels (next power of two of microframes)."""
    if not high_speed:
        return 1_000_000
    interval = 1
    while interval < channels:
        interval *= 2
    return interval * MICROFRAME_NS


class BusTiming:
    """The bus model of one emulated board. Thread-safe: the host's threads call it at once."""

    def __init__(self, *, echo_microframes: int = 1,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.clock = clock
        self.echo_ns = echo_microframes * MICROFRAME_NS
        self.lock = threading.RLock()
        # AD stream
        self.scan_ns = 1_000_000
        self.next_scan_ns: int | None = None
        self.ep6: deque[tuple[int, bytes]] = deque()
        self.scan_times: deque[int] = deque(maxlen=RECORD)
        self.scans_skipped = 0
        self.converting_ns = 0
        """The time of the scan being converted now (for a source that wants it)."""
        # PWM
        self.frame_ns = 0
        self.ep4: deque[bytes] = deque()
        self.playing_until: int | None = None
        self.idle_since: int | None = None
        self.drained_to = 0
        self.frames: deque[tuple[int, bytes]] = deque(maxlen=RECORD)
        self.gaps: deque[tuple[int, int]] = deque(maxlen=RECORD)
        # commands
        self.reply_ready_ns = 0
        self.da_log: deque[tuple[int, int, float]] = deque(maxlen=RECORD)

    # -- time -------------------------------------------------------------------------------

    def now(self) -> int:
        return self.clock()

    @staticmethod
    def boundary_after(t_ns: int) -> int:
        """The first microframe boundary after ``t_ns``."""
        return (t_ns // MICROFRAME_NS + 1) * MICROFRAME_NS

    def sleep_until(self, t_ns: int) -> None:
        while (left := t_ns - self.clock()) > 0:
            time.sleep(left / 1e9)

    # -- AD ---------------------------------------------------------------------------------

    def start_stream(self, channels: int, high_speed: bool, convert: Callable[[], bytes],
                     t_ns: int) -> None:
        """Command 0: flush EP6, convert once at once, then one scan per period."""
        with self.lock:
            self.scan_ns = scan_period_ns(channels, high_speed)
            self.ep6.clear()
            self.next_scan_ns = t_ns
            self._scans(t_ns, convert)

    def _scans(self, t_ns: int, convert: Callable[[], bytes]) -> None:
        while self.next_scan_ns is not None and self.next_scan_ns <= t_ns:
            if len(self.ep6) < EP6_BUFFERS:
                self.converting_ns = self.next_scan_ns
                self.ep6.append((self.next_scan_ns, convert()))
                self.scan_times.append(self.next_scan_ns)
            else:
                self.scans_skipped += 1
            self.next_scan_ns += self.scan_ns

    def iso_in(self, packets: int, convert: Callable[[], bytes]) -> list[bytes | None]:
        """One iso IN transfer of ``packets`` packets: waits until its last microframe ends and
        returns each packet's data (None: zero-length)."""
        start = self.boundary_after(self.now())
        self.sleep_until(start + packets * MICROFRAME_NS)
        out: list[bytes | None] = []
        with self.lock:  # the same outcome as taking each packet in its microframe
            for k in range(packets):
                self._scans(start + k * MICROFRAME_NS, convert)
                out.append(self.ep6.popleft()[1] if self.ep6 else None)
        return out

    # -- PWM --------------------------------------------------------------------------------

    def pwm_on(self, frame_ns: int) -> None:
        with self.lock:
            self.frame_ns = frame_ns
            self.ep4.clear()
            self.playing_until = None
            self.idle_since = None

    def pwm_off(self, t_ns: int) -> None:
        with self.lock:
            self._drain(t_ns)
            if self.idle_since is not None:
                self.gaps.append((self.idle_since, t_ns))
            self.frame_ns = 0
            self.playing_until = None
            self.idle_since = None

    def _drain(self, t_ns: int) -> None:
        """Play EP4 up to ``t_ns``: each frame that ends takes the next packet, or goes idle."""
        self.drained_to = max(self.drained_to, t_ns)
        while self.playing_until is not None and self.playing_until <= t_ns:
            end = self.playing_until
            if self.ep4:
                self.frames.append((end, self.ep4.popleft()))
                self.playing_until = end + self.frame_ns
            else:
                self.playing_until = None
                self.idle_since = end

    def ep4_write(self, pattern: bytes, timeout_ns: int) -> bool:
        """A bulk write to EP4: NAKed while the FIFO is full; False when it timed out.

        The host controller retries a NAKed packet on its own, so the packet lands the moment
        a slot frees, however late the calling thread wakes up afterwards."""
        t = self.boundary_after(self.now())
        deadline = t + timeout_ns
        self.sleep_until(t)
        while True:
            with self.lock:
                if self.frame_ns:
                    t = max(t, self.drained_to)
                    self._drain(t)
                    if len(self.ep4) < EP4_PACKETS:
                        self._accept(pattern, t)
                        return True
                    assert self.playing_until is not None
                    frees = self.playing_until
                else:
                    frees = deadline  # the GPIF only drains EP4 while PWM runs
            if frees >= deadline:
                self.sleep_until(deadline)
                return False
            self.sleep_until(frees)
            t = frees

    def _accept(self, pattern: bytes, t_ns: int) -> None:
        if self.playing_until is None:  # idle: the main loop restarts the GPIF at once
            if self.idle_since is not None:
                self.gaps.append((self.idle_since, t_ns))
                self.idle_since = None
            self.frames.append((t_ns, pattern))
            self.playing_until = t_ns + self.frame_ns
        else:
            self.ep4.append(pattern)

    def pulse_record(self, t_ns: int | None = None) -> tuple[list[tuple[int, bytes]],
                                                              list[tuple[int, int]]]:
        """The frames played and the gaps up to ``t_ns`` (now), an open gap ending there."""
        with self.lock:
            t = self.now() if t_ns is None else t_ns
            self._drain(t)
            gaps = list(self.gaps)
            if self.frame_ns and self.idle_since is not None:
                gaps.append((self.idle_since, t))
            return list(self.frames), gaps

    # -- commands ---------------------------------------------------------------------------

    def command_lands(self) -> int:
        """A command on EP1: waits for the next boundary, the moment it takes effect."""
        t = self.boundary_after(self.now())
        self.sleep_until(t)
        with self.lock:
            self.reply_ready_ns = t + self.echo_ns
        return t

    def reply_read(self) -> None:
        """A read of EP8: completes on a boundary once the reply is ready."""
        self.sleep_until(max(self.boundary_after(self.now()), self.reply_ready_ns))
