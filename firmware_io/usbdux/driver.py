"""``usbdux://``: the USB-DUX D from user space with pyusb, as the comedi driver does it.

    usbdux://?firmware=/lib/firmware/usbdux_firmware.bin&sha256=...
    usbdux://?emulate=sim&track=1&seed=3        the real driver against an emulated board
    usbdux://?ad=lhip:0,lknee:1,rhip:2,rknee:3,lfoot:4,rfoot:5,accel:6&da=lhip:0,...

Open: find 13d8:0001/0002, take its lock file (firmware_io.locks: a second process is told
which pid has the board), detach a kernel driver that holds the interface, set the
configuration, claim interface 0 (the kernel's exclusive claim: it holds across users),
alternate setting 3, upload the firmware (0xA0: hold CPUCS, write the image, release), then a
live check (a DIO read, whose reply must echo the command). A machine without libusb (pyusb
finds no backend) is a :class:`BoardNotFoundError` naming the package to install.
Reads take the newest AD scan from the iso stream on EP 0x86 (command 0 with the channel
list); writes set all four motor channels in one command 1. The channel map says which AD
channel is which sensor and which DA channel which motor.

The UBC servo is driven by PWM (high speed only): command 7 with the frame's fx2delay, then an
endless stream of 512-byte patterns on EP 0x04, one per frame (§7). The frame is the URL
option ``pwm_frame_ms``: 20 ms by default, what every analog RC servo expects (a slot of
39.1 µs: the UBC moves in steps of 3.0°, its 600–2400 µs spanning 138.4°); digital servos that
accept shorter frames get finer steps (``pwm_frame_ms=5``: 9.8 µs, 0.75°). 3–26 ms.

On hardware (and against the timed emulator) the bus is worked by the driver's own threads,
so the control thread never waits on it:

- ``usbdux-ai`` keeps iso transfers of ``iso_packets`` packets (microframes; by default 2 below
  500 Hz, 1 from there on) running on EP 0x86,
  hands ``read()`` the newest scan (waiting at most 50 ms for a new one), counts scans never
  read (``missed``), and restarts the stream (command 0 again) when no scan came for 20 ms.
  Between two transfers it sends the newest DA values (command 1), so a ``write()`` reaches
  the DAC within a transfer and a microframe, and nothing has to wake a thread for it (on a
  virtual machine a cross-thread wake-up alone costs the waker ~30 µs). It is also the board's
  watchdog: the USB-DUX holds its DA outputs for ever, so when ``write()`` has not been
  called for ``watchdog_ms`` after a command other than the safe one, it sets the motors to
  0 V and the UBC to its safe pulse, and the next ``read()`` or ``write()`` raises
  :class:`BoardTimeoutError` once (the loop latches; the safe command may always be written,
  and after the loop's reset the board goes on);
- ``usbdux-pwm`` keeps EP4 fed with the newest pattern; EP4's NAK while full paces it at the
  frame rate, so a pattern plays at most three frames after ``write()`` swapped it in.

``write()`` only swaps the pattern and the DA values in. An error on the bus (unplugged) is
raised by the next ``read()`` or ``write()``; after a bus thread failed, the safe command is
still written (by ``write()`` itself, on the caller's thread) unless the board is gone. On
close the PWM stream is cancelled, then command 8 stops PWM.
"""

from __future__ import annotations

import array
import contextlib
import errno
import hashlib
import struct
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import usb.core
import usb.util

from firmware_io.board import Board, check_options, flag, open_source, option
from firmware_io.errors import (
    BoardBusyError,
    BoardConfigError,
    BoardDisconnectedError,
    BoardError,
    BoardNotFoundError,
    BoardProtocolError,
    BoardTimeoutError,
)
from firmware_io.locks import BoardLock
from firmware_io.samples import ANALOG_CHANNELS, JOINTS, RawCommand, RawSample, zero_command
from firmware_io.usbdux import protocol as p

DEFAULT_FIRMWARE = Path("/lib/firmware/usbdux_firmware.bin")
DEFAULT_AD = {"lhip": 0, "lknee": 1, "rhip": 2, "rknee": 3, "lfoot": 4, "rfoot": 5,
              "accel": 6}
