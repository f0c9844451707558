"""``usbdux://``: the USB-DUX D from user space with pyusb, as the comedi driver does it.

    usbdux://?firmware=/lib/firmware/usbdux_firmware.bin&sha256=...
    usbdux://?emulate=sim&track=1&seed=3        the real driver against an emulated board
    usbdux://?ad=lhip:0,lknee:1,rhip:2,rknee:3,lfoot:4,rfoot:5,accel:6&da=lhip:0,...

Open: find 13d8:0001/0002, detach a kernel driver that holds the interface, set the
configuration, claim interface 0, alternate setting 3, upload the firmware (0xA0: hold CPUCS,
write the image, release), then a live check (a DIO read, whose reply must echo the command).
Reads take the newest AD scan from the iso stream on EP 0x86 (command 0 with the channel
list); writes set all four motor channels in one command 1. The channel map says which AD
channel is which sensor and which DA channel which motor.

The UBC servo is driven by PWM (high speed only): command 7 with the period's fx2delay, then
one 512-byte pattern per tick on EP 0x04 (a ~5 ms frame: 9.7 µs steps of pulse width).

On hardware a reader thread keeps the iso AD stream drained, hands ``read()`` the newest scan
(waiting at most 50 ms for a new one) and counts scans that were overwritten unread
(``missed``). Not done yet: keeping a PWM bulk write pending between ticks (the firmware stops
the pulses when EP4 runs empty, §7), so today the pattern is written once per tick.
"""

from __future__ import annotations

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

from firmware_io.board import Board, check_options, open_source
from firmware_io.errors import (
    BoardBusyError,
    BoardConfigError,
    BoardDisconnectedError,
    BoardError,
    BoardNotFoundError,
    BoardProtocolError,
    BoardTimeoutError,
)
from firmware_io.samples import ANALOG_CHANNELS, JOINTS, RawCommand, RawSample
from firmware_io.usbdux import protocol as p

DEFAULT_FIRMWARE = Path("/lib/firmware/usbdux_firmware.bin")
DEFAULT_AD = {"lhip": 0, "lknee": 1, "rhip": 2, "rknee": 3, "lfoot": 4, "rfoot": 5,
              "accel": 6}
DEFAULT_DA = {"lhip": 0, "lknee": 1, "rhip": 2, "rknee": 3}
AD_RANGE = 0  # ±4.096 V
UBC_PWM_BIT = 0
PWM_PERIOD_S = 0.005


