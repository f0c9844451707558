"""An emulated USB-DUX D as a pyusb backend: pyusb's own calls and the real driver run against
a board that behaves like the 2009 firmware (docs/usbdux-protocol.md):

- FX2 default descriptors, one configuration, interface 0 with alternate settings 0–3 (the
  endpoints of alt 3: EP1 OUT bulk, EP2 OUT iso, EP4 OUT bulk, EP6 IN iso = 0x86, EP8 IN bulk
  = 0x88), full or high speed;
- the 0xA0 loader: hold CPUCS, write RAM, release; nothing answers on EP1/EP8/EP6 until
  firmware runs;
- commands 0–8 on EP1, replies on EP8 with the command echo and the refresh quirk (each read
  queues a fresh reply for the last command), AD packets on EP6 once command 0 ran;
- faults: unplug (ENODEV), a stalled endpoint, an old firmware that does not echo, a kernel
  driver that will not let go.

Analog inputs come from ``analog(channel) -> volts``; DA writes go to ``on_da(channel, volts)``
and PWM patterns to ``on_pwm(pattern, fx2delay)``.

Untimed (the default), the board answers at once: the lockstep simulator behind it sets the
pace. With ``bus=BusTiming()`` (runbot's ``usbdux://?emulate=mock&timed=1``) it answers when the
real bus would, in real time, and records the pulse train and the AD scans
(firmware_io.usbdux.bus).
"""

from __future__ import annotations

import array
import errno
import struct
import threading
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any, NoReturn

import usb.backend
import usb.core

from firmware_io.usbdux import protocol as p
from firmware_io.usbdux.bus import BusTiming

BULK, ISO = 0x02, 0x01
SPEED_FULL, SPEED_HIGH = 2, 3


def _ep(address: int, kind: int, size: int, interval: int) -> SimpleNamespace:
    return SimpleNamespace(bLength=7, bDescriptorType=5, bEndpointAddress=address,
                           bmAttributes=kind, wMaxPacketSize=size, bInterval=interval,
                           bRefresh=0, bSynchAddress=0, extra_descriptors=[])


