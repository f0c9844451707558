"""The serial bridge board: a microcontroller speaking an open, framed protocol over USB serial.

``framing`` (COBS + CRC-16 + sequence numbers) and ``protocol`` (message layouts) are shared by
both ends and written in the subset of Python MicroPython runs; ``device`` is the board's side,
``driver`` the host's (pyserial), ``emulator`` runs the device on a pty for tests.
"""
