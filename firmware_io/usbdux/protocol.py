"""USB-DUX D commands, encodings and constants (2009 firmware), as the comedi driver uses them.

Section numbers refer to docs/usbdux-protocol.md.
"""

from __future__ import annotations

from collections.abc import Sequence

VENDOR = 0x13D8
PRODUCTS = (0x0001, 0x0002)
INTERFACE = 0
ALT_SETTING = 3

EP_CMD = 0x01      # bulk OUT, 26-byte commands
EP_AO_ISO = 0x02   # iso OUT (unused: DA is written by command 1)
EP_PWM = 0x04      # bulk OUT, PWM patterns (high speed only)
EP_AI = 0x86       # iso IN, 16-byte AD packets
EP_REPLY = 0x88    # bulk IN, 16-byte replies

FIRMWARE_REQUEST = 0xA0
CPUCS = 0xE600
FIRMWARE_MAX = 0x2000

CMD_MULT_AI, CMD_AO, CMD_DIO_CFG, CMD_DIO_BITS, CMD_SINGLE_AI = 0, 1, 2, 3, 4
CMD_TIMER_RD, CMD_TIMER_WR, CMD_PWM_ON, CMD_PWM_OFF = 5, 6, 7, 8
CMD_SIZE = 26
REPLY_SIZE = 16
AI_PACKET = 16
TIMEOUT_MS = 1000
REPLY_RETRIES = 10

# §3.4: comedi range index → (span min, span max) and control-byte bits
RANGES: tuple[tuple[float, float], ...] = ((-4.096, 4.096), (-2.048, 2.048), (0.0, 4.096),
                                           (0.0, 2.048))


def adc_control_byte(channel: int, range_index: int) -> int:
    """§3.4: channel in bits 6..4, bit 3 for the 4.096 V span, bit 2 for bipolar."""
    if not 0 <= channel <= 7 or not 0 <= range_index <= 3:
        raise ValueError(f"AD channel 0..7 and range 0..3, got {channel}, {range_index}")
    return (channel << 4) | (0x08 if range_index % 2 == 0 else 0) | \
        (0x04 if range_index <= 1 else 0)


def command(number: int, args: Sequence[int] = ()) -> bytes:
    """A 26-byte command buffer: byte 0 the command, then its arguments, zero-padded."""
    if len(args) > CMD_SIZE - 1:
        raise ValueError(f"command {number}: {len(args)} argument bytes do not fit")
    return bytes([number, *args]) + bytes(CMD_SIZE - 1 - len(args))


def mult_ai(control_bytes: Sequence[int]) -> bytes:
    """Command 0: start the AD stream over up to 8 channels."""
    if not 1 <= len(control_bytes) <= 8:
        raise ValueError(f"1..8 AD channels, got {len(control_bytes)}")
    return command(CMD_MULT_AI, [len(control_bytes), *control_bytes])


def ao(values: Sequence[tuple[int, int]]) -> bytes:
    """Command 1: (channel, 12-bit code) triples, low byte, high byte, channel << 6 (§5)."""
    args = [len(values)]
    for channel, code in values:
        code &= 0x0FFF  # bits above 11 would land in the DAC's control bits
        args += [code & 0xFF, code >> 8, (channel & 0x03) << 6]
    return command(CMD_AO, args)


def dio_bits(direction: int, levels: int) -> bytes:
    return command(CMD_DIO_BITS, [direction & 0xFF, levels & 0xFF])


def single_ai(control_byte: int) -> bytes:
    return command(CMD_SINGLE_AI, [control_byte])


def decode_ai(word: int, range_index: int) -> float:
    """§4: 12 bits; bipolar ranges are two's complement in 12 bits, not sign-extended."""
    lo, hi = RANGES[range_index]
    code = word & 0x0FFF
    if lo < 0:
        signed = code - 0x1000 if code & 0x800 else code
        return signed * hi / 2048
    return code * hi / 4096


def encode_ai(volts: float, range_index: int) -> int:
    """The firmware's side of decode_ai: the converter's 12-bit word for a voltage."""
    lo, hi = RANGES[range_index]
    if lo < 0:
        signed = max(-2048, min(2047, round(volts * 2048 / hi)))
        return signed & 0x0FFF
    return max(0, min(4095, round(volts * 4096 / hi)))


def da_code(volts: float) -> int:
    """§5: the bipolar output pin, −4.096 V + code × 2 mV, clamped to 12 bits."""
    return max(0, min(4095, round((volts + 4.096) / 0.002)))


def da_volts(code: int) -> float:
    return -4.096 + (code & 0x0FFF) * 0.002


PWM_SLOTS = 512
GPIF_CLOCK_HZ = 30e6


def pwm_period_s(fx2delay: int) -> float:
    """§7, the firmware's arithmetic: 512 slots of (6·delay + 2) cycles of the 30 MHz IFCLK."""
    return PWM_SLOTS * (6 * fx2delay + 2) / GPIF_CLOCK_HZ


def pwm_delay_for(period_s: float) -> int:
    delay = round((period_s * GPIF_CLOCK_HZ / PWM_SLOTS - 2) / 6)
    if not 1 <= delay <= 255:
        raise ValueError(f"a PWM period of {period_s * 1e3:.2f} ms is outside 0.1–26 ms")
    return delay


def pwm_pattern(pulses_us: dict[int, float], fx2delay: int) -> bytes:
    """512 bytes, one per slot: bit b is high while the slot starts before bit b's pulse ends."""
    slot_us = pwm_period_s(fx2delay) / PWM_SLOTS * 1e6
    widths = sorted((max(0, min(PWM_SLOTS, round(us / slot_us))), bit)
                    for bit, us in pulses_us.items())
    # piecewise constant: every bit is high from slot 0 until its width
    out, start, mask = b"", 0, sum(1 << bit for _, bit in widths)
    for width, bit in widths:
        out += bytes([mask]) * (width - start)
        start, mask = max(start, width), mask & ~(1 << bit)
    return out + bytes(PWM_SLOTS - start)


def pwm_pulse_us(pattern: bytes, bit: int, fx2delay: int) -> float:
    slot_us = pwm_period_s(fx2delay) / PWM_SLOTS * 1e6
    return pattern.translate(_BIT_TABLES[bit]).count(1) * slot_us


_BIT_TABLES = [bytes((b >> bit) & 1 for b in range(256)) for bit in range(8)]