DEFAULT_DA = {"lhip": 0, "lknee": 1, "rhip": 2, "rknee": 3}
AD_CHANNELS = 8
"""The USB-DUX D's analog inputs: 0–7."""
DA_CHANNELS = 4
NO_LIBUSB = ("usbdux://: libusb is not installed (pyusb finds no backend); install it "
             "(Debian/Ubuntu: sudo apt install libusb-1.0-0), then `runbot doctor --board "
             "usbdux://`")
AD_RANGE = 0  # ±4.096 V
UBC_PWM_BIT = 0
PWM_FRAME_MS = 20.0
"""The PWM frame: an analog RC servo's 50 Hz."""
PWM_FRAME_RANGE_MS = (3.0, 26.0)
"""Longer than the longest pulse (2.6 ms), within the firmware's fx2delay (§7)."""
ISO_PACKETS = 2
"""Microframes per iso transfer below :data:`ONE_PACKET_HZ` (docs/benchmarks.md, "USB-DUX on a
bus in time"): at 250 Hz the lowest write() cost with the sample's age well inside 2 ms."""
ONE_PACKET_HZ = 500.0
"""From this loop rate on, transfers of one packet: read() waits for each new scan (1 ms for
the 7 inputs), and longer transfers hand it over late enough to miss ticks (at 1 kHz with 2
packets 941 in 60 s, with 1 packet 50)."""
ISO_PACKETS_RANGE = (1, 64)
WATCHDOG_RANGE_MS = (1.0, 10_000.0)
QUICK_WRITES = 4
"""EP4 writes in a row that returned at once, past its two packets: the board is not NAKing."""
WATCHDOG_PERIODS = 5
WATCHDOG_MIN_MS = 60.0
"""Longer than read()'s 50 ms wait, so a late AD scan is reported as that, not as a stall."""
RESTART_AFTER_NS = 20_000_000
READ_WAIT_S = 0.05
NO_DATA = 0xFF
"""What an unfilled packet slot holds: a 12-bit AD word's high byte is never 0xFF."""
URL_OPTIONS = {"firmware", "sha256", "ad", "da", "pwm_frame_ms", "iso_packets", "watchdog_ms"}


