"""The data that flows between stages. Times are integer nanoseconds (``t_ns``).

RawSample and RawCommand are the board's side (volts); they are defined in firmware_io so
that the drivers need nothing from here, and re-exported for convenience.
"""

from __future__ import annotations

from typing import NamedTuple

from firmware_io.samples import JOINTS, RawCommand, RawSample

__all__ = ["JOINTS", "Command", "RawCommand", "RawSample", "SensorFrame"]


class SensorFrame(NamedTuple):
    """Calibrated sensors: joint angles in degrees, foot contact, accelerometer volts.

    Tuples in JOINTS order (lhip, lknee, rhip, rknee); contact as (left, right).
    ``accel_v`` is the accelerometer voltage V_AS of eq. (3), zero- and scale-corrected.
    """

    t_ns: int
    angles_deg: tuple[float, float, float, float]
    contact: tuple[bool, bool]
    accel_v: float


class Command(NamedTuple):
    """What the controller wants, before calibration: motor volts (JOINTS order), UBC angle."""

    motor_v: tuple[float, float, float, float]
    ubc_deg: float
