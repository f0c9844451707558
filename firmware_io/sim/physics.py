"""The simulated RunBot's physical parameters: one frozen dataclass, each field with its unit,
the range the board accepts and where its value comes from.

``Physics()`` is robot 0, the model as ``runbot.xml`` ships it (with the accelerometer filter
the board adds); ``sim://`` options (``?hip_gear_nm=1.1``), a physics file
(``?physics=FILE.yaml``, :func:`load_physics`) and hidden robots (``?robot=N``,
:func:`hidden_physics`: each field of :data:`HIDDEN_RANGES` drawn within its range) change
fields by name. Sources:
[model] is runbot.xml as fitted to the paper's walking (firmware_io/sim/README.md says how),
[paper] the paper, [datasheet] the part's datasheet; "not published" marks a number the paper
does not give for the real robot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from firmware_io.errors import BoardConfigError
from firmware_io.input_files import open_regular


def _param(default: float, unit: str, lo: float, hi: float, source: str) -> Any:
    return field(default=default, metadata={"unit": unit, "range": (lo, hi), "source": source})


MOTOR_SCALE_SOURCE = (
    "this one motor's torque against its pair's gear (hip_gear_nm, knee_gear_nm), on top of "
    "the board's own spread of motors (a hidden robot's): servos of one type differ by a few "
    "per cent, and no calibration step measures it; 1: as the gear")
ANGLE_SCALE_SOURCE = (
    "this joint's true degrees from mid-range per degree its pot reads as calibrated: a "
    "calibration that drives the joint into its stops reads the range a little short where "
    "the motor pushes the joint past them; 1: as calibrated")


def _motor_scale() -> Any:
    return _param(1.0, "×", 0.5, 1.5, MOTOR_SCALE_SOURCE)


def _angle_scale() -> Any:
    return _param(1.0, "×", 0.8, 1.2, ANGLE_SCALE_SOURCE)


@dataclass(frozen=True)
class Physics:
    """One simulated robot's mechanics and sensor bandwidth (SI units in the names)."""

    accel_bw_hz: float = _param(
        5.0, "Hz", 0.01, 1600.0,
        "[datasheet] the ADXL335's output filter, bandwidth 5 µF / C; 5 Hz (1 µF) fitted to "
        "the paper's a_AS; 1600 Hz is nearly the ideal sensor")
    pitch_damping: float = _param(
        0.0, "N·m·s", 0.0, 1.0, "the boom bearing's friction on the trunk's pitch; not "
        "published: a free bearing")
    trunk_com_x_m: float = _param(
        0.021516, "m", -0.02, 0.06, "[model] the trunk's centre of mass forward of the hip "
        "axis, balancing trunk and UBC at the UBC's zero; not published")
    trunk_com_z_m: float = _param(
        -0.0041, "m", -0.05, 0.1, "[model] the trunk's centre of mass above the hip axis; not "
        "published")
    trunk_inertia_kgm2: float = _param(
        2.8e-4, "kg·m²", 1e-5, 5e-3, "[model] the trunk's pitch inertia about its centre of "
        "mass, a solid box of its size")
    hip_gear_nm: float = _param(
        1.3, "N·m", 0.2, 1.5, "[model] the hip motors' stall torque at full drive, fitted to the "
        "paper's speed and cadence; not published")
    hip_damping_nms: float = _param(
        0.15, "N·m·s", 0.01, 0.3, "[model] the hip motors' back-EMF damping: no-load speed = "
        "stall torque / damping, 8.7 rad/s")
    knee_gear_nm: float = _param(
        0.3, "N·m", 0.05, 1.0, "[model] the knee motors' stall torque at full drive")
    knee_damping_nms: float = _param(
        0.03, "N·m·s", 0.005, 0.2, "[model] the knee motors' back-EMF damping: no-load 10 rad/s")
    boom_mass_kg: float = _param(
        0.03, "kg", 0.0, 1.0, "[model] the boom's effective mass in the robot's travel, its "
        "moment of inertia about the post / (1 m)²; not published")
    boom_lift_mass_kg: float = _param(
        0.0, "kg", 0.0, 1.0, "the boom's effective mass in the robot's height (its elevation "
        "bearing); none in the model")
    boom_drag_nsm: float = _param(
        0.0, "N·s/m", 0.0, 2.0, "viscous drag against the robot's travel (the boom's bearing, "
        "the cable it drags); not published: none")
    boom_load_kg: float = _param(
        0.0, "kg", 0.0, 1.0, "the boom's weight resting on the robot at the hip axis; 0: a "
        "balanced boom")
    ubc_lever_m: float = _param(
        0.032, "m", 0.01, 0.1, "[model] the UBC's lever, pivot to its 98 g mass [paper], fitted "
        "to the paper's Exp. 2; the trunk's centre of mass moves with it so the robot balances "
        "as before at the UBC's zero")
    foot_radius_m: float = _param(
        0.04, "m", 0.005, 0.06, "[model] each foot's sphere, its sole kept where it is on the "
        "shank; [paper] 'small curved feet'")
    foot_friction: float = _param(
        1.0, "–", 0.05, 2.0, "[model] sliding friction between sole and floor")
    accel_height_m: float = _param(
        0.01, "m", -0.02, 0.1, "[model] the accelerometer's height above the hip axis, 'on top "
        "of the right hip joint' [paper]")
    lhip_motor_scale: float = _motor_scale()
    lknee_motor_scale: float = _motor_scale()
    rhip_motor_scale: float = _motor_scale()
    rknee_motor_scale: float = _motor_scale()
    lhip_angle_scale: float = _angle_scale()
    lknee_angle_scale: float = _angle_scale()
    rhip_angle_scale: float = _angle_scale()
    rknee_angle_scale: float = _angle_scale()

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi = f.metadata["range"]
            if not isinstance(value, int | float) or isinstance(value, bool) \
                    or not math.isfinite(value) or not lo <= value <= hi:
                raise BoardConfigError(f"sim:// {f.name}={value!r} is outside {lo:g}–{hi:g} "
                                       f"{f.metadata['unit']}")

    def motor_scale(self, joint: str) -> float:
        return float(getattr(self, f"{joint}_motor_scale"))

    def angle_scale(self, joint: str) -> float:
        return float(getattr(self, f"{joint}_angle_scale"))

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def changed(self) -> dict[str, float]:
        """The fields that differ from robot 0's, by name."""
        return {k: v for k, v in self.as_dict().items() if v != getattr(ROBOT0, k)}

    def with_values(self, values: Mapping[str, Any], where: str = "sim://") -> Physics:
        """A copy with ``values`` set by name; an unknown name is refused, naming ``where``."""
        unknown = sorted(set(values) - set(NAMES))
        if unknown:
            raise BoardConfigError(f"{where}: unknown physical parameter(s) "
                                   f"{', '.join(unknown)}; known: {', '.join(NAMES)}")
        return replace(self, **{k: float(v) for k, v in values.items()})


