"""``runbot calibrate``: measure a robot's pots, motor directions, foot switches and
accelerometer and write ``calibration/<robot>.yaml``.

The robot hangs in a jig, trunk level, feet free. ``--auto`` does what the robot can do alone:

1. motors off: every joint rests where gravity leaves it (knees straight, hips near 90°);
2. each knee is driven at the calibration voltage to both mechanical stops; the stop nearer
   the resting reading is the straight knee (180°), the other the flexion stop (90°); the
   direction that reached 180° gives the motor's sign;
3. with the knees held bent, the free hips swing forward of vertical; then each hip is driven
   to both stops (54° and 126°): the one nearer the swung-forward reading is 126°;
4. foot switches read open in the jig, and closed once the robot stands (the jig is lowered,
   or a person puts RunBot down); the threshold sits halfway;
5. the accelerometer's zero is read at rest with the trunk level; its scale follows from the
   sensor's data-sheet sensitivity so that V_AS changes ``v_as_per_ms2`` per m/s²;
6. the UBC servo's pulse widths at its two ends are entered by the person (no sensor);
   ``--auto`` keeps the nominal ones.

Without ``--auto`` a person is asked to confirm each step (and can redo it). Every step checks
what it measured and refuses with the reason: a flat signal (pot unplugged), a reversed or
inconsistent pot, a saturated channel. Motors never get more than the calibration voltage,
and the board is put in safe-off when the procedure ends, fails, or is interrupted.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from firmware_io.board import Board
from firmware_io.robot import (
    JOINT_RANGE_DEG,
    UBC_PULSE_US,
    UBC_RANGE_DEG,
    V_AS_AT_REST,
    V_AS_PER_MS2,
)
from firmware_io.samples import FEET, JOINTS, PULSE_RANGE_US, RawCommand
from runbot_hw import __version__
from runbot_hw.errors import RunbotError
from runbot_hw.yaml_files import write_yaml

SATURATED_V = 4.05
MIN_SPREAD_V = 0.2
MIN_FOOT_SPREAD_V = 0.5


class CalibrationRefused(RunbotError):
    """A step measured something implausible; the message says what to check."""


# -- the arithmetic, pure ----------------------------------------------------------------------

def joint_map(joint: str, v_a: float, v_b: float, v_hint: float,
              hint_deg: float) -> tuple[dict[str, float], bool]:
    """From the two stop readings and a reading known to lie near ``hint_deg``: the linear
    map of the joint's pot and whether stop A is the upper stop."""
    if abs(v_a - v_b) < MIN_SPREAD_V:
        raise CalibrationRefused(
            f"{joint}: the pot moved only {abs(v_a - v_b) * 1000:.0f} mV between the "
            "stops: a flat signal. Is the pot connected, and does the motor turn?")
    lo, hi = JOINT_RANGE_DEG[joint]
    a_is_upper = abs(v_hint - v_a) < abs(v_hint - v_b)
    if hint_deg < (lo + hi) / 2:
        a_is_upper = not a_is_upper
    v_hi, v_lo = (v_a, v_b) if a_is_upper else (v_b, v_a)
    gain = (hi - lo) / (v_hi - v_lo)
    offset = hi - gain * v_hi
    return ({"offset_deg": round(offset, 6), "gain_deg_per_v": round(gain, 6),
             "min_deg": lo, "max_deg": hi}, a_is_upper)


def foot_switch(foot: str, v_open: float, v_closed: float) -> dict[str, Any]:
    """The threshold halfway between the lifted and the standing reading."""
    if abs(v_open - v_closed) < MIN_FOOT_SPREAD_V:
        raise CalibrationRefused(
            f"{foot}: the switch reads {v_open:.2f} V lifted and {v_closed:.2f} V "
            "standing: no change. Is the switch connected, and does the foot touch?")
    return {"threshold_v": round((v_open + v_closed) / 2, 4),
            "contact_below": bool(v_closed < v_open)}


def tilt_sensitivity(v_back: float, v_forward: float, tilt_deg: float) -> float:
    """Volts per m/s² from readings leaning back and forward by ``tilt_deg``: leaning back
    by θ puts +g·sin θ along the forward axis, leaning forward −g·sin θ."""
    return (v_back - v_forward) / (2 * 9.80665 * math.sin(math.radians(tilt_deg)))


