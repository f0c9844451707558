"""What a plausible calibration measurement looks like, and the summary a person checks.

A measured value is compared with the robot model: the mechanical facts of
:mod:`firmware_io.robot` (stops, the UBC servo's nominal pulse widths), the accelerometer's
data-sheet sensitivity, and, where the board's kind has one, the shipped calibration of that
kind (its pot gains, motor directions, switch levels, accelerometer at rest). Each value
becomes a :class:`Row` with its expected range and, when it falls outside, a warning that
says what to check. The rows are pure functions of the measurements, so a step's review and
the final summary show the same thing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from firmware_io.robot import JOINT_RANGE_DEG, UBC_PULSE_US, UBC_RANGE_DEG, V_AS_AT_REST
from firmware_io.samples import FEET, JOINTS
from runbot_hw.config.shipped_files import DEFAULT_CALIBRATIONS, shipped_file
from runbot_hw.controller.calibration import Calibration, load_calibration

GAIN_TOLERANCE = 0.25
"""A pot's gain (and so its span between the stops) within ±25 % of the model's."""
REST_DEG = {"hip": (70.0, 110.0), "knee": (150.0, 185.0)}
"""Motors off in the jig, the legs hang: hips near vertical (90°), knees straight (180°)."""
FOOT_THRESHOLD_TOLERANCE_V = 0.5
ACCEL_REST_TOLERANCE_V = 0.25
SENSITIVITY_TOLERANCE = 0.25
UBC_PULSE_TOLERANCE_US = 300.0
"""An RC servo's ends lie within a few hundred µs of its nominal pulse widths."""

NAMES = {"lhip": "left hip", "lknee": "left knee", "rhip": "right hip", "rknee": "right knee",
         "lfoot": "left foot", "rfoot": "right foot"}
UBC_ENDS = {"pulse_us_at_min": (UBC_RANGE_DEG[0], UBC_PULSE_US[0]),
            "pulse_us_at_max": (UBC_RANGE_DEG[1], UBC_PULSE_US[1])}


def stop_name(joint: str, upper: bool) -> str:
    """The mechanical stop a person sees: 'the straight stop (180°)', 'the back stop (54°)'."""
    lo, hi = JOINT_RANGE_DEG[joint]
    if joint.endswith("knee"):
        return f"the straight stop ({hi:g}°)" if upper else f"the bent stop ({lo:g}°)"
    return f"the forward stop ({hi:g}°)" if upper else f"the back stop ({lo:g}°)"


@dataclass(frozen=True)
class Model:
    """The expectations: the robot facts and, when there is one, a reference calibration."""

    reference: Calibration | None = None
    name: str = "the robot facts"
    sensitivity_v_per_ms2: float = 0.0306
    """The accelerometer's data-sheet sensitivity (an ADXL335-class sensor at 3.3 V)."""
    v_as_at_rest: float = V_AS_AT_REST

    @classmethod
    def for_kind(cls, kind: str, sensitivity_v_per_ms2: float = 0.0306,
                 v_as_at_rest: float = V_AS_AT_REST) -> Model:
        """The model of a board kind: its shipped calibration when it has one."""
        name = DEFAULT_CALIBRATIONS.get(kind)
        if name is None:
            return cls(None, "the robot facts", sensitivity_v_per_ms2, v_as_at_rest)
        reference = load_calibration(shipped_file("calibration", name))
        return cls(reference, f"the shipped calibration '{name}'", sensitivity_v_per_ms2,
                   v_as_at_rest)

    def sign(self, joint: str) -> int | None:
        """The motor direction the model expects (+1: a positive voltage drives the joint
        toward its upper stop), None when it has no reference."""
        if self.reference is None:
            return None
        return self.reference.motors[JOINTS.index(joint)].sign


@dataclass
class Measured:
    """Everything the steps have measured so far (volts), and the maps made from it."""

    rest: dict[str, float] = field(default_factory=dict)
    stops: dict[str, dict[float, float]] = field(default_factory=dict)
    """Per joint: the pot's reading at each drive voltage."""
    lifted: dict[str, float] = field(default_factory=dict)
    standing: dict[str, float] = field(default_factory=dict)
    sensitivity: float | None = None
    """Measured by tilting the jig; None: the data sheet's is used."""
    tilt: bool = False
    """A tilt step measures the sensitivity (the jig can tilt the trunk)."""
    joints: dict[str, dict[str, float]] = field(default_factory=dict)
    motors: dict[str, dict[str, Any]] = field(default_factory=dict)
    feet: dict[str, dict[str, Any]] = field(default_factory=dict)
    ubc: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Row:
    """One value of the summary: which step measured it, the value, the range expected and,
    when the value is implausible, what to check."""

    step: str
    name: str
    value: str
    expected: str
    warning: str | None = None