@dataclass(frozen=True)
class Parameter:
    """What the dataclass says of one field: its unit, accepted range, robot 0's value and
    where that comes from."""

    name: str
    unit: str
    lo: float
    hi: float
    default: float
    source: str


ROBOT0 = Physics()
PARAMETERS: dict[str, Parameter] = {
    f.name: Parameter(f.name, f.metadata["unit"], f.metadata["range"][0],
                      f.metadata["range"][1], getattr(ROBOT0, f.name), f.metadata["source"])
    for f in fields(Physics)
}
NAMES = tuple(PARAMETERS)


HIDDEN_RANGES: dict[str, tuple[float, float]] = {
    "hip_gear_nm": (1.1, 1.5),
    "hip_damping_nms": (0.11, 0.19),
    "knee_gear_nm": (0.24, 0.36),
    "knee_damping_nms": (0.022, 0.038),
    "trunk_com_x_m": (0.0165, 0.0265),
    "trunk_com_z_m": (-0.0091, 0.0009),
    "boom_mass_kg": (0.015, 0.08),
    "boom_drag_nsm": (0.0, 0.3),
    "foot_friction": (0.6, 1.4),
    "ubc_lever_m": (0.027, 0.037),
    "accel_bw_hz": (3.0, 8.0),
}
"""Where a hidden robot's (``robot=N``, N >= 1) physical parameters lie: each drawn uniformly
within its range around robot 0's value, the others robot 0's. The hip motors ±15 % in
strength, the knees' ±20 %, both about ±25 % in damping, the trunk's centre of mass within
5 mm, the boom between half and nearly three times robot 0's mass with up to 0.3 N·s/m of
drag, a foot friction of 0.6–1.4, the UBC's lever ±5 mm and the accelerometer's bandwidth
3–8 Hz: robots built to one drawing, with other parts and other wear (docs/boards.md)."""
PHYSICS_SEED = 0x506879
"""Keeps the physical draw apart from the electrical one (firmware_io.sim.hidden), so that a
robot's electronics, and its calibration, are what they were before physics were drawn."""