class UsbDuxBoard(Board):
    scheme = "usbdux"
    clocked = False

    def __init__(self, *, backend: Any = None, firmware: Path | bytes = DEFAULT_FIRMWARE,
                 sha256: str | None = None, ad_channels: Mapping[str, int] | None = None,
                 da_channels: Mapping[str, int] | None = None, source: Board | None = None,
                 threaded: bool | None = None, pwm_frame_ms: float = PWM_FRAME_MS,
                 iso_packets: int | None = None, watchdog_ms: float | None = None,
                 **base: Any) -> None:
        super().__init__(**base)
        self.backend = backend
        self.firmware = firmware
        self.sha256 = sha256
        self.ad = dict(ad_channels or DEFAULT_AD)
        self.da = dict(da_channels or DEFAULT_DA)
        missing = [c for c in ANALOG_CHANNELS if c not in self.ad]
        if missing or sorted(self.ad.values()) != sorted(set(self.ad.values())):
            raise BoardConfigError(f"usbdux channel map: every input needs its own AD "
                                   f"channel; missing {missing}, map {self.ad}")
        missing = [m for m in JOINTS if m not in self.da]
        if missing or len(set(self.da.values())) != len(self.da):
            raise BoardConfigError(f"usbdux channel map: every motor needs its own DA "
                                   f"channel (safe-off writes all four); missing {missing}, "
                                   f"map {self.da}")
        self.source = source
        self.dev: Any = None
        self._order = sorted(self.ad, key=self.ad.__getitem__)
        self._seq = 0
        for key, value, (lo, hi) in (("pwm_frame_ms", pwm_frame_ms, PWM_FRAME_RANGE_MS),
                                     ("iso_packets", iso_packets, ISO_PACKETS_RANGE),
                                     ("watchdog_ms", watchdog_ms, WATCHDOG_RANGE_MS)):
            if value is not None and not lo <= value <= hi:
                raise BoardConfigError(f"usbdux:// {key}={value:g}: expected {lo:g}–{hi:g}")
        self._pwm_delay = p.pwm_delay_for(pwm_frame_ms / 1e3)
        self.pwm_frame_s = p.pwm_period_s(self._pwm_delay)
        self.iso_packets = iso_packets or (ISO_PACKETS if self.rate_hz < ONE_PACKET_HZ else 1)
        self.watchdog_s = (max(WATCHDOG_PERIODS / self.rate_hz, WATCHDOG_MIN_MS / 1e3)
                           if watchdog_ms is None else watchdog_ms / 1e3)
        # The driver's threads work the bus; a lockstep simulator behind the emulator is
        # read and written synchronously instead.
        self.threaded = (source is None) if threaded is None else threaded
        self.missed = 0
        self.restarts = 0
        self.coalesced = 0
        self.trips = 0
        self._cond = threading.Condition()
        self._scan: tuple[bytes, int] | None = None
        self._scan_count = 0
        self._taken = 0
        self._fault: BaseException | None = None
        self._stop = threading.Event()
        self._cmd_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._pattern = b""
        self._patterns: dict[float, bytes] = {}
        self._da: RawCommand | None = None
        self._last_write: float | None = None
        self._tripped: BoardTimeoutError | None = None
        """The watchdog's trip, raised once by the next read() or write()."""
        self._safe = True
        """Whether the last write was the safe command (nothing for the watchdog to do)."""
        self._detached = False
        self._lock: BoardLock | None = None

    @classmethod
    def from_url(cls, location: str, options: Mapping[str, str],
                 overrides: Mapping[str, Any]) -> Board:
        if "emulate" not in options:  # with emulate, the rest are the source board's
            check_options("usbdux", location, options, URL_OPTIONS)
        elif location:
            check_options("usbdux", location, {}, set())
        kwargs: dict[str, Any] = {}
        for key, kind in (("pwm_frame_ms", float), ("iso_packets", int),
                          ("watchdog_ms", float)):
            if key in options:  # the constructor checks the ranges
                kwargs[key] = option(options, key, kind, None)
        for key, arg in (("ad", "ad_channels"), ("da", "da_channels")):
            if key in options:
                kwargs[arg] = _channel_map(key, options[key])
        if "firmware" in options:
            kwargs["firmware"] = Path(options["firmware"])
        if "sha256" in options:
            kwargs["sha256"] = options["sha256"]
        if "emulate" in options:
            from firmware_io.usbdux.bus import BusTiming
            from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend

            timed = option(options, "timed", flag, False)
            source = open_source(options["emulate"], options,
                                 URL_OPTIONS | {"emulate", "timed"},
                                 float(overrides.get("rate_hz", 250.0)))
            if timed and source.clocked:
                raise BoardConfigError(
                    f"usbdux://?timed=1 runs the emulated bus in real time; its source must "
                    f"run on its own clock (emulate=mock), not {options['emulate']}://")
            bridge = SourceWiring(source, DEFAULT_AD, DEFAULT_DA)
            kwargs["backend"] = UsbDuxBackend(EmulatedUsbDux(
                bridge.analog, bridge.on_da, on_pwm=bridge.on_pwm,
                bus=BusTiming() if timed else None))
            kwargs["source"] = source
            kwargs["threaded"] = timed
            kwargs.setdefault("firmware", bytes(1770))  # the emulator runs any image
        kwargs.update(overrides)
        board = cls(**kwargs)
        if board.source is not None:
            board.clocked = board.source.clocked  # a lockstep simulator behind the emulator
            board.simulated_time = board.source.simulated_time
        return board

    @property
    def calibration_kind(self) -> str:
        return self.source.calibration_kind if self.source else self.scheme

    def convert(self, name: str) -> float:
        """One conversion of one input now (command 4), for calibration."""
        self._require_open("convert")
        control = p.adc_control_byte(self.ad[name], AD_RANGE)
        with self._cmd_lock:  # a command and its reply are never interleaved with another
            self._command(p.single_ai(control), f"single AD of {name}")
            reply = self._reply(p.CMD_SINGLE_AI, f"single AD of {name}")
        return p.decode_ai(struct.unpack("<H", reply[2:4])[0], AD_RANGE)

    # -- USB helpers --------------------------------------------------------------------------

    def _usb(self, what: str, call: Any, *args: Any) -> Any:
        """One pyusb call with the board's errors; a stalled endpoint gets one clear_halt."""
        for attempt in (1, 2):
            try:
                return call(*args)
            except usb.core.USBTimeoutError:
                raise BoardTimeoutError(f"USB-DUX: {what} timed out") from None
            except usb.core.USBError as exc:
                if exc.errno == errno.ENODEV:
                    raise BoardDisconnectedError(f"USB-DUX unplugged during {what}") from None
                if exc.errno == errno.EPIPE and attempt == 1 and args:
                    self.dev.clear_halt(args[0])
                    continue
                raise BoardProtocolError(f"USB-DUX: {what} failed: {exc}") from None
        raise AssertionError("unreachable")

    def _image(self) -> bytes:
        if isinstance(self.firmware, bytes):
            return self.firmware
        try:
            image = Path(self.firmware).read_bytes()
        except FileNotFoundError:
            raise BoardConfigError(
                f"USB-DUX firmware {self.firmware} not found: install Debian's "
                "firmware-linux-free (usbdux_firmware.bin) or give usbdux://?firmware=PATH"
            ) from None
        if not 0 < len(image) <= p.FIRMWARE_MAX:
            raise BoardConfigError(f"{self.firmware}: {len(image)} bytes; a USB-DUX image is "
                                   f"1..{p.FIRMWARE_MAX} bytes")
        if self.sha256 and hashlib.sha256(image).hexdigest() != self.sha256.lower():
            raise BoardConfigError(f"{self.firmware}: sha256 does not match {self.sha256}")
        return image

    def _command(self, data: bytes, what: str) -> None:
        self._usb(what, self.dev.write, p.EP_CMD, data, p.TIMEOUT_MS)

    def _reply(self, cmd: int, what: str) -> bytes:
        """Read EP8 until a reply echoes ``cmd`` (stale packets do occur), at most 10 times."""
        for _ in range(p.REPLY_RETRIES):
            data = bytes(self._usb(what, self.dev.read, p.EP_REPLY, p.REPLY_SIZE,
                                   p.TIMEOUT_MS))
            if len(data) >= 2 and struct.unpack("<H", data[:2])[0] == cmd:
                return data
        raise BoardProtocolError(f"USB-DUX: no reply echoing command {cmd} in "
                                 f"{p.REPLY_RETRIES} reads: wrong (pre-2009) firmware?")

    # -- Board ------------------------------------------------------------------------------

    def _find(self) -> Any:
        """The board on the bus, or the reason there is none."""
        try:
            for product in p.PRODUCTS:
                dev = usb.core.find(idVendor=p.VENDOR, idProduct=product, backend=self.backend)
                if dev is not None:
                    return dev
        except usb.core.NoBackendError:
            raise BoardNotFoundError(NO_LIBUSB) from None
        raise BoardNotFoundError("no USB-DUX (13d8:0001 or 13d8:0002) on the bus; "
                                 "plugged in, and allowed by the udev rule? (`runbot doctor "
                                 "--board usbdux://`)")

    def _take(self, dev: Any) -> None:
        """The lock file (a board of its own, not one emulated for this process alone),
        then the interface, from a kernel driver if one holds it."""
        ports = ".".join(map(str, getattr(dev, "port_numbers", None) or ())) or \
            f"address {dev.address}"
        where = f"bus {dev.bus} port {ports}"
        if self.source is None:
            self._lock = BoardLock(f"usb-{dev.bus}-{ports}", f"usbdux:// (USB-DUX on {where})")
            self._lock.acquire()
        try:
            if dev.is_kernel_driver_active(p.INTERFACE):
                dev.detach_kernel_driver(p.INTERFACE)
                self._detached = True
        except usb.core.USBError as exc:
            raise BoardBusyError(
                "the USB-DUX is held by a kernel driver (comedi usbdux) that cannot be "
                f"detached ({exc}); unload or blacklist it") from None
        self._usb("set_configuration", dev.set_configuration)
        try:
            usb.util.claim_interface(dev, p.INTERFACE)
        except usb.core.USBError as exc:
            if exc.errno == errno.EBUSY:
                raise BoardBusyError(f"board usbdux:// (USB-DUX on {where}) is in use: its "
                                     "interface 0 is claimed by another process (another "
                                     "user's, or a program other than runbot)") from None
            raise BoardBusyError(f"USB-DUX interface 0 cannot be claimed: {exc}") from None

    def _open(self) -> None:
        dev = self._find()  # no libusb, no board: said before the firmware file
        image = self._image()
        self.dev = dev
        self._take(dev)
        self._usb("set_interface_altsetting", dev.set_interface_altsetting, p.INTERFACE,
                  p.ALT_SETTING)
        self._usb("firmware upload (hold CPUCS)", dev.ctrl_transfer, 0x40, p.FIRMWARE_REQUEST,
                  p.CPUCS, 0, b"\x01", p.TIMEOUT_MS)
        for offset in range(0, len(image), 1024):
            self._usb("firmware upload", dev.ctrl_transfer, 0x40, p.FIRMWARE_REQUEST, offset,
                      0, image[offset:offset + 1024], p.TIMEOUT_MS)
        self._usb("firmware upload (release CPUCS)", dev.ctrl_transfer, 0x40,
                  p.FIRMWARE_REQUEST, p.CPUCS, 0, b"\x00", p.TIMEOUT_MS)
        time.sleep(0.02)
        try:
            self._command(p.dio_bits(0, 0), "live check (DIO read)")
            self._reply(p.CMD_DIO_BITS, "live check (DIO read)")
        except BoardTimeoutError:
            raise BoardProtocolError("USB-DUX does not answer after the firmware upload: "
                                     "is the image a USB-DUX D firmware?") from None
        if self.source is not None:
            self.source.open()
        self._command(self._stream_command(), "AD stream start")
        if dev.speed != usb.util.SPEED_HIGH:
            raise BoardConfigError("the USB-DUX runs at full speed: its PWM (the UBC servo) "
                                   "needs a high-speed (USB 2.0) port")
        self._command(p.command(p.CMD_PWM_ON, [self._pwm_delay]), "PWM on")
        self._pattern = self._pattern_for(self.ubc_zero_pulse_us)
        self._packet_size = dev[0][(p.INTERFACE, p.ALT_SETTING)][3].wMaxPacketSize
        self._blank = array.array("B", bytes([NO_DATA]) * (self._packet_size * self.iso_packets))
        if self.threaded:
            self._stop.clear()
            self._last_write = None
            self._threads = [threading.Thread(target=self._guarded, args=(target,), name=name,
                                              daemon=True)
                             for target, name in ((self._read_stream, "usbdux-ai"),
                                                  (self._feed_pwm, "usbdux-pwm"))]
            for thread in self._threads:
                thread.start()

    def _stream_command(self) -> bytes:
        return p.mult_ai([p.adc_control_byte(self.ad[name], AD_RANGE) for name in self._order])

    def _pattern_for(self, pulse_us: float) -> bytes:
        pattern = self._patterns.get(pulse_us)
        if pattern is None:
            if len(self._patterns) > 4096:
                self._patterns.clear()
            pattern = self._patterns[pulse_us] = p.pwm_pattern({UBC_PWM_BIT: pulse_us},
                                                               self._pwm_delay)
        return pattern

    # -- the bus threads --------------------------------------------------------------------

    def _fail(self, exc: BaseException) -> None:
        """A bus thread's error: the next read() or write() raises it."""
        with self._cond:
            if self._fault is None:
                self._fault = exc
            self._cond.notify_all()

    def _guarded(self, target: Any) -> None:
        """Run one bus thread; whatever ends it is raised by the next read() or write()."""
        try:
            target()
        except BoardError as exc:
            if not self._stop.is_set():
                self._fail(exc)
        except Exception as exc:
            self._fail(BoardProtocolError(f"USB-DUX: {threading.current_thread().name} "
                                          f"failed: {exc!r}"))

    def _transfer(self) -> tuple[list[bytes], int]:
        """One iso transfer of ``iso_packets`` packets: the scans in it, and the time of the
        microframe that carried the newest (timed by its packet index, §4)."""
        size, n = self._packet_size, 2 * len(self._order)
        buff = self._blank[:]
        self._usb("AD read", self.dev.read, p.EP_AI, buff, p.TIMEOUT_MS)
        done = time.monotonic_ns()
        scans, newest = [], 0
        for k in range(self.iso_packets):
            if buff[k * size + 1] != NO_DATA:
                scans.append(buff[k * size:k * size + n].tobytes())
                newest = k
        return scans, done - (self.iso_packets - newest) * 125_000

    def _read_stream(self) -> None:
        last_scan = time.monotonic_ns()
        while not self._stop.is_set():
            scans, t_ns = self._transfer()
            if scans:
                last_scan = time.monotonic_ns()
                with self._cond:
                    self.missed += len(scans) - 1 + (self._scan_count > self._taken)
                    self._scan_count += 1
                    self._scan = (scans[-1], t_ns)
                    self._cond.notify_all()
            elif time.monotonic_ns() - last_scan > RESTART_AFTER_NS:
                with self._cmd_lock:  # command 0 was lost, or the firmware stopped
                    self._command(self._stream_command(), "AD stream restart")
                self.restarts += 1
                last_scan = time.monotonic_ns()
            self._send_outputs()

    def _feed_pwm(self) -> None:
        """Keep a write pending on EP4 with the newest pattern; EP4's NAK sets the pace."""
        quick = 0
        while not self._stop.is_set():
            t = time.monotonic()
            self._usb("UBC PWM", self.dev.write, p.EP_PWM, self._pattern, p.TIMEOUT_MS)
            quick = quick + 1 if time.monotonic() - t < self.pwm_frame_s / 8 else 0
            if quick > QUICK_WRITES:  # a board that never NAKs must not spin us
                self._stop.wait(self.pwm_frame_s / 2)

    def _send_outputs(self) -> None:
        """The newest DA update, if any; the watchdog when ``write()`` stopped coming."""
        command, self._da = self._da, None
        if command is not None:
            self._send_da(command, "DA write")
        elif not self._safe and self._last_write is not None and \
                time.monotonic() - self._last_write > self.watchdog_s:
            self._trip()

    def _trip(self) -> None:
        self._pattern = self._pattern_for(self.ubc_zero_pulse_us)
        self._send_da(zero_command(self.ubc_zero_pulse_us), "watchdog DA write")
        self._safe = True
        self.trips += 1
        with self._cond:
            self._tripped = BoardTimeoutError(
                f"USB-DUX watchdog: no write for {self.watchdog_s * 1e3:.0f} ms; the motors "
                "were set to 0 V and the UBC to its safe pulse")
            self._cond.notify_all()

    def _raise_trip(self) -> None:
        """The watchdog's trip, once: the loop latches; after its reset the board goes on."""
        tripped, self._tripped = self._tripped, None
        if tripped is not None:
            raise tripped

    # -- Board ------------------------------------------------------------------------------

    def _close(self) -> None:
        self._stop.set()
        for thread in self._threads:  # cancel the PWM stream (and the others) first
            thread.join(2.0 + self.pwm_frame_s)
        self._threads = []
        last, self._da = self._da, None
        if self.dev is not None and self.threaded and \
                not isinstance(self._fault, BoardDisconnectedError):
            with contextlib.suppress(BoardError):
                if last is not None:  # the last write (the final safe-off) goes out
                    self._send_da(last, "DA write")
                self._command(p.command(p.CMD_PWM_OFF), "PWM off")  # then PWM stops (§7)
        dev, self.dev = self.dev, None
        if dev is not None:
            with contextlib.suppress(usb.core.USBError):
                usb.util.dispose_resources(dev)  # releases the claimed interface
            if self._detached:  # give the device back to the kernel driver we took it from
                self._detached = False
                with contextlib.suppress(usb.core.USBError, NotImplementedError):
                    dev.attach_kernel_driver(p.INTERFACE)
        if self.source is not None:
            self.source.close()
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _read(self) -> RawSample:
        if self.threaded:
            with self._cond:
                deadline = time.monotonic() + READ_WAIT_S
                while self._scan_count <= self._taken and self._fault is None and \
                        self._tripped is None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise BoardTimeoutError("USB-DUX: no new AD scan for 50 ms")
                    self._cond.wait(left)
                if self._fault is not None:
                    raise self._fault
                self._raise_trip()
                assert self._scan is not None
                data, t_ns = self._scan
                self._taken = self._scan_count
        else:
            data = bytes(self._usb("AD read", self.dev.read, p.EP_AI, self._packet_size,
                                   p.TIMEOUT_MS))
            if len(data) < 2 * len(self._order):
                raise BoardProtocolError(f"USB-DUX: short AD packet ({len(data)} bytes)")
            t_ns = time.monotonic_ns()
        words = struct.unpack(f"<{len(self._order)}H", data[:2 * len(self._order)])
        analog = {name: p.decode_ai(w, AD_RANGE) for name, w in zip(self._order, words)}
        self._seq += 1
        return RawSample(t_ns=t_ns, analog=analog, seq=self._seq)

    def _send_da(self, command: RawCommand, what: str) -> None:
        """Command 1 with the four motor volts, never interleaved with another command."""
        values = [(self.da[j], p.da_code(command.motor_v.get(j, 0.0))) for j in JOINTS]
        with self._cmd_lock:
            self._command(p.ao(values), what)

    def _write(self, command: RawCommand) -> None:
        if not self.threaded:
            self._usb("UBC PWM", self.dev.write, p.EP_PWM,
                      self._pattern_for(command.ubc_pulse_us), p.TIMEOUT_MS)
            self._send_da(command, "DA write")
            return
        safe = command.ubc_pulse_us == self.ubc_zero_pulse_us and \
            not any(command.motor_v.values())  # zero_command's, without building one
        if self._fault is not None:
            if not safe or isinstance(self._fault, BoardDisconnectedError):
                raise self._fault
            # the bus threads failed, the DA may still listen: the safe-off goes out from here
            self._send_da(command, "safe-off DA write")
            self._pattern = self._pattern_for(command.ubc_pulse_us)
            return
        if not safe:  # the safe command may always go out, and leaves the trip to be raised
            self._raise_trip()
        self._safe = safe
        self._pattern = self._pattern_for(command.ubc_pulse_us)
        if self._da is not None:
            self.coalesced += 1  # the previous update had not gone out yet
        self._da = command  # sent by usbdux-ai between two transfers
        self._last_write = time.monotonic()

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "ad": self.ad, "da": self.da, "missed": self.missed,
                "threaded": self.threaded, "pwm_frame_ms": round(self.pwm_frame_s * 1e3, 3),
                "iso_packets": self.iso_packets, "watchdog_ms": self.watchdog_s * 1e3,
                "restarts": self.restarts, "coalesced": self.coalesced, "trips": self.trips}


