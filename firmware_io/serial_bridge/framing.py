"""Frames on the wire: COBS(type, seq, body, crc16) followed by a 0x00 delimiter.

COBS removes every zero byte from the frame, so 0x00 always marks a frame's end and a receiver
that starts mid-stream, or meets garbage, resynchronises at the next delimiter. The CRC is
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over type, seq and body, little-endian.

Plain Python on purpose (no typing, dataclasses or host-only imports) so a MicroPython board
can run this file unchanged. The host passes the standard library's ``binascii.crc_hqx`` (the
same CRC, in C) as ``crc``; :func:`crc16` is the portable version the device keeps.
"""

DELIMITER = 0
MAX_FRAME = 255


def crc16(data, crc=0xFFFF):
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data):
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block = bytearray()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block = bytearray()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data):
    """Inverse of cobs_encode; raises ValueError on malformed input."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ValueError("zero byte inside a COBS frame")
        end = i + code
        block = data[i + 1:end]
        if len(block) != code - 1:
            raise ValueError("COBS block runs past the frame")
        if 0 in block:
            raise ValueError("zero byte inside a COBS frame")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(kind, seq, body=b"", crc=crc16):
    """One frame, delimiter included."""
    raw = bytes([kind & 0xFF, seq & 0xFF]) + bytes(body)
    check = crc(raw)
    return cobs_encode(raw + bytes([check & 0xFF, check >> 8])) + b"\x00"


class Decoder:
    """Feed it bytes as they arrive; it returns whole, checked frames (kind, seq, body).

    Counts what it had to throw away: ``bad_crc`` (COBS-valid, CRC wrong), ``bad_cobs``
    (malformed or too short), ``overflow`` (no delimiter within MAX_FRAME bytes).
    """

    def __init__(self, crc=crc16):
        self.crc = crc
        self.buffer = bytearray()
        self.bad_crc = 0
        self.bad_cobs = 0
        self.overflow = 0
        self.frames = 0

    def feed(self, data):
        frames = []
        for byte in data:
            if byte != DELIMITER:
                if len(self.buffer) >= MAX_FRAME + 2:
                    self.overflow += 1
                    self.buffer = bytearray()
                    continue
                self.buffer.append(byte)
                continue
            if not self.buffer:
                continue
            raw, self.buffer = bytes(self.buffer), bytearray()
            try:
                payload = cobs_decode(raw)
            except ValueError:
                self.bad_cobs += 1
                continue
            if len(payload) < 4:
                self.bad_cobs += 1
                continue
            if self.crc(payload[:-2]) != payload[-2] | (payload[-1] << 8):
                self.bad_crc += 1
                continue
            self.frames += 1
            frames.append((payload[0], payload[1], payload[2:-2]))
        return frames