class UsbDuxBoard(Board):
    scheme = "usbdux"
    clocked = False

    def __init__(self, *, backend: Any = None, firmware: Path | bytes = DEFAULT_FIRMWARE,
                 sha256: str | None = None, ad_channels: Mapping[str, int] | None = None,
                 da_channels: Mapping[str, int] | None = None, source: Board | None = None,
                 threaded: bool | None = None, **base: Any) -> None:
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
        self.source = source
        self.dev: Any = None
        self._order = sorted(self.ad, key=self.ad.__getitem__)
        self._seq = 0
        self._pwm_delay = p.pwm_delay_for(PWM_PERIOD_S)
        # A reader thread keeps the iso stream drained and the newest scan at hand; a
        # lockstep simulator behind the emulator is read synchronously instead.
        self.threaded = (source is None) if threaded is None else threaded
        self.missed = 0
        self._cond = threading.Condition()
        self._scan: tuple[bytes, int] | None = None
        self._scan_count = 0
        self._taken = 0
        self._reader_error: BaseException | None = None
        self._stop = threading.Event()
        self._detached = False

    @classmethod
    def from_url(cls, location: str, options: Mapping[str, str],
                 overrides: Mapping[str, Any]) -> Board:
        if "emulate" not in options:  # with emulate, the rest are the source board's
            check_options("usbdux", location, options, {"firmware", "sha256", "ad", "da"})
        elif location:
            check_options("usbdux", location, {}, set())
        kwargs: dict[str, Any] = {}
        for key, arg in (("ad", "ad_channels"), ("da", "da_channels")):
            if key in options:
                kwargs[arg] = _channel_map(key, options[key])
        if "firmware" in options:
            kwargs["firmware"] = Path(options["firmware"])
        if "sha256" in options:
            kwargs["sha256"] = options["sha256"]
        if "emulate" in options:
            from firmware_io.usbdux.emulator import EmulatedUsbDux, UsbDuxBackend

            source = open_source(options["emulate"], options,
                                 {"emulate", "firmware", "sha256", "ad", "da"},
                                 float(overrides.get("rate_hz", 250.0)))
            bridge = SourceWiring(source, DEFAULT_AD, DEFAULT_DA)
            kwargs["backend"] = UsbDuxBackend(EmulatedUsbDux(bridge.analog, bridge.on_da,
                                                             on_pwm=bridge.on_pwm))
            kwargs["source"] = source
            kwargs.setdefault("firmware", bytes(1770))  # the emulator runs any image
        kwargs.update(overrides)
        board = cls(**kwargs)
        if board.source is not None:
            board.clocked = board.source.clocked  # a lockstep simulator behind the emulator
        return board

    @property
    def calibration_kind(self) -> str:
        return self.source.calibration_kind if self.source else self.scheme

    def convert(self, name: str) -> float:
        """One conversion of one input now (command 4), for calibration."""
        self._require_open("convert")
        control = p.adc_control_byte(self.ad[name], AD_RANGE)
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

    def _open(self) -> None:
        image = self._image()
        dev = None
        for product in p.PRODUCTS:
            dev = usb.core.find(idVendor=p.VENDOR, idProduct=product, backend=self.backend)
            if dev is not None:
                break
        if dev is None:
            raise BoardNotFoundError("no USB-DUX (13d8:0001 or 13d8:0002) on the bus; "
                                     "plugged in, and allowed by the udev rule?")
        self.dev = dev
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
            raise BoardBusyError(f"USB-DUX interface 0 is busy: {exc}") from None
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
        controls = [p.adc_control_byte(self.ad[name], AD_RANGE) for name in self._order]
        self._command(p.mult_ai(controls), "AD stream start")
        if dev.speed != usb.util.SPEED_HIGH:
            raise BoardConfigError("the USB-DUX runs at full speed: its PWM (the UBC servo) "
                                   "needs a high-speed (USB 2.0) port")
        self._command(p.command(p.CMD_PWM_ON, [self._pwm_delay]), "PWM on")
        if self.threaded:
            self._stop.clear()
            self._reader = threading.Thread(target=self._read_stream, name="usbdux-ai",
                                            daemon=True)
            self._reader.start()

    def _packet(self) -> bytes:
        size = self.dev[0][(p.INTERFACE, p.ALT_SETTING)][3].wMaxPacketSize
        data = bytes(self._usb("AD read", self.dev.read, p.EP_AI, size, p.TIMEOUT_MS))
        if len(data) < 2 * len(self._order):
            raise BoardProtocolError(f"USB-DUX: short AD packet ({len(data)} bytes)")
        return data

    def _read_stream(self) -> None:
        try:
            while not self._stop.is_set():
                data = self._packet()
                with self._cond:
                    if self._scan_count > self._taken:
                        self.missed += 1  # the previous scan was never read
                    self._scan_count += 1
                    self._scan = (data, time.monotonic_ns())
                    self._cond.notify_all()
        except BoardError as exc:
            with self._cond:
                self._reader_error = exc
                self._cond.notify_all()

    def _close(self) -> None:
        self._stop.set()
        if self.threaded and getattr(self, "_reader", None) is not None:
            self._reader.join(2.0)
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

    def _read(self) -> RawSample:
        if self.threaded:
            with self._cond:
                deadline = time.monotonic() + 0.05
                while self._scan_count <= self._taken and self._reader_error is None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise BoardTimeoutError("USB-DUX: no new AD scan for 50 ms")
                    self._cond.wait(left)
                if self._reader_error is not None:
                    raise self._reader_error
                assert self._scan is not None
                data, t_ns = self._scan
                self._taken = self._scan_count
        else:
            data, t_ns = self._packet(), time.monotonic_ns()
        words = struct.unpack(f"<{len(self._order)}H", data[:2 * len(self._order)])
        analog = {name: p.decode_ai(w, AD_RANGE) for name, w in zip(self._order, words)}
        self._seq += 1
        return RawSample(t_ns=t_ns, analog=analog, seq=self._seq)

    def _write(self, command: RawCommand) -> None:
        pattern = p.pwm_pattern({UBC_PWM_BIT: command.ubc_pulse_us}, self._pwm_delay)
        self._usb("UBC PWM", self.dev.write, p.EP_PWM, pattern, p.TIMEOUT_MS)
        values = [(self.da[j], p.da_code(command.motor_v.get(j, 0.0))) for j in JOINTS]
        self._command(p.ao(values), "DA write")

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "ad": self.ad, "da": self.da, "missed": self.missed,
                "threaded": self.threaded}


def _channel_map(key: str, text: str) -> dict[str, int]:
    """``lhip:0,lknee:1,...`` from a URL option, naming the option when it does not parse."""
    names, top = (ANALOG_CHANNELS, 15) if key == "ad" else (JOINTS, 3)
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