def accel_map(v_rest: float, sensitivity: float, v_as_per_ms2: float,
              v_as_at_rest: float) -> dict[str, float]:
    """Zero and scale so that V_AS reads ``v_as_at_rest`` at rest and changes
    ``v_as_per_ms2`` per m/s²."""
    scale = v_as_per_ms2 / sensitivity
    return {"zero_v": round(v_rest - v_as_at_rest / scale, 6), "scale": round(scale, 6)}


@dataclass
class Procedure:
    """Settings of one calibration run."""

    board: Board
    rate_hz: float = 250.0
    drive_v: float = 0.6
    """The calibration voltage: the most any motor gets during calibration."""
    drive_s: float = 1.5
    settle_s: float = 2.0
    accel_sensitivity_v_per_ms2: float = 0.0306
    v_as_per_ms2: float = V_AS_PER_MS2
    v_as_at_rest: float = V_AS_AT_REST
    ubc: Mapping[str, float] = field(default_factory=lambda: {
        "min_deg": UBC_RANGE_DEG[0], "max_deg": UBC_RANGE_DEG[1],
        "pulse_us_at_min": UBC_PULSE_US[0], "pulse_us_at_max": UBC_PULSE_US[1]})
    ask: Callable[[str], str] | None = None
    """Interactive mode: shows a prompt, returns the answer ('' = go on, 'r' = redo)."""
    say: Callable[[str], None] = print

    # -- board helpers ----------------------------------------------------------------------

    def _hold(self, volts: Mapping[str, float], seconds: float) -> dict[str, float]:
        """Drive the motors (clamped to the calibration voltage), return the mean volts of
        the last fifth of the time."""
        limit = self.drive_v
        motor = {j: max(-limit, min(limit, volts.get(j, 0.0))) for j in JOINTS}
        ticks = max(5, round(seconds * self.rate_hz))
        tail: dict[str, list[float]] = {}
        for i in range(ticks):
            sample = self.board.read()
            self.board.write(RawCommand(motor, self.board.ubc_zero_pulse_us))
            if i >= ticks * 4 // 5:
                for name, v in sample.analog.items():
                    tail.setdefault(name, []).append(v)
        return {name: statistics.fmean(vs) for name, vs in tail.items()}

    def _step(self, title: str, run: Callable[[], Any]) -> Any:
        while True:
            if self.ask:
                self.ask(f"{title}: press Enter to start")
            self.say(f"- {title}")
            try:
                result = run()
            except CalibrationRefused as exc:
                if not self.ask:
                    raise
                self.say(f"  refused: {exc}")
                answer = self.ask("  fix it, then Enter to redo the step, or q to quit")
                if answer.strip().lower() == "q":
                    raise
                continue
            if not self.ask:
                return result
            answer = self.ask("  Enter to accept, r to redo")
            if answer.strip().lower() != "r":
                return result

    # -- steps ------------------------------------------------------------------------------

    @staticmethod
    def _check_channel(name: str, *readings: float) -> None:
        for v in readings:
            if abs(v) >= SATURATED_V:
                raise CalibrationRefused(
                    f"{name} reads {v:+.3f} V, at the converter's limit: the channel is "
                    "saturated (check the pot's supply and the input range)")

    def _joint_cal(self, joint: str, v_a: float, v_b: float, v_hint: float,
                   hint_deg: float) -> tuple[dict[str, float], bool]:
        self._check_channel(joint, v_a, v_b, v_hint)
        return joint_map(joint, v_a, v_b, v_hint, hint_deg)

    def joints(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """Steps 1–3: pots and motor signs; each step checks what it measured."""
        rest = self._step("motors off, joints at rest", lambda: self._hold({}, self.settle_s))
        joints: dict[str, Any] = {}
        motors: dict[str, Any] = {}
        self._step("knees to both stops", lambda: self._knees(rest, joints, motors))
        self._step("hips to both stops, knees bent", lambda: self._hips(rest, joints, motors))
        return ({j: joints[j] for j in JOINTS}, {j: motors[j] for j in JOINTS})

    def _knees(self, rest: Mapping[str, float], joints: dict[str, Any],
               motors: dict[str, Any]) -> None:
        c, knees = self.drive_v, ("lknee", "rknee")
        plus = self._hold(dict.fromkeys(knees, c), self.drive_s)
        minus = self._hold(dict.fromkeys(knees, -c), self.drive_s)
        for k in knees:
            cal, plus_is_straight = self._joint_cal(k, plus[k], minus[k], rest[k], 180.0)
            joints[k] = cal
            motors[k] = {"sign": 1 if plus_is_straight else -1, "limit_v": 4.0}

    def _hips(self, rest: Mapping[str, float], joints: dict[str, Any],
              motors: dict[str, Any]) -> None:
        c, hips = self.drive_v, ("lhip", "rhip")
        bend = {k: -c * motors[k]["sign"] for k in ("lknee", "rknee")}
        swung = self._hold(bend, self.settle_s)  # bent legs swing forward of vertical
        plus = self._hold({**bend, **dict.fromkeys(hips, c)}, self.drive_s)
        minus = self._hold({**bend, **dict.fromkeys(hips, -c)}, self.drive_s)
        for h in hips:
            cal, plus_is_forward = self._joint_cal(h, plus[h], minus[h], swung[h], 126.0)
            rest_deg = cal["offset_deg"] + cal["gain_deg_per_v"] * rest[h]
            if not 70.0 <= rest_deg <= 110.0:
                raise CalibrationRefused(
                    f"{h}: at rest the hip reads {rest_deg:.0f}° on this calibration, not "
                    "near 90°: is the pot reversed or slipping on its shaft?")
            joints[h] = cal
            motors[h] = {"sign": 1 if plus_is_forward else -1, "limit_v": 4.0}

    def feet_and_accel(self, motors: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """Steps 4–5; the knees are held straight so that both feet reach the ground."""
        straight = {k: self.drive_v * motors[k]["sign"] for k in ("lknee", "rknee")}
        lifted = self._step("feet free, trunk level, at rest",
                            lambda: self._hold(straight, self.settle_s))
        self._stand()
        standing = self._step("RunBot standing", lambda: self._hold(straight, self.settle_s))
        self._lift()
        feet = {foot: foot_switch(foot, lifted[foot], standing[foot]) for foot in FEET}
        self._check_channel("accel", lifted["accel"])
        sensitivity = self._step("accelerometer at known tilts", self._tilt_sensitivity)
        return feet, accel_map(lifted["accel"], sensitivity, self.v_as_per_ms2,
                               self.v_as_at_rest)

    TILT_DEG = 20.0

    def _tilt_sensitivity(self) -> float:
        """Volts per m/s² along the sensor's axis, from tilting the jig ±20° (gravity is the
        known input), averaged long enough to beat the 2 mV converter steps; the data-sheet
        value where the jig cannot tilt."""
        jig = self.board.jig_control()
        if jig is None:
            self.say(f"  no tilting jig: data-sheet sensitivity "
                     f"{self.accel_sensitivity_v_per_ms2:g} V/(m/s²) used")
            return self.accel_sensitivity_v_per_ms2
        readings = {}
        for pitch in (-self.TILT_DEG, self.TILT_DEG):
            jig.tilt(pitch)
            readings[pitch] = self._hold({}, 2 * self.settle_s)["accel"]
        jig.tilt(0.0)
        self._hold({}, 0.5)
        sensitivity = tilt_sensitivity(readings[-self.TILT_DEG], readings[self.TILT_DEG],
                                       self.TILT_DEG)
        if abs(sensitivity) < 0.2 * self.accel_sensitivity_v_per_ms2:
            raise CalibrationRefused(
                f"accel: tilting ±{self.TILT_DEG:g}° changed it by only "
                f"{abs(readings[-self.TILT_DEG] - readings[self.TILT_DEG]) * 1000:.0f} mV: is "
                "the accelerometer connected, and mounted along the walking direction?")
        return sensitivity

    def _stand(self) -> None:
        jig = self.board.jig_control()
        if jig is not None:
            jig.stand()
        elif self.ask:
            self.ask("put RunBot down on its feet, then Enter")
        else:
            raise CalibrationRefused("--auto cannot put the robot on its feet on this board; "
                                     "calibrate the foot switches interactively")

    def _lift(self) -> None:
        jig = self.board.jig_control()
        if jig is not None:
            jig.lift()
        elif self.ask:
            self.ask("lift RunBot back into the jig, then Enter")

    def ubc_mapping(self) -> dict[str, float]:
        """Step 6. The UBC has no angle sensor: a person finds the pulse widths that put it at
        its two ends (--auto keeps the servo's nominal 600/2400 µs and says so)."""
        if not self.ask:
            self.say("- UBC: no sensor to measure it; nominal pulse widths kept")
            return dict(self.ubc)
        out = dict(self.ubc)
        for key, angle in (("pulse_us_at_min", out["min_deg"]), ("pulse_us_at_max",
                                                                  out["max_deg"])):
            while True:
                answer = self.ask(f"UBC pulse width (µs) that puts it at {angle:g}° "
                                  f"[{out[key]:g}]").strip()
                try:
                    value = float(answer) if answer else out[key]
                except ValueError:
                    self.say(f"  {answer!r} is not a number")
                    continue
                if not PULSE_RANGE_US[0] <= value <= PULSE_RANGE_US[1]:
                    self.say(f"  {value:g} µs is outside what an RC servo takes (400–2600)")
                    continue
                out[key] = value
                break
        if abs(out["pulse_us_at_max"] - out["pulse_us_at_min"]) < 500:
            raise CalibrationRefused("the UBC's two ends are less than 500 µs apart: "
                                     "check the servo and the pulse widths entered")
        return out

    def run(self, robot: str, board_kind: str) -> dict[str, Any]:
        """The whole procedure; the board ends in safe-off whatever happens."""
        try:
            joints, motors = self.joints()
            feet, accel = self.feet_and_accel(motors)
            ubc = self.ubc_mapping()
        finally:
            self.board.safe_off()
        return {
            "version": 1,
            "robot": robot,
            "board": board_kind,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "software": f"runbot_hw {__version__}",
            "board_id": str(self.board.describe().get("board_id")
                            or f"{self.board.scheme}:{type(self.board).__name__}"),
            "notes": "runbot calibrate" + (" --auto" if self.ask is None else ""),
            "joints": joints,
            "feet": feet,
            "accel": accel,
            "motors": motors,
            "ubc": ubc,
        }


def write_calibration(data: Mapping[str, Any], path: Path) -> Path | None:
    """Write the YAML; an existing file is kept as ``<name>.yaml.bak``, the new one written
    beside it and renamed into place, so a failure leaves the old one."""
    return write_yaml(path, data, "written by runbot calibrate", backup=True)


def drift(measured: Mapping[str, Any], reference: Any, max_deg: float = 2.0) -> list[str]:
    """Compare freshly measured joint maps with a calibration file: a line per problem."""
    problems = []
    for name, cal in zip(JOINTS, reference.joints):
        m = measured["joints"][name]
        if (m["gain_deg_per_v"] > 0) != (cal.gain_deg_per_v > 0):
            problems.append(f"{name}: the pot reads reversed against the file (gain "
                            f"{cal.gain_deg_per_v:+.2f} there, {m['gain_deg_per_v']:+.2f} now): "
                            "rewired or remounted?")
            continue
        for deg in (m["min_deg"], m["max_deg"]):
            volts = (deg - m["offset_deg"]) / m["gain_deg_per_v"]
            seen = cal.offset_deg + cal.gain_deg_per_v * volts
            if abs(seen - deg) > max_deg:
                problems.append(f"{name}: at the {deg:g}° stop the file says {seen:.1f}° "
                                f"({seen - deg:+.1f}°): the pot has drifted or slipped")
    for name, cal in zip(JOINTS, reference.motors):
        if measured["motors"][name]["sign"] != cal.sign:
            problems.append(f"{name}: the motor turns the other way than the file says")
    return problems