def hidden_physics(robot: int) -> Physics:
    """Robot ``robot``'s hidden physical parameters; robot 0's are :data:`ROBOT0`."""
    if robot == 0:
        return ROBOT0
    rng = np.random.default_rng([robot, PHYSICS_SEED])
    return ROBOT0.with_values({name: float(rng.uniform(lo, hi))
                               for name, (lo, hi) in HIDDEN_RANGES.items()})


ROBOT0_KEYWORD = "robot0"
"""``physics=robot0``: robot 0's physical parameters (with another robot's electronics)."""
MAX_FILE_BYTES = 64 * 1024
"""A physics file is one line per parameter; anything bigger is not one."""


def load_physics(source: str) -> Physics:
    """The physics a ``physics=`` option names: :data:`ROBOT0_KEYWORD`, or a YAML file of
    ``name: value`` lines (the names of :class:`Physics`; unnamed ones are robot 0's). Errors
    name the file and the key."""
    if source == ROBOT0_KEYWORD:
        return ROBOT0
    path = Path(source)
    try:
        with open_regular(path, "physics file", BoardConfigError) as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except BoardConfigError:  # a FIFO, device or socket, named so
        raise
    except IsADirectoryError:
        raise BoardConfigError(f"{path}: a directory; pass a physics YAML file") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the name
        raise BoardConfigError(f"{path}: cannot read physics file: "
                               f"{getattr(exc, 'strerror', None) or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise BoardConfigError(f"{path}: physics file is larger than {MAX_FILE_BYTES} bytes")
    values = _physics_mapping(data, path)
    for name, value in values.items():
        if name not in PARAMETERS:
            raise BoardConfigError(f"{path}: unknown physical parameter '{name}'; known: "
                                   f"{', '.join(NAMES)}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise BoardConfigError(f"{path}: {name}: expected a number, got {value!r}")
        try:
            float(value)
        except OverflowError:  # an integer of hundreds of digits
            raise BoardConfigError(f"{path}: {name}: {str(value)[:20]}…: not a number in "
                                   "range") from None
    try:
        return ROBOT0.with_values(values, str(path))
    except BoardConfigError as exc:
        raise BoardConfigError(f"{path}: {exc}".replace("sim:// ", "")) from None


def _physics_mapping(data: bytes, path: Path) -> dict[str, Any]:
    """The file's one flat mapping of names to scalars, parsed safely: the node tree is
    checked (one mapping of scalar keys and values, no key twice) before anything is built."""
    try:
        node = yaml.compose(data.decode("utf-8"), Loader=yaml.SafeLoader)
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BoardConfigError(f"{path}: not a YAML physics file: "
                               f"{str(exc).splitlines()[0]}") from None
    except RecursionError:  # [[[[… : the file is bounded, so this is all it costs
        raise BoardConfigError(f"{path}: not a physics file: nested too deeply") from None
    if node is None:
        return {}
    if not isinstance(node, yaml.MappingNode):
        raise BoardConfigError(f"{path}: physics file must be a mapping of name: value")
    seen: set[str] = set()
    for key, value in node.value:
        line = key.start_mark.line + 1
        if not isinstance(key, yaml.ScalarNode) or not isinstance(value, yaml.ScalarNode):
            raise BoardConfigError(f"{path}: line {line}: expected name: number")
        if key.value in seen:
            raise BoardConfigError(f"{path}: line {line}: '{key.value}' appears twice")
        seen.add(key.value)
    try:
        loaded = yaml.SafeLoader("").construct_document(node)
    except (yaml.YAMLError, ValueError) as exc:  # a tag no safe loader builds; an integer
        raise BoardConfigError(f"{path}: not a YAML physics file: "  # past Python's digits
                               f"{str(exc).splitlines()[0][:120]}") from None
    return {str(k): v for k, v in loaded.items()}