def _channel_map(key: str, text: str) -> dict[str, int]:
    """``lhip:0,lknee:1,...`` from a URL option, naming the option when it does not parse."""
    names, top = (ANALOG_CHANNELS, AD_CHANNELS - 1) if key == "ad" else \
        (JOINTS, DA_CHANNELS - 1)
    out: dict[str, int] = {}
    try:
        for item in filter(None, text.split(",")):
            name, channel = item.split(":")
            out.setdefault(name.strip(), -1)
            if out[name.strip()] != -1:
                raise ValueError(f"{name.strip()!r} is given twice")
            out[name.strip()] = int(channel)
    except ValueError as exc:
        raise BoardConfigError(f"usbdux:// option {key}={text!r}: expected name:channel,... "
                               f"({exc})") from None
    unknown = sorted(set(out) - set(names))
    if unknown:
        raise BoardConfigError(f"usbdux:// option {key}: unknown names {unknown}; known: "
                               f"{', '.join(names)}")
    wrong = {n: c for n, c in out.items() if not 0 <= c <= top}
    if wrong or len(set(out.values())) != len(out):
        raise BoardConfigError(f"usbdux:// option {key}: channels must be distinct, 0–{top}; "
                               f"got {out}")
    return out


class SourceWiring:
    """Connects an emulated board's converters to another board (the simulated RunBot): the
    AD inputs read its volts; a complete DA update is written to it, which steps a simulator
    by one period."""

    def __init__(self, source: Board, ad: Mapping[str, int], da: Mapping[str, int]) -> None:
        self.source = source
        self.by_ad = {ch: name for name, ch in ad.items()}
        self.by_da = {ch: name for name, ch in da.items()}
        self.sample: RawSample | None = None
        self.pending: dict[str, float] = {}
        self.ubc_pulse_us = source.ubc_zero_pulse_us

    def on_pwm(self, pattern: bytes, fx2delay: int) -> None:
        self.ubc_pulse_us = p.pwm_pulse_us(pattern, UBC_PWM_BIT, fx2delay)

    def analog(self, channel: int) -> float:
        if self.sample is None:
            self.sample = self.source.read()
        name = self.by_ad.get(channel)
        return self.sample.analog.get(name, 0.0) if name else 0.0

    def on_da(self, channel: int, volts: float) -> None:
        name = self.by_da.get(channel)
        if name:
            self.pending[name] = volts
        if len(self.pending) == len(self.by_da):
            self.source.write(RawCommand(dict(self.pending), self.ubc_pulse_us))
            self.pending.clear()
            self.sample = None

