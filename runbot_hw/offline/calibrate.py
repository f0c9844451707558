"""``runbot calibrate``: measure a robot's pots, motor directions, foot switches, accelerometer
and UBC ends, step by step, and write ``calibration/<robot>.yaml``.

The robot hangs in a jig, trunk level, feet free. The steps, in order:

1. motors off: every joint rests where gravity leaves it (knees straight, hips near 90°);
2. each knee in turn is driven at the calibration voltage to both mechanical stops; the stop
   nearer the resting reading is the straight knee (180°), the other the bent stop (90°); the
   voltage that reached 180° gives the motor's direction; each stop is read again at half the
   voltage, and the two readings give the stop's with no push on it (:func:`unpushed`);
3. each hip in turn, with both knees held bent so that the free legs swing forward of
   vertical, is driven to both stops (54° and 126°): the one nearer the swung-forward reading
   is 126°, each stop read as a knee's;
4. foot switches read open in the jig, and closed once the robot stands (the jig is lowered,
   or a person puts RunBot down); the threshold sits halfway;
5. the accelerometer's zero is read at rest with the trunk level; its sensitivity comes from
   tilting the jig ±20° (the data sheet's where the jig cannot tilt), scaled so that V_AS
   changes ``v_as_per_ms2`` per m/s²;
6. the UBC servo's pulse widths at its two ends are typed by a person, who sees the servo go
   there (no sensor); unattended, the nominal ones are kept.

One step engine runs these steps for a person at a terminal and for a scripted
:class:`Responder` (``--auto`` on a jig the board can move, and the tests): each step says what
to do, waits while the responder watches the live reading, measures, shows the values against
the robot model (:mod:`runbot_hw.offline.calibrate_checks`) with a warning for each implausible
one, and lets the responder go on, redo the step or quit. Nothing is saved before the summary
is confirmed. A step that cannot give a value (a flat or saturated signal) can only be redone.
Motors never get more than the calibration voltage, and the board is put in safe-off when the
procedure ends, fails, or is interrupted.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from firmware_io.board import Board, Jig
from firmware_io.robot import JOINT_RANGE_DEG, UBC_RANGE_DEG, V_AS_AT_REST, V_AS_PER_MS2
from firmware_io.samples import FEET, JOINTS, PULSE_RANGE_US, RawCommand
from runbot_hw import __version__
from runbot_hw.errors import RunbotError
from runbot_hw.offline.calibrate_checks import (
    NAMES,
    UBC_ENDS,
    Measured,
    Model,
    Row,
    rows,
    stop_name,
    table,
)
from runbot_hw.yaml_files import write_yaml

SATURATED_V = 4.05
MIN_SPREAD_V = 0.2
MIN_FOOT_SPREAD_V = 0.5
MIN_UBC_SPREAD_US = 500.0
STILL_V = 0.02
"""A pot that moves less than this in half a second holds still (about 1°)."""

GO, REDO, QUIT, SAVE = "", "r", "q", "y"
"""The answers: Enter (go on, start, keep the value shown), r, q, y."""


class CalibrationRefused(RunbotError):
    """A step measured something implausible; the message says what to check."""


class CalibrationQuit(RunbotError):
    """The person quit; nothing was written."""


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


PUSH_MAX_V = 0.01
"""Half the push moves a joint on its stop by a few millivolts (about 3 mV on a simulated hip,
0.15°); one that moves more than this (about 0.5°) has left its stop."""
PUSH_NOISE_V = 0.004
"""Two steps of the converter: a half-push reading this much further past the stop is noise
on a stop that does not give; further than that, it is not a joint resting on its stop."""


def unpushed(pushed: float, half: float, other: float) -> tuple[float, bool]:
    """A stop's reading with no push on it, and whether it was taken so, from the readings
    pushed into it at the calibration voltage and at half of it (``other``: the other stop's
    pushed reading). A joint pushed into its stop goes a little past it, in proportion to the
    push (the stop gives; in the simulator about 0.2° at 0.6 V on a hip), so the pushed
    readings alone read the range that much short. Half the push moves the joint back towards
    the other stop, by at most :data:`PUSH_MAX_V` (more: the joint left its stop), and not
    further past it than :data:`PUSH_NOISE_V`; otherwise the pushed reading is kept."""
    back = (half - pushed) * (1.0 if other > pushed else -1.0)
    if not -PUSH_NOISE_V <= back <= PUSH_MAX_V:
        return pushed, False
    return 2.0 * half - pushed, True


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




def pulse_width(text: str) -> tuple[float | None, str | None]:
    """A typed pulse width in µs, or why it is not one."""
    try:
        value = float(text)
    except ValueError:
        return None, f"{text.strip()[:40]!r} is not a number of µs"
    lo, hi = PULSE_RANGE_US
    if not (math.isfinite(value) and lo <= value <= hi):
        return None, f"{text.strip()[:40]} µs is outside what an RC servo takes ({lo:g}–{hi:g})"
    return value, None


# -- the step engine ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Question:
    """What the procedure asks. ``keys`` are the answers it takes (GO is Enter); a ``value``
    question takes a typed line instead ('' keeps the value shown)."""

    kind: str
    """'ready' (before a step measures), 'review' (after it), 'value' (a number), 'save'."""
    step: str
    text: str
    keys: tuple[str, ...] = ()


def _nothing() -> None:
    pass


@dataclass(frozen=True)
class Step:
    """One step: what to do, the channels the live reading shows, the motor volts held while
    waiting (``pose``), what the jig does in the person's place (``prepare``), and the
    measurement: lines saying what it measured, or CalibrationRefused when it cannot give a
    value. ``ready``: ask before measuring (the UBC steps ask for values instead)."""

    key: str
    title: str
    instruction: str
    watch: tuple[str, ...]
    measure: Callable[[], list[str]]
    pose: Callable[[], dict[str, float]] = dict
    prepare: Callable[[], None] = _nothing
    ready: bool = True


class Responder(Protocol):
    """Who answers the steps: a person at a terminal, or a script."""

    person: bool
    """A person at the robot: can put it on its feet, type the UBC's pulse widths and accept a
    warning; a script can do none of these."""

    def announce(self, step: Step, number: int, total: int) -> None:
        """A step begins: say what to do."""

    def say(self, text: str) -> None:
        """A line of results, a warning, the summary."""

    def live(self, text: str) -> None:
        """The live reading while a step measures (redrawn in place on a terminal)."""

    def ask(self, question: Question, poll: Callable[[], str]) -> str:
        """The answer to ``question``; ``poll`` runs the board for one tick and returns the
        live reading, to be called while waiting."""


def _quiet(_text: str) -> None:
    pass


Script = Callable[[Question], "str | None"] | Mapping[str, Sequence[str]]


@dataclass
class Scripted:
    """Answers from a script, for ``--auto`` and the tests: ``answers`` maps
    ``'<step>/<kind>'`` (``'lknee/review'``, ``'summary/save'``) to the answers given there in
    turn, or is a function of the question (None: the default). The default is Enter at every
    question and y at the summary."""

    answers: Script = field(default_factory=dict)
    person: bool = False
    out: Callable[[str], None] = _quiet
    asked: list[tuple[Question, str]] = field(default_factory=list)
    """Every question in order, with the live reading shown while it waited."""
    last_live: str = ""
    _queues: dict[str, list[str]] = field(default_factory=dict, repr=False)

    def announce(self, step: Step, number: int, total: int) -> None:
        self.out(f"- {step.title}")

    def say(self, text: str) -> None:
        self.out(text)

    def live(self, text: str) -> None:
        self.last_live = text

    def ask(self, question: Question, poll: Callable[[], str]) -> str:
        self.last_live = poll()
        self.asked.append((question, self.last_live))
        if callable(self.answers):
            answer = self.answers(question)
        else:
            where = f"{question.step}/{question.kind}"
            queue = self._queues.setdefault(where, list(self.answers.get(where, ())))
            answer = queue.pop(0) if queue else None
        if answer is None:
            return SAVE if question.kind == "save" else GO
        return answer


@dataclass
class Procedure:
    """One calibration run on ``board``, its steps answered by ``responder``."""

    board: Board
    responder: Responder = field(default_factory=Scripted)
    rate_hz: float = 250.0
    drive_v: float = 0.6
    """The calibration voltage: the most any motor gets during calibration."""
    drive_s: float = 1.5
    settle_s: float = 2.0
    accel_sensitivity_v_per_ms2: float = 0.0306
    v_as_per_ms2: float = V_AS_PER_MS2
    v_as_at_rest: float = V_AS_AT_REST
    model: Model | None = None
    """What plausible values are; default: the board kind's (:meth:`Model.for_kind`)."""

    TILT_DEG = 20.0

    def __post_init__(self) -> None:
        self.expect: Model = self.model or Model.for_kind(
            self.board.calibration_kind, self.accel_sensitivity_v_per_ms2, self.v_as_at_rest)
        self.m = Measured()
        self._pose: dict[str, float] = {}
        self._pulse = self.board.ubc_zero_pulse_us
        self._watch: tuple[str, ...] = ()

    # -- the board --------------------------------------------------------------------------

    def _drive(self, volts: Mapping[str, float]) -> dict[str, float]:
        """Motor volts clamped to the calibration voltage."""
        limit = self.drive_v
        return {j: max(-limit, min(limit, volts.get(j, 0.0))) for j in JOINTS}

    def _tick(self, motor: Mapping[str, float]) -> Mapping[str, float]:
        sample = self.board.read()
        self.board.write(RawCommand(dict(motor), self._pulse))
        return sample.analog

    def _poll(self) -> str:
        """One tick holding the step's pose, while the responder waits: the live reading."""
        return self._live_text(self._tick(self._drive(self._pose)))

    def _hold(self, volts: Mapping[str, float], seconds: float) -> dict[str, float]:
        """Drive the motors (clamped), return the mean volts of the last fifth of the time;
        the live reading goes to the responder ten times a second of board time."""
        motor = self._drive(volts)
        ticks = max(5, round(seconds * self.rate_hz))
        every = max(1, round(self.rate_hz / 10))
        due = time.monotonic()
        tail: dict[str, list[float]] = {}
        for i in range(ticks):
            if not self.board.clocked:  # the board keeps no time of its own: keep the period
                due += 1.0 / self.rate_hz
                time.sleep(max(0.0, due - time.monotonic()))
            analog = self._tick(motor)
            if i % every == 0:
                self.responder.live(self._live_text(analog))
            if i >= ticks * 4 // 5:
                for name, v in analog.items():
                    tail.setdefault(name, []).append(v)
        return {name: statistics.fmean(vs) for name, vs in tail.items()}

    def _live_text(self, analog: Mapping[str, float]) -> str:
        """The watched channels in volts, with what they mean once calibrated."""
        parts = []
        for name in self._watch:
            if name == "ubc":
                parts.append(f"UBC at {self._pulse:.0f} µs")
                continue
            v = analog[name]
            text = f"{name} {v:+.3f} V"
            if name in self.m.joints:
                cal = self.m.joints[name]
                text += f" = {cal['offset_deg'] + cal['gain_deg_per_v'] * v:.1f}°"
            if name in self.m.feet:
                foot = self.m.feet[name]
                closed = (v < foot["threshold_v"]) == foot["contact_below"]
                text += " closed" if closed else " open"
            parts.append(text)
        return "   ".join(parts)

    @staticmethod
    def _check_channel(name: str, *readings: float) -> None:
        for v in readings:
            if abs(v) >= SATURATED_V:
                raise CalibrationRefused(
                    f"{name} reads {v:+.3f} V, at the converter's limit: the channel is "
                    "saturated (check the pot's supply and the input range)")

    # -- the engine -------------------------------------------------------------------------

    def _answer(self, question: Question) -> str:
        answer = self.responder.ask(question, self._poll)
        if answer == QUIT:
            raise CalibrationQuit(f"calibration quit at step '{question.step}'")
        return answer

    def _do(self, step: Step, number: int, total: int) -> None:
        """One step, redone until the responder goes on."""
        while True:
            self.responder.announce(step, number, total)
            self._watch = step.watch
            step.prepare()
            self._pose = step.pose()
            if step.ready:
                self._answer(Question("ready", step.key, "Enter: start   q: quit", (GO, QUIT)))
            blocked = None
            try:
                lines = step.measure()
            except CalibrationRefused as exc:
                lines, blocked = [], str(exc)
            if self._review(step, lines, blocked) != REDO:
                return

    def _review(self, step: Step, lines: list[str], blocked: str | None) -> str:
        """Show what the step measured against the model; ask to go on, redo or quit. A step
        that gave no value can only be redone: unattended, that is a refusal."""
        say = self.responder.say
        for line in lines:
            say(f"  {line}")
        found = [] if blocked else [row for row in self.rows() if row.step == step.key]
        for row in found:
            say(f"  {row.name}: {row.value}"
                + ("" if row.expected == "–" else f"   (expected {row.expected})"))
        for warning in [row.warning for row in found if row.warning] + [blocked]:
            if warning:
                say(f"  ! {warning}")
        if blocked is None:
            return self._answer(Question("review", step.key,
                                         "Enter: go on   r: redo the step   q: quit",
                                         (GO, REDO, QUIT)))
        answer = self._answer(Question("review", step.key, "r: redo the step   q: quit",
                                       (REDO, QUIT)))
        if answer != REDO:
            raise CalibrationRefused(blocked)
        return answer

    def rows(self) -> list[Row]:
        """Every value measured so far against the model."""
        return rows(self.m, self.expect)

    def run(self, robot: str, board_kind: str) -> dict[str, Any]:
        """All the steps, then the summary; the board ends in safe-off whatever happens.
        Returns the calibration (nothing is written here: see :meth:`confirm`)."""
        jig = self.board.jig_control()
        if jig is None and not self.responder.person:
            raise CalibrationRefused(
                "unattended, nobody can put RunBot on its feet for the foot switches: this "
                "board has no jig it can move (sim://?jig=1 has); calibrate from a terminal "
                "(without --auto)")
        steps = self.steps(jig)
        try:
            for number, step in enumerate(steps, 1):
                self._do(step, number, len(steps))
        finally:
            self._pose, self._pulse, self._watch = {}, self.board.ubc_zero_pulse_us, ()
            self.board.safe_off()
        self._summary()
        return self._data(robot, board_kind)

    def _summary(self) -> None:
        say, found = self.responder.say, self.rows()
        warnings = [row.warning for row in found if row.warning]
        say("")
        say(f"Summary (expected: the robot facts and {self.expect.name})"
            if self.expect.reference else "Summary (expected: the robot facts)")
        for line in table(found):
            say(f"  {line}")
        say(f"  {len(warnings)} warning{'' if len(warnings) == 1 else 's'}"
            + (" (marked !)" if warnings else ""))

    def confirm(self, target: str) -> None:
        """Ask whether to write ``target``; returns on yes, CalibrationQuit otherwise.
        Unattended, a calibration with warnings is refused: nobody accepted them."""
        warnings = [row for row in self.rows() if row.warning]
        if warnings and not self.responder.person:
            raise CalibrationRefused(
                f"{len(warnings)} implausible value(s) (marked ! in the summary), so {target} "
                "was not written: unattended, only a calibration without warnings is written; "
                "calibrate from a terminal to check and accept them")
        question = Question("save", "summary", f"y: write {target}   q: quit without writing",
                            (SAVE, QUIT))
        if self._answer(question) != SAVE:
            raise CalibrationQuit("calibration not confirmed")

    # -- the steps --------------------------------------------------------------------------

    def steps(self, jig: Jig | None) -> list[Step]:
        """The steps in order; the tilt step only where the jig can tilt the trunk."""
        out = [self._rest_step()]
        out += [self._joint_step(joint) for joint in ("lknee", "rknee", "lhip", "rhip")]
        out += [self._lifted_step(jig), self._standing_step(jig)]
        self.m.tilt = jig is not None
        if jig is not None:
            out.append(self._tilt_step(jig))
        out += [self._ubc_step(key) for key in UBC_ENDS]
        return out

    def _rest_step(self) -> Step:
        return Step("rest", "Hanging at rest, motors off",
                    "Hang RunBot in the jig: trunk level, both feet free of the ground, nothing "
                    "touching the legs. The motors are off: the legs hang where gravity leaves "
                    "them, knees straight, hips near vertical.", JOINTS, self._measure_rest)

    def _measure_rest(self) -> list[str]:
        rest = self._hold({}, self.settle_s)
        for j in JOINTS:
            self._check_channel(j, rest[j])
        self.m.rest = {j: rest[j] for j in JOINTS}
        return ["at rest: " + ", ".join(f"{j} {rest[j]:+.3f} V" for j in JOINTS)]

    def _knees(self, direction: float) -> dict[str, float]:
        """Both knees held toward the straight (+1) or the bent (-1) stop."""
        return {k: direction * self.drive_v * self.m.motors[k]["sign"] for k in ("lknee", "rknee")}

    def _joint_step(self, joint: str) -> Step:
        """A knee goes to its straight stop first, a hip to its back stop: each ends where a
        redo finds its joint hanging on the side its hint expects (a knee's is its rest, a
        hip's the forward swing)."""
        name, sign, knee = NAMES[joint], self.expect.sign(joint), joint.endswith("knee")
        volts = (sign or 1) * self.drive_v * (1 if knee else -1)
        if sign is None:
            order = (f"at {volts:+.2f} V to one of its stops, then at {-volts:+.2f} V to the "
                     f"other ({stop_name(joint, True)} is the one nearer where it hung)")
        else:
            order = (f"at {volts:+.2f} V to {stop_name(joint, knee)}, then at {-volts:+.2f} V "
                     f"to {stop_name(joint, not knee)}")
        order += ", each stop also at half the voltage (how far the push presses it past)"
        if knee:
            text = (f"The {name}'s motor drives it {order}; the other joints are off. Keep "
                    f"hands clear of the {name.split()[0]} leg.")
            pose: Callable[[], dict[str, float]] = dict
        else:
            text = (f"Both knees are held bent, so the free legs swing forward of vertical; "
                    f"then the {name}'s motor drives it {order}. Keep hands clear of the legs.")
            pose = lambda: self._knees(-1.0)  # noqa: E731
        return Step(joint, f"{name.capitalize()}: both stops", text, (joint,),
                    lambda: self._measure_joint(joint, volts), pose=pose)

    def _measure_joint(self, joint: str, volts: float) -> list[str]:
        """Both stops of one joint (``volts`` first, then the opposite), which is which from
        where it hangs, and its motor's sign."""
        knee, pose = joint.endswith("knee"), dict(self._pose)
        lines = []
        if knee:
            hint = self.m.rest[joint]
        else:  # knees bent: the free leg swings forward, nearer the 126° stop
            hint = self._settle(pose, joint)[joint]
            lines.append(f"knees bent, the {NAMES[joint]} hangs at {hint:+.3f} V")
        readings = []
        for v in (volts, -volts):
            pushed = self._hold({**pose, joint: v}, self.drive_s)[joint]
            readings.append((pushed, self._hold({**pose, joint: v / 2}, self.drive_s)[joint]))
        (first_pushed, first_half), (second_pushed, second_half) = readings
        self._check_channel(joint, first_pushed, second_pushed, hint)
        stops = [unpushed(first_pushed, first_half, second_pushed),
                 unpushed(second_pushed, second_half, first_pushed)]
        cal, first_upper = joint_map(joint, stops[0][0], stops[1][0], hint,
                                     180.0 if knee else 126.0)
        self.m.joints[joint] = cal
        self.m.motors[joint] = {"sign": (1 if volts > 0 else -1) * (1 if first_upper else -1),
                                "limit_v": 4.0}
        for v, (pushed, half), (stop, taken), upper in zip(
                (volts, -volts), readings, stops, (first_upper, not first_upper)):
            kept = (f"unpushed at {stop:+.3f} V" if taken else
                    "left at half the push: the pushed reading is kept")
            lines.append(f"at {v:+.2f} V: {pushed:+.3f} V, at {v / 2:+.2f} V: {half:+.3f} V; "
                         f"{stop_name(joint, upper)} {kept}")
        return lines

    def _settle(self, volts: Mapping[str, float], channel: str) -> dict[str, float]:
        """Hold ``volts`` for settle_s and on until ``channel`` is still (it moved less than
        STILL_V in half a second), at most four times as long: a leg let go from a stop
        swings for a few seconds before it hangs still."""
        reading = self._hold(volts, self.settle_s)
        for _ in range(round(6 * self.settle_s)):
            later = self._hold(volts, 0.5)
            if abs(later[channel] - reading[channel]) < STILL_V:
                return later
            reading = later
        return reading

    def _lifted_step(self, jig: Jig | None) -> Step:
        return Step("lifted", "Feet free, trunk level",
                    "RunBot hangs in the jig, trunk level, both feet free of the ground; the "
                    "knees are held straight. The foot switches read open, the accelerometer "
                    "its zero.", (*FEET, "accel"), self._measure_lifted,
                    pose=lambda: self._knees(1.0), prepare=jig.lift if jig else _nothing)

    def _measure_lifted(self) -> list[str]:
        lifted = self._hold(self._pose, self.settle_s)
        self._check_channel("accel", lifted["accel"])
        self.m.lifted = lifted
        return [f"feet free: lfoot {lifted['lfoot']:.2f} V, rfoot {lifted['rfoot']:.2f} V; "
                f"accel {lifted['accel']:+.3f} V"]

    def _standing_step(self, jig: Jig | None) -> Step:
        text = ("The jig lowers RunBot until both feet rest on the ground; the knees are held "
                "straight." if jig else "Lower RunBot in the jig until both feet rest flat on "
                "the ground, trunk still level; the knees are held straight.")
        return Step("standing", "Standing on both feet", text, FEET, self._measure_standing,
                    pose=lambda: self._knees(1.0), prepare=jig.stand if jig else _nothing)

    def _measure_standing(self) -> list[str]:
        standing = self._hold(self._pose, self.settle_s)
        feet = {foot: foot_switch(foot, self.m.lifted[foot], standing[foot]) for foot in FEET}
        self.m.standing, self.m.feet = standing, feet
        return [f"standing: {foot} {standing[foot]:.2f} V (free {self.m.lifted[foot]:.2f} V)"
                for foot in FEET]

    def _tilt_step(self, jig: Jig) -> Step:
        return Step("tilt", "Accelerometer at known tilts",
                    f"The jig lifts RunBot, tilts the trunk {self.TILT_DEG:g}° back, then "
                    f"{self.TILT_DEG:g}° forward, and levels it again: gravity along the "
                    "sensor's axis gives its sensitivity.", ("accel",),
                    lambda: self._measure_tilt(jig), prepare=jig.lift)

    def _measure_tilt(self, jig: Jig) -> list[str]:
        """Volts per m/s² along the sensor's axis, from tilting the jig ±20° (gravity is the
        known input), averaged long enough to beat the 2 mV converter steps."""
        readings = {}
        for pitch in (-self.TILT_DEG, self.TILT_DEG):
            jig.tilt(pitch)
            readings[pitch] = self._hold({}, 2 * self.settle_s)["accel"]
        jig.tilt(0.0)
        self._hold({}, 0.5)
        back, forward = readings[-self.TILT_DEG], readings[self.TILT_DEG]
        sensitivity = tilt_sensitivity(back, forward, self.TILT_DEG)
        if abs(sensitivity) < 0.2 * self.accel_sensitivity_v_per_ms2:
            raise CalibrationRefused(
                f"accel: tilting ±{self.TILT_DEG:g}° changed it by only "
                f"{abs(back - forward) * 1000:.0f} mV: is the accelerometer connected, and "
                "mounted along the walking direction?")
        self.m.sensitivity = sensitivity
        return [f"leaning back {back:+.4f} V, forward {forward:+.4f} V"]

    def _ubc_step(self, key: str) -> Step:
        angle, _nominal = UBC_ENDS[key]
        text = (f"Type the pulse width (µs) that puts the UBC at its {angle:g}° end and press "
                "Enter: the servo goes there. Adjust until the lever sits at that end; Enter on "
                "an empty line takes the value shown." if self.responder.person else
                f"The UBC has no sensor: unattended, the servo's nominal pulse width at its "
                f"{angle:g}° end is kept.")
        step = "ubc-min" if key == "pulse_us_at_min" else "ubc-max"
        return Step(step, f"UBC at its {angle:g}° end", text, ("ubc",),
                    lambda: self._measure_ubc(step, key), ready=False)

    def _measure_ubc(self, step: str, key: str) -> list[str]:
        """Pulse widths typed until one is taken; the servo goes to each one typed."""
        nominal = UBC_ENDS[key][1]
        value = self.m.ubc.get(key, nominal)
        while True:
            self._pulse = value
            answer = self._answer(Question(
                "value", step, f"pulse width in µs (Enter keeps {value:.0f})"))
            if not answer.strip():
                break
            typed, problem = pulse_width(answer)
            if typed is None:
                self.responder.say(f"  {problem}")
            else:
                value = typed
        self.m.ubc[key] = value
        other = self.m.ubc.get("pulse_us_at_min")
        if key == "pulse_us_at_max" and other is not None \
                and abs(value - other) < MIN_UBC_SPREAD_US:
            raise CalibrationRefused(f"the UBC's two ends are less than {MIN_UBC_SPREAD_US:g} µs "
                                     "apart: check the servo and the pulse widths entered")
        return []

    def _data(self, robot: str, board_kind: str) -> dict[str, Any]:
        """The calibration in its YAML layout."""
        m = self.m
        sensitivity = (m.sensitivity if m.sensitivity is not None
                       else self.accel_sensitivity_v_per_ms2)
        return {
            "version": 1,
            "robot": robot,
            "board": board_kind,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "software": f"runbot_hw {__version__}",
            "board_id": str(self.board.describe().get("board_id")
                            or f"{self.board.scheme}:{type(self.board).__name__}"),
            "notes": "runbot calibrate" + ("" if self.responder.person else " --auto"),
            "joints": {j: m.joints[j] for j in JOINTS},
            "feet": {foot: m.feet[foot] for foot in FEET},
            "accel": accel_map(m.lifted["accel"], sensitivity, self.v_as_per_ms2,
                               self.v_as_at_rest),
            "motors": {j: m.motors[j] for j in JOINTS},
            "ubc": {"min_deg": UBC_RANGE_DEG[0], "max_deg": UBC_RANGE_DEG[1],
                    "pulse_us_at_min": m.ubc["pulse_us_at_min"],
                    "pulse_us_at_max": m.ubc["pulse_us_at_max"]},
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