class EmulatedUsbDux:
    """The board: 8051 RAM, firmware state, converters, counters, PWM."""

    def __init__(self, analog: Callable[[int], float] | None = None,
                 on_da: Callable[[int, float], None] | None = None, *,
                 on_pwm: Callable[[bytes, int], None] | None = None,
                 product: int = 0x0001, high_speed: bool = True, echo: bool = True,
                 kernel_driver: bool = False, kernel_driver_detachable: bool = True,
                 bus: BusTiming | None = None) -> None:
        self.analog = analog or (lambda channel: 0.0)
        self.on_da = on_da or (lambda channel, volts: None)
        self.on_pwm = on_pwm or (lambda pattern, fx2delay: None)
        self.product = product
        self.high_speed = high_speed
        self.echo = echo
        self.kernel_driver = kernel_driver
        self.kernel_driver_detachable = kernel_driver_detachable
        self.ram = bytearray(0x4000)
        self.cpu_held = False
        self.running = False
        self.firmware_size = 0
        self.alt = 0
        self.configured = 0
        self.claimed = False
        self.plugged = True
        self.halted: set[int] = set()
        self.stall_next: set[int] = set()
        self.last_cmd: int | None = None
        self.reply: bytes | None = None
        self.stream: list[int] = []
        self.da = [0] * 4
        self.dio_dir = 0
        self.dio_out = 0
        self.dio_in = 0
        self.counters = [0, 0]
        self.pwm_on = False
        self.pwm_delay = 0
        self.pwm_pattern = b""
        self.commands: list[bytes] = []
        self.bus = bus
        self.lock = threading.RLock()
        """The firmware runs one thing at a time; the host's threads call in at once."""
        self.lose_next: set[int] = set()
        """Commands the next of which is lost on the bus (a fault for tests)."""

    # -- firmware behaviour -----------------------------------------------------------------

    def control(self, request_type: int, request: int, value: int, data: bytes) -> int:
        if request_type != 0x40 or request != p.FIRMWARE_REQUEST:
            raise usb.core.USBError("pipe error", errno=errno.EPIPE)
        if value == p.CPUCS:
            hold = bool(data[0] & 1)
            if hold:
                self.cpu_held, self.running = True, False
            elif self.cpu_held:
                self.cpu_held = False
                self.running = self.firmware_size > 0
            return len(data)
        if not self.cpu_held:
            raise usb.core.USBError("the 8051 must be held in reset to load RAM",
                                    errno=errno.EPIPE)
        self.ram[value:value + len(data)] = data
        self.firmware_size = max(self.firmware_size, value + len(data))
        return len(data)

    def _convert(self, control: int) -> int:
        control = (control & 0x7C) | 0x81
        channel = (control >> 4) & 0x07
        range_index = (0 if control & 0x04 else 2) + (0 if control & 0x08 else 1)
        return p.encode_ai(self.analog(channel), range_index)

    def _make_reply(self) -> bytes | None:
        cmd = self.last_cmd
        body = b""
        if cmd == p.CMD_DIO_BITS:
            pins = (self.dio_out & self.dio_dir) | (self.dio_in & ~self.dio_dir & 0xFF)
            body = bytes([pins, 0])
        elif cmd == p.CMD_SINGLE_AI:
            body = struct.pack("<H", self._convert(self._single_control))
        elif cmd == p.CMD_TIMER_RD:
            body = struct.pack("<HHHH", *self.counters, 0, 0)
        else:
            return None
        head = struct.pack("<H", cmd) if self.echo else b""
        return (head + body).ljust(p.REPLY_SIZE, b"\0")[:p.REPLY_SIZE]

    def command(self, data: bytes) -> None:
        t_ns = self.bus.command_lands() if self.bus else 0
        with self.lock:
            self._command(bytes(data), t_ns)

    def _command(self, data: bytes, t_ns: int) -> None:
        cmd = data[0]
        if cmd in self.lose_next:
            self.lose_next.discard(cmd)
            return
        self.commands.append(data)
        self.last_cmd = cmd
        if cmd == p.CMD_MULT_AI:
            n = data[1]
            self.stream = list(data[2:2 + n])
            if self.bus:
                self.bus.start_stream(n, self.high_speed, self.ai_packet, t_ns)
        elif cmd == p.CMD_AO:
            for k in range(data[1]):
                lo, hi, chan = data[2 + 3 * k:5 + 3 * k]
                channel = chan >> 6
                self.da[channel] = ((hi & 0x0F) << 8) | lo
                self.on_da(channel, p.da_volts(self.da[channel]))
                if self.bus:
                    self.bus.da_log.append((t_ns, channel, p.da_volts(self.da[channel])))
        elif cmd == p.CMD_DIO_CFG:
            self.dio_dir = data[1]
        elif cmd == p.CMD_DIO_BITS:
            self.dio_dir, self.dio_out = data[1], data[2]
        elif cmd == p.CMD_SINGLE_AI:
            self._single_control = data[1]
        elif cmd == p.CMD_TIMER_WR:
            self.counters[data[1] & 1] = struct.unpack("<H", data[2:4])[0]
        elif cmd == p.CMD_PWM_ON:
            self.pwm_on, self.pwm_delay = True, data[1]
            if self.bus:
                self.bus.pwm_on(round(p.pwm_period_s(self.pwm_delay) * 1e9))
        elif cmd == p.CMD_PWM_OFF:
            self.pwm_on = False
            if self.bus:
                self.bus.pwm_off(t_ns)
        if cmd in (p.CMD_DIO_BITS, p.CMD_SINGLE_AI, p.CMD_TIMER_RD):
            self.reply = self._make_reply()  # flush EP8, queue the fresh reply

    def take_reply(self) -> bytes | None:
        with self.lock:
            reply = self.reply
            if reply is not None:
                self.reply = self._make_reply()  # the EP8 refresh: a new reply for the last cmd
            return reply

    def ai_packet(self) -> bytes:
        words = [self._convert(c) for c in self.stream]  # no lock: the bus holds its own
        return struct.pack(f"<{len(words)}H", *words).ljust(p.AI_PACKET, b"\0")

    _single_control = 0