def _span(lo: float, hi: float, fmt: str, unit: str) -> str:
    """'37.2–62.1 °/V'; with a negative end '-62.1 to -37.2 °/V'."""
    if lo < 0:
        return f"{lo:+{fmt}} to {hi:+{fmt}} {unit}"
    return f"{lo:{fmt}}–{hi:{fmt}} {unit}"


def gain_row(joint: str, m: Measured, model: Model) -> Row:
    """The pot's gain against the model's: the same sign, within ±25 %."""
    gain = m.joints[joint]["gain_deg_per_v"]
    value = f"{gain:+.1f} °/V"
    if model.reference is None:
        return Row(joint, f"{joint} gain", value, "–")
    ref = model.reference.joints[JOINTS.index(joint)].gain_deg_per_v
    lo, hi = sorted((ref * (1 - GAIN_TOLERANCE), ref * (1 + GAIN_TOLERANCE)))
    warning = None
    if (gain > 0) != (ref > 0):
        warning = (f"{joint}: the pot reads the other way round than on {model.name} (gain "
                   f"{gain:+.1f} °/V, there {ref:+.1f}): is the pot mounted the other way, or "
                   "its end leads swapped?")
    elif not lo <= gain <= hi:
        low, high = JOINT_RANGE_DEG[joint]
        span, ref_span = (high - low) / abs(gain), (high - low) / abs(ref)
        warning = (f"{joint}: the pot moves {span:.2f} V between its stops, far from the "
                   f"{ref_span:.2f} V on {model.name}: another pot, a slipping shaft, or a "
                   "stop the joint did not reach?")
    return Row(joint, f"{joint} gain", value, _span(lo, hi, ".1f", "°/V"), warning)


def rest_row(joint: str, m: Measured) -> Row:
    """Where the joint hung with the motors off, on the new calibration."""
    cal = m.joints[joint]
    deg = cal["offset_deg"] + cal["gain_deg_per_v"] * m.rest[joint]
    lo, hi = REST_DEG["knee" if joint.endswith("knee") else "hip"]
    warning = None
    if not lo <= deg <= hi and joint.endswith("hip"):
        warning = (f"{joint}: at rest the hip reads {deg:.0f}° on this calibration, not near "
                   "90°: is the pot reversed or slipping on its shaft?")
    elif not lo <= deg <= hi:
        warning = (f"{joint}: at rest the knee reads {deg:.0f}°, not hanging straight: does "
                   "it move freely, and did the motor reach both stops?")
    return Row(joint, f"{joint} at rest", f"{deg:.1f}°", f"{lo:g}–{hi:g}°", warning)


def motor_row(joint: str, m: Measured, model: Model) -> Row:
    """The motor's direction against the model's."""
    sign = m.motors[joint]["sign"]
    expected = model.sign(joint)
    warning = None
    if expected is not None and sign != expected:
        warning = (f"{joint}: reversed direction: a positive voltage drives the "
                   f"{NAMES[joint]} toward {stop_name(joint, sign > 0)}, on {model.name} "
                   f"toward {stop_name(joint, expected > 0)}: are the motor's leads swapped?")
    return Row(joint, f"{joint} motor", f"{sign:+d}", "–" if expected is None
               else f"{expected:+d}", warning)


def foot_row(foot: str, m: Measured, model: Model) -> Row:
    """The switch's threshold and which way it reads closed."""
    cal = m.feet[foot]
    below = cal["contact_below"]
    value = f"{cal['threshold_v']:.2f} V, closed {'below' if below else 'above'}"
    if model.reference is None:
        return Row("standing", f"{foot} switch", value, "–")
    ref = model.reference.feet[FEET.index(foot)]
    lo = ref.threshold_v - FOOT_THRESHOLD_TOLERANCE_V
    hi = ref.threshold_v + FOOT_THRESHOLD_TOLERANCE_V
    expected = f"{lo:.2f}–{hi:.2f} V, closed {'below' if ref.contact_below else 'above'}"
    warning = None
    if below != ref.contact_below:
        warning = (f"{foot}: the switch reads {'lower' if below else 'higher'} closed than "
                   f"open, the other way round from {model.name}: another kind of switch, or "
                   "wired to the other supply?")
    elif not lo <= cal["threshold_v"] <= hi:
        warning = (f"{foot}: the switch reads {m.lifted[foot]:.2f} V open and "
                   f"{m.standing[foot]:.2f} V closed, far from {model.name}: check its supply "
                   "and pull-up")
    return Row("standing", f"{foot} switch", value, expected, warning)


