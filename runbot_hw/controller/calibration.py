"""Calibration: per-robot data that turns board volts into engineering units and back.

Stored as ``calibration/<robot>.yaml``; see calibration/README.md for the keys. Pots map
linearly: angle_deg = offset_deg + gain_deg_per_v·volts. A foot is in contact when its volts
are below (``contact_below: true``) or above its threshold. The accelerometer voltage the
neurons see is V_AS = (volts − zero_v)·scale. Motor DA volts = sign·clamp(V, ±limit_v). The
UBC pulse width is linear in its angle between the two ends.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TypeVar

from firmware_io.robot import UBC_PULSE_US, UBC_RANGE_DEG
from firmware_io.samples import (
    FEET,
    JOINTS,
    MOTOR_RANGE_V,
    PULSE_RANGE_US,
    RawCommand,
    RawSample,
)
from runbot_hw.controller.frames import Command, SensorFrame
from runbot_hw.yaml_files import Fields, load_yaml

T = TypeVar("T")
FORMAT_VERSION = 1
VOLTS = MOTOR_RANGE_V
"""Bound of every voltage in a calibration (thresholds, zero, motor limits)."""


@dataclass(frozen=True, slots=True)
class JointCal:
    offset_deg: float
    gain_deg_per_v: float
    min_deg: float
    max_deg: float
    """The joint's mechanical range; a reading outside it (with margin) is a sensor fault."""


@dataclass(frozen=True, slots=True)
class FootCal:
    threshold_v: float
    contact_below: bool = True


@dataclass(frozen=True, slots=True)
class AccelCal:
    zero_v: float
    scale: float = 1.0


@dataclass(frozen=True, slots=True)
class MotorCal:
    sign: int
    limit_v: float


@dataclass(frozen=True, slots=True)
class UbcCal:
    min_deg: float = UBC_RANGE_DEG[0]
    max_deg: float = UBC_RANGE_DEG[1]
    pulse_us_at_min: float = UBC_PULSE_US[0]
    pulse_us_at_max: float = UBC_PULSE_US[1]

    def pulse_us(self, angle_deg: float) -> float:
        lo, hi = self.min_deg, self.max_deg
        angle = lo if angle_deg < lo else hi if angle_deg > hi else angle_deg
        return self.pulse_us_at_min + (self.pulse_us_at_max - self.pulse_us_at_min) * (
            angle - lo
        ) / (hi - lo)


@dataclass(frozen=True, slots=True)
class Calibration:
    robot: str
    board: str
    joints: tuple[JointCal, JointCal, JointCal, JointCal]
    feet: tuple[FootCal, FootCal]
    accel: AccelCal
    motors: tuple[MotorCal, MotorCal, MotorCal, MotorCal]
    ubc: UbcCal
    source: str = ""

    def to_sensors(self, raw: RawSample) -> SensorFrame:
        """Volts to degrees, contact and V_AS."""
        a = raw.analog
        j = self.joints
        angles = (
            j[0].offset_deg + j[0].gain_deg_per_v * a["lhip"],
            j[1].offset_deg + j[1].gain_deg_per_v * a["lknee"],
            j[2].offset_deg + j[2].gain_deg_per_v * a["rhip"],
            j[3].offset_deg + j[3].gain_deg_per_v * a["rknee"],
        )
        lf, rf = self.feet
        vl, vr = a["lfoot"], a["rfoot"]
        contact = (
            (vl < lf.threshold_v) == lf.contact_below,
            (vr < rf.threshold_v) == rf.contact_below,
        )
        v_as = (a["accel"] - self.accel.zero_v) * self.accel.scale
        return SensorFrame(raw.t_ns, angles, contact, v_as)

    def to_outputs(self, command: Command) -> RawCommand:
        """Motor volts to DA volts (sign, limit) and the UBC angle to a pulse width."""
        motor_v = {}
        for name, cal, volts in zip(JOINTS, self.motors, command.motor_v):
            lim = cal.limit_v
            motor_v[name] = cal.sign * (-lim if volts < -lim else lim if volts > lim else volts)
        return RawCommand(motor_v=motor_v, ubc_pulse_us=self.ubc.pulse_us(command.ubc_deg))

    @property
    def ubc_zero_pulse_us(self) -> float:
        """Pulse width of the UBC zero position (N_UBC = 1 on the linear map)."""
        return self.ubc.pulse_us(self.ubc.min_deg + (self.ubc.max_deg - self.ubc.min_deg) / 4)

    def as_dict(self) -> dict[str, Any]:
        """The calibration in its YAML layout (what :func:`parse_calibration` reads)."""
        data = asdict(self)
        return {
            "version": FORMAT_VERSION,
            "robot": self.robot,
            "board": self.board,
            "joints": dict(zip(JOINTS, data["joints"])),
            "feet": dict(zip(FEET, data["feet"])),
            "accel": data["accel"],
            "motors": dict(zip(JOINTS, data["motors"])),
            "ubc": data["ubc"],
        }


