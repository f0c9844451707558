"""The USB-DUX D DA/AD board over pyusb (docs/usbdux-protocol.md).

``protocol`` encodes and decodes the firmware's commands and data, ``driver`` is the Board,
``emulator`` a pyusb backend that behaves like the board's firmware, for tests and for
running the simulated RunBot through the real driver.
"""
