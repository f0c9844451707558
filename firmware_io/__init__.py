"""Board drivers for RunBot: volts, codes and pulse widths in and out; no neurons here.

``board`` is the base class and ``open_board(url)`` (a lazy registry by URL scheme, extended
by the ``firmware_io.boards`` entry points), ``samples`` what a board reads and writes,
``errors`` the exception tree, ``robot`` RunBot's mechanical ranges. One package or module
per board: ``mock`` (``mock://``), ``sim`` (MuJoCo, ``sim://``), ``serial_bridge``
(``serial://``), ``usbdux`` (``usbdux://``).
"""

from firmware_io.board import Board, board_class, known_schemes, open_board, register_board
from firmware_io.errors import (
    BoardBusyError,
    BoardCommandError,
    BoardConfigError,
    BoardDisconnectedError,
    BoardError,
    BoardNotFoundError,
    BoardProtocolError,
    BoardStateError,
    BoardTimeoutError,
)
from firmware_io.samples import ANALOG_CHANNELS, FEET, JOINTS, RawCommand, RawSample

__all__ = [
    "ANALOG_CHANNELS",
    "FEET",
    "JOINTS",
    "Board",
    "BoardBusyError",
    "BoardCommandError",
    "BoardConfigError",
    "BoardDisconnectedError",
    "BoardError",
    "BoardNotFoundError",
    "BoardProtocolError",
    "BoardStateError",
    "BoardTimeoutError",
    "RawCommand",
    "RawSample",
    "board_class",
    "known_schemes",
    "open_board",
    "register_board",
]
