"""Errors of the controller side; board errors live in firmware_io.errors."""

from __future__ import annotations


class RunbotError(Exception):
    """Base class of every error runbot_hw raises on purpose."""


class ConfigError(RunbotError, ValueError):
    """A config, calibration, gait or weights file is missing, malformed or invalid.

    The message names the file, the key and what was expected.
    """


class LogError(RunbotError, OSError):
    """An MCAP log cannot be written or read."""