class UsbDuxBackend(usb.backend.IBackend):
    """pyusb backend with one emulated USB-DUX on it."""

    def __init__(self, board: EmulatedUsbDux) -> None:
        self.board = board

    def _size(self, full: int) -> int:
        return 512 if self.board.high_speed else full

    def _endpoints(self, alt: int) -> list[SimpleNamespace]:
        if alt != p.ALT_SETTING:
            return []
        return [_ep(0x01, BULK, 64, 0), _ep(0x02, ISO, self._size(64), 1),
                _ep(0x04, BULK, self._size(64), 0), _ep(0x86, ISO, self._size(64), 1),
                _ep(0x88, BULK, self._size(64), 0)]

    def _alive(self) -> None:
        if not self.board.plugged:
            raise usb.core.USBError("No such device (it may have been disconnected)",
                                    errno=errno.ENODEV)

    # -- descriptors ------------------------------------------------------------------------

    def enumerate_devices(self) -> Any:
        return [self.board] if self.board.plugged else []

    def get_device_descriptor(self, dev: Any) -> Any:
        return SimpleNamespace(
            bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0xFF,
            bDeviceSubClass=0xFF, bDeviceProtocol=0xFF, bMaxPacketSize0=64,
            idVendor=p.VENDOR, idProduct=self.board.product, bcdDevice=0x0000,
            iManufacturer=0, iProduct=0, iSerialNumber=0, bNumConfigurations=1,
            address=2, bus=1, port_number=1, port_numbers=(1,),
            speed=SPEED_HIGH if self.board.high_speed else SPEED_FULL)

    def get_configuration_descriptor(self, dev: Any, config: int) -> Any:
        if config != 0:
            raise IndexError(config)
        return SimpleNamespace(bLength=9, bDescriptorType=2, wTotalLength=0x00AB,
                               bNumInterfaces=1, bConfigurationValue=1, iConfiguration=0,
                               bmAttributes=0x80, bMaxPower=50, extra_descriptors=[])

    def get_interface_descriptor(self, dev: Any, intf: int, alt: int, config: int) -> Any:
        if intf != 0 or not 0 <= alt <= 3:
            raise IndexError((intf, alt))
        return SimpleNamespace(bLength=9, bDescriptorType=4, bInterfaceNumber=0,
                               bAlternateSetting=alt, bNumEndpoints=len(self._endpoints(alt)),
                               bInterfaceClass=0xFF, bInterfaceSubClass=0xFF,
                               bInterfaceProtocol=0xFF, iInterface=0, extra_descriptors=[])

    def get_endpoint_descriptor(self, dev: Any, ep: int, intf: int, alt: int,
                                config: int) -> Any:
        return self._endpoints(alt)[ep]

    # -- device -----------------------------------------------------------------------------

    def open_device(self, dev: Any) -> Any:
        self._alive()
        return self.board

    def close_device(self, dev_handle: Any) -> None:
        pass

    def set_configuration(self, dev_handle: Any, config_value: int) -> None:
        self._alive()
        self.board.configured = config_value

    def get_configuration(self, dev_handle: Any) -> int:
        self._alive()
        return self.board.configured

    def claim_interface(self, dev_handle: Any, intf: int) -> None:
        self._alive()
        if self.board.kernel_driver or self.board.claimed:  # the kernel's claim is exclusive
            raise usb.core.USBError("Resource busy", errno=errno.EBUSY)
        self.board.claimed = True

    def release_interface(self, dev_handle: Any, intf: int) -> None:
        self.board.claimed = False

    def set_interface_altsetting(self, dev_handle: Any, intf: int, altsetting: int) -> None:
        self._alive()
        self.board.alt = altsetting

    def is_kernel_driver_active(self, dev_handle: Any, intf: int) -> bool:
        return self.board.kernel_driver

    def detach_kernel_driver(self, dev_handle: Any, intf: int) -> None:
        if not self.board.kernel_driver_detachable:
            raise usb.core.USBError("Operation not permitted", errno=errno.EPERM)
        self.board.kernel_driver = False

    def attach_kernel_driver(self, dev_handle: Any, intf: int) -> None:
        self.board.kernel_driver = True

    def clear_halt(self, dev_handle: Any, ep: int) -> None:
        self._alive()
        self.board.halted.discard(ep)

    def reset_device(self, dev_handle: Any) -> None:
        self._alive()

    # -- transfers ----------------------------------------------------------------------------

    def _check(self, ep: int) -> None:
        self._alive()
        if ep in self.board.stall_next:
            self.board.stall_next.discard(ep)
            self.board.halted.add(ep)
        if ep in self.board.halted:
            raise usb.core.USBError("Pipe error", errno=errno.EPIPE)
        if self.board.alt != p.ALT_SETTING:
            raise usb.core.USBError("endpoint not in this alternate setting",
                                    errno=errno.EINVAL)

    def _timeout(self) -> NoReturn:
        raise usb.core.USBTimeoutError("Operation timed out", error_code=-7,
                                       errno=errno.ETIMEDOUT)

    def ctrl_transfer(self, dev_handle: Any, bmRequestType: int, bRequest: int,
                      wValue: int, wIndex: int, data: Any, timeout: int) -> int:
        self._alive()
        return self.board.control(bmRequestType, bRequest, wValue, bytes(data))

    def bulk_write(self, dev_handle: Any, ep: int, intf: int, data: Any, timeout: int) -> int:
        self._check(ep)
        if not self.board.running:
            self._timeout()  # no firmware: nobody empties EP1
        if ep == p.EP_CMD:
            self.board.command(bytes(data))
        elif ep == p.EP_PWM:
            if not self.board.high_speed:
                raise usb.core.USBError("no PWM at full speed", errno=errno.EPIPE)
            if self.board.bus:
                if not self.board.bus.ep4_write(bytes(data), timeout * 1_000_000):
                    self._timeout()  # NAKed until the timeout: the GPIF is not draining EP4
                self._alive()
            elif not self.board.pwm_on:
                self._timeout()  # the GPIF only drains EP4 while PWM runs
            self.board.pwm_pattern = bytes(data)
            self.board.on_pwm(self.board.pwm_pattern, self.board.pwm_delay)
        return len(data)

    def bulk_read(self, dev_handle: Any, ep: int, intf: int, buff: Any, timeout: int) -> int:
        self._check(ep)
        if self.board.bus:
            self.board.bus.reply_read()
            self._alive()
        reply = self.board.take_reply() if self.board.running and ep == p.EP_REPLY else None
        if reply is None:
            self._timeout()
        n = min(len(buff), len(reply))
        for i in range(n):
            buff[i] = reply[i]
        return n

    def iso_read(self, dev_handle: Any, ep: int, intf: int, buff: Any, timeout: int) -> int:
        self._check(ep)
        if self.board.bus and self.board.running and ep == p.EP_AI:
            return self._timed_iso_read(buff)  # no stream: zero-length packets, in time
        if not self.board.running or ep != p.EP_AI or not self.board.stream:
            self._timeout()
        packet = self.board.ai_packet()
        for i, byte in enumerate(packet[:len(buff)]):
            buff[i] = byte
        return min(len(packet), len(buff))

    def _timed_iso_read(self, buff: Any) -> int:
        """K packets at a stride of wMaxPacketSize, as libusb lays them out; the sum of the
        actual lengths, as pyusb returns it."""
        size, bus = self._size(64), self.board.bus
        assert bus is not None
        packets = bus.iso_in(-(-len(buff) // size), self.board.ai_packet)
        self._alive()  # unplugged while the transfer ran
        total = 0
        for k, packet in enumerate(packets):
            if packet is None:
                continue
            buff[k * size:k * size + len(packet)] = array.array("B", packet)
            total += len(packet)
        return total