def accel_rows(m: Measured, model: Model) -> list[Row]:
    """The accelerometer at rest, trunk level, and its sensitivity."""
    v = m.lifted["accel"]
    rest = Row("lifted", "accel at rest", f"{v:+.3f} V", "–")
    if model.reference is not None:
        ref = model.reference.accel
        centre = ref.zero_v + model.v_as_at_rest / ref.scale
        lo, hi = centre - ACCEL_REST_TOLERANCE_V, centre + ACCEL_REST_TOLERANCE_V
        warning = None if lo <= v <= hi else (
            f"accel: at rest, trunk level, it reads {v:+.3f} V, far from {centre:+.3f} V on "
            f"{model.name}: is the trunk level, and the sensor powered?")
        rest = Row("lifted", "accel at rest", f"{v:+.3f} V", _span(lo, hi, ".3f", "V"), warning)
    sheet = model.sensitivity_v_per_ms2
    if m.sensitivity is None and m.tilt:
        return [rest]  # the tilt step measures it
    if m.sensitivity is None:
        return [rest, Row("lifted", "accel sensitivity", f"{sheet:.4f} V/(m/s²) (data sheet)",
                          "–")]
    s = m.sensitivity
    lo, hi = sheet * (1 - SENSITIVITY_TOLERANCE), sheet * (1 + SENSITIVITY_TOLERANCE)
    warning = None if lo <= s <= hi else (
        f"accel: tilting the jig gives {s:+.4f} V per m/s², the data sheet {sheet:.4f}: another "
        "sensor or supply, or not mounted along the walking direction?")
    return [rest, Row("tilt", "accel sensitivity", f"{s:+.4f} V/(m/s²)",
                      f"{lo:.4f}–{hi:.4f} V/(m/s²)", warning)]


def ubc_row(key: str, m: Measured) -> Row:
    """A pulse width at one of the UBC's ends against the servo's nominal one."""
    angle, nominal = UBC_ENDS[key]
    v = m.ubc[key]
    lo, hi = nominal - UBC_PULSE_TOLERANCE_US, nominal + UBC_PULSE_TOLERANCE_US
    warning = None if lo <= v <= hi else (
        f"UBC: {v:.0f} µs at its {angle:g}° end, far from the servo's nominal {nominal:.0f} µs: "
        "is the lever really at that end?")
    step = "ubc-min" if key == "pulse_us_at_min" else "ubc-max"
    return Row(step, f"UBC at {angle:g}°", f"{v:.0f} µs", f"{lo:.0f}–{hi:.0f} µs", warning)


def rows(m: Measured, model: Model) -> list[Row]:
    """Every value measured so far, in the order of the steps."""
    out: list[Row] = []
    for joint in ("lknee", "rknee", "lhip", "rhip"):
        if joint in m.joints:
            out += [gain_row(joint, m, model), rest_row(joint, m), motor_row(joint, m, model)]
    if "accel" in m.lifted:
        out += accel_rows(m, model)
    out += [foot_row(foot, m, model) for foot in FEET if foot in m.feet]
    out += [ubc_row(key, m) for key in UBC_ENDS if key in m.ubc]
    return out


def table(found: Sequence[Row]) -> list[str]:
    """The summary as aligned text lines: a mark (!) on each implausible value."""
    head = ("value", "measured", "expected")
    cells = [head, *((r.name, r.value, r.expected) for r in found)]
    widths = [max(len(c[i]) for c in cells) for i in range(2)]
    marks = [" ", *("!" if r.warning else " " for r in found)]
    return [f"{mark} {name:<{widths[0]}}  {value:<{widths[1]}}  {expected}".rstrip()
            for mark, (name, value, expected) in zip(marks, cells)]