def load_calibration(path: Path) -> Calibration:
    """Load and validate ``calibration/<robot>.yaml``."""
    return parse_calibration(load_yaml(path, "calibration"), path)


def parse_calibration(data: Mapping[str, Any], path: Path | str) -> Calibration:
    """Validate a calibration mapping (from a file or a log's metadata)."""
    f = Fields(data, path)
    version = f.get("version", int)
    if version != FORMAT_VERSION:
        raise f.error("version", f"expected {FORMAT_VERSION}, got {version}")
    robot = f.get("robot", str)
    board = f.get("board", str)
    for optional in ("created", "software", "board_id", "notes"):
        f.raw(optional, None)
    joints = _each(f.section("joints"), JOINTS, _joint)
    feet = _each(f.section("feet"), FEET, lambda s: FootCal(
        s.number("threshold_v", lo=-VOLTS, hi=VOLTS), s.get("contact_below", bool, True)))
    accel = _accel(f.section("accel"))
    motors = _each(f.section("motors"), JOINTS, _motor)
    ubc = _ubc(f.section("ubc"))
    f.done()
    return Calibration(
        robot, board, joints, feet, accel, motors, ubc,  # type: ignore[arg-type]
        source=str(path),
    )


def _each(fields: Fields, names: tuple[str, ...], parse: Callable[[Fields], T]) -> tuple[T, ...]:
    """One parsed value per name, in order, each section checked for unknown keys."""
    out = []
    for name in names:
        s = fields.section(name)
        out.append(parse(s))
        s.done()
    fields.done()
    return tuple(out)


def _joint(s: Fields) -> JointCal:
    cal = JointCal(
        offset_deg=s.number("offset_deg", lo=-1e4, hi=1e4),
        gain_deg_per_v=s.number("gain_deg_per_v", lo=-1e4, hi=1e4),
        min_deg=s.number("min_deg", lo=-360.0, hi=360.0),
        max_deg=s.number("max_deg", lo=-360.0, hi=360.0),
    )
    if cal.gain_deg_per_v == 0:
        raise s.error("gain_deg_per_v",
                      f"expected a finite non-zero gain, got {cal.gain_deg_per_v}")
    if not cal.min_deg < cal.max_deg:
        raise s.error("max_deg", f"must be above min_deg ({cal.min_deg}), got {cal.max_deg}")
    return cal


def _accel(s: Fields) -> AccelCal:
    accel = AccelCal(s.number("zero_v", lo=-VOLTS, hi=VOLTS),
                     s.number("scale", 1.0, lo=-1e3, hi=1e3))
    if accel.scale == 0:
        raise s.error("scale", "must not be 0")
    s.done()
    return accel


def _motor(s: Fields) -> MotorCal:
    sign = s.get("sign", int)
    if sign not in (-1, 1):
        raise s.error("sign", f"expected 1 or -1, got {sign}")
    return MotorCal(sign, s.number("limit_v", positive=True, hi=VOLTS))


def _ubc(s: Fields) -> UbcCal:
    ubc = UbcCal(
        s.number("min_deg", UBC_RANGE_DEG[0], lo=0.0, hi=180.0),
        s.number("max_deg", UBC_RANGE_DEG[1], lo=0.0, hi=180.0),
        s.number("pulse_us_at_min", UBC_PULSE_US[0], lo=PULSE_RANGE_US[0],
                 hi=PULSE_RANGE_US[1]),
        s.number("pulse_us_at_max", UBC_PULSE_US[1], lo=PULSE_RANGE_US[0],
                 hi=PULSE_RANGE_US[1]),
    )
    if not ubc.min_deg < ubc.max_deg:
        raise s.error("max_deg", f"must be above min_deg ({ubc.min_deg})")
    s.done()
    return ubc
