"""Board errors.

Every class derives from :class:`BoardError`, which is an :class:`OSError`, and also from the
builtin that matches its meaning, so callers can catch either ``BoardTimeoutError`` or plain
``TimeoutError``.
"""

from __future__ import annotations


class BoardError(OSError):
    """Something went wrong talking to a board."""


class BoardConfigError(BoardError, ValueError):
    """A board URL or option is invalid (unknown scheme, bad query value)."""


class BoardNotFoundError(BoardError, FileNotFoundError):
    """The device is not there (not plugged in, wrong path)."""


class BoardBusyError(BoardError, PermissionError):
    """The device exists but another driver or process holds it."""


class BoardDisconnectedError(BoardError, ConnectionError):
    """The device went away while in use."""


class BoardTimeoutError(BoardError, TimeoutError):
    """The device did not answer in time."""


class BoardProtocolError(BoardError):
    """The device answered, but not as the protocol says it should."""


class BoardStateError(BoardError, RuntimeError):
    """The call is not valid in the board's current state (e.g. read before open)."""


class BoardCommandError(BoardError, ValueError):
    """A command no board may be given (a non-finite or out-of-range output); nothing was
    written."""
