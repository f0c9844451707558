"""Message kinds and byte layouts of the serial bridge protocol (docs/serial-protocol.md).

All integers little-endian. Volts travel as signed millivolts (int16), so ±32.767 V at 1 mV.
Plain Python (struct only) so a MicroPython board can share this file.
"""

import struct

VERSION = 1

HELLO = 0x01          # host → device: version u8, watchdog_ms u16, period_us u32
HELLO_REPLY = 0x81    # device → host: see HELLO_REPLY_FMT
COMMAND = 0x02        # host → device: 4 × motor mV i16, UBC pulse µs u16, digital out u8
SAMPLE = 0x82         # device → host: time µs u32, counter u32, 7 × analog mV i16, digital u8
SAFE_OFF = 0x03       # host → device: no body, or the UBC zero pulse µs u16; motors 0 V, UBC
                      # to that zero pulse (kept as the device's zero until the next HELLO)
SAFE_OFF_ACK = 0x83   # device → host: the UBC pulse µs u16 it went to (no body: an older
                      # device, which used its own zero)
ERROR = 0x8F          # device → host: code u8, then ASCII text

ERR_VERSION = 1
ERR_BAD_FRAME = 2
ERR_NOT_READY = 3

HELLO_FMT = "<BHI"
HELLO_REPLY_FMT = "<B16sBBhhH"   # version, board id, n analog, n digital, min mV, max mV,
                                 # UBC zero pulse µs
COMMAND_FMT = "<hhhhHB"
PULSE_FMT = "<H"
PULSE_RANGE_US = (400, 2600)   # a zero pulse the device accepts
SAMPLE_FMT = "<II7hB"
N_ANALOG = 7
ANALOG_ORDER = ("lhip", "lknee", "rhip", "rknee", "lfoot", "rfoot", "accel")
MOTOR_ORDER = ("lhip", "lknee", "rhip", "rknee")


def to_mv(volts):
    mv = round(volts * 1000.0)
    return -32768 if mv < -32768 else 32767 if mv > 32767 else mv


def pack_hello(watchdog_ms, period_us, version=VERSION):
    return struct.pack(HELLO_FMT, version, watchdog_ms, period_us)


def pack_command(motor_v, ubc_pulse_us, digital=0):
    pulse = round(ubc_pulse_us)
    pulse = 0 if pulse < 0 else 65535 if pulse > 65535 else pulse
    return struct.pack(COMMAND_FMT, *[to_mv(v) for v in motor_v], pulse, digital & 0xFF)


def pack_sample(t_us, counter, analog_v, digital=0):
    return struct.pack(SAMPLE_FMT, t_us & 0xFFFFFFFF, counter & 0xFFFFFFFF,
                       *[to_mv(v) for v in analog_v], digital & 0xFF)
