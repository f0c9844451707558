"""``runbot sim identify``: the simulator's physical parameters fitted to a robot's own logs.

RunBot is a closed-loop reflexive walker: replaying a log's motor commands open-loop diverges
within a few steps, and even the right physics walks out of phase with the log. So each
candidate set of parameters is scored by running the simulator **closed-loop, with the log's
own controller** (its calibration, gait, IM, w and the UBC's start or held lean, all from the
log's metadata), wired as the log's calibration says (``HiddenRobot.from_calibration``, so
that the same calibration turns the simulator's volts into the same angles as the robot's),
on the log's floor, from the simulator's start pose; and by comparing the features of
:mod:`runbot_hw.experiment.identify_features` (phase-averaged gait cycles of every pot and of
a_AS, cadence, switch duty, step length and speed from the hip angles, a_AS's mean and spread,
the UBC's mean, how long it walked) of the simulated run with the log's.

Wired as the calibration says is not wired as the robot is: no calibration step measures a
motor's strength, and a pot calibrated against stops the motor pushes past reads its range a
little short. Small as they are (per cent), they decide how far the trained IM's error drives
the UBC; physics fitted without them makes up for them wrongly, and predicts slopes worse. So
identify fits them too (:data:`WIRING_RANGES`: ``<joint>_motor_scale``, ``<joint>_angle_scale``),
and the physics file carries them for the simulator to act on.

The cost of a candidate θ is the mean over the logs of Σ rᵢ², rᵢ = (feature of the simulated
run − feature of the log) / its scale (``identify_features.SCALES``; a waveform's points
weighted 1/√points), the simulated features averaged over ``seeds`` runs with the same seeds
for every candidate (common random numbers, so that candidates differ by their physics, not
their luck). The search minimises the same residuals with a soft-L1 loss beyond
:data:`ROBUST_SCALE`; the costs it reports are the plain sums of squares.

The search is scipy's trust-region least squares (``least_squares``, ``trf``) over
:data:`SEARCH` scaled to [0, 1], from robot 0's physics, with a Jacobian by forward differences
whose candidates run in parallel on the executor (a process pool or Ray). At the end robot 0's
physics and the optimum are scored again with ``seeds_final`` other seeds: the cost before and
after. Then the sensitivities: differences of the residuals in each
parameter at the optimum (J, the search's last Jacobian, its squares corrected for the noise
the seeds put into a difference), the residuals' noise Σ from the seed-to-seed spread there (one
log's run and the simulator's mean of ``seeds`` runs), and the Laplace approximation of the
posterior with a wide prior (half the search range, 1σ): covariance (JᵀΣ⁻¹J + P⁻¹)⁻¹, scaled
up by the median of rᵢ²/Σᵢ when the fit leaves the residuals larger than their noise. A
parameter whose 95 % interval is narrower than its search range is *determined* by the logs
(:data:`DETERMINED`); the others are not, and their fitted values mean little.
"""

from __future__ import annotations

import math
import re
import shlex
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_io.samples import JOINTS
from firmware_io.sim.physics import HIDDEN_RANGES, PARAMETERS, ROBOT0, Physics
from runbot_hw.errors import LogError
from runbot_hw.experiment.executors import Executor
from runbot_hw.experiment.identify_features import (
    Traces,
    features,
    mean_features,
    residuals,
)
from runbot_hw.json_limits import section
from runbot_hw.terminal import printable

DETERMINED = 0.5
"""A parameter is determined by the logs when its 95 % interval's half-width is below this
share of its search range: the interval is narrower than the range, the logs at least halve
what the prior allowed."""
ROBUST_SCALE = 2.0
"""Residuals beyond this count linearly in the search (soft L1), so that one feature the
model cannot match (a foot's bounce, say) does not decide the fit alone."""
WIRING_RANGES: dict[str, tuple[float, float]] = {
    **{f"{j}_motor_scale": (0.97, 1.03) for j in JOINTS},
    **{f"{j}_angle_scale": (0.99, 1.01) for j in JOINTS},
}
"""What the calibration leaves unknown of the wiring, and where it lies: each motor's
strength (servos of one type differ by a few per cent; the simulated robots' by ±3 %) and each
pot's true scale against the one calibrated (within 1 %: the stops' give under the motor)."""
FITTED = (*HIDDEN_RANGES, *WIRING_RANGES)
"""The parameters identify fits; the others stay robot 0's."""


def _search_range(name: str) -> tuple[float, float]:
    """Each hidden range widened by half its width either side, inside what the board takes:
    a real robot need not lie where the simulated ones are drawn."""
    lo, hi = {**HIDDEN_RANGES, **WIRING_RANGES}[name]
    p = PARAMETERS[name]
    return max(p.lo, lo - (hi - lo) / 2), min(p.hi, hi + (hi - lo) / 2)


SEARCH: dict[str, tuple[float, float]] = {name: _search_range(name) for name in FITTED}
METADATA_KEYS = ("calibration", "gait", "im_weights", "controller")


class NotAWalk(LogError):
    """A log too short a walk for the features (the robot fell at once, say): a property of
    the run, not of the file, so the command goes on with the other logs."""


@dataclass(frozen=True)
class LoggedRun:
    """One log: what the simulator needs to run it again, and the features it showed."""

    name: str
    metadata: dict[str, Any]
    """The log's calibration, gait, im_weights, controller (and learning) metadata."""
    rate_hz: float
    track: str
    slope: float | None
    lean_deg: float | None
    lean_from_m: float
    duration_s: float
    features: dict[str, np.ndarray]
    noise: float = 1.0
    irregularity: float = 1.0


@dataclass(frozen=True)
class Job:
    """One simulated run of one candidate, picklable for a worker."""

    run: LoggedRun
    physics: tuple[tuple[str, float], ...]
    seed: int
    duration_s: float


@dataclass(frozen=True)
class Settings:
    """How much the identification simulates (the command line's options)."""

    iterations: int = 8
    """Residual evaluations of the least-squares search at most (each new point also costs
    a Jacobian: one candidate per parameter)."""
    seeds: int = 2
    """Simulated runs per log and candidate during the search."""
    seeds_final: int = 3
    """Simulated runs per log for the final scores and the sensitivities."""
    sim_s: float = 10.0
    """Seconds simulated per log (the log's own length when shorter)."""
    step: float = 0.1
    """The forward differences' step, in units of the search range: large, so that it sees
    the parameter through the noise of a chaotic gait."""
    seed: int = 1
    """Where the seeds of the simulated runs start (each run's own seed follows from it)."""
    names: tuple[str, ...] = FITTED


@dataclass
class Result:
    """What the identification found: the fitted physics (unfitted parameters robot 0's),
    the cost with robot 0's physics and with the fit's, each parameter's value, interval,
    sensitivity and whether it is determined."""

    physics: Physics
    cost_robot0: float
    cost_fitted: float
    parameters: dict[str, dict[str, Any]]
    evaluations: int
    seconds: float
    history: list[float] = field(default_factory=list)
    """The cost of each point the search moved to or tried, in order."""
    features: dict[str, Any] = field(default_factory=dict)
    """Per log: the logged, robot 0's and the fitted features (for the plot)."""


# -- logs ------------------------------------------------------------------------------------

def _tick_decoder() -> Callable[[bytes], Any]:
    import msgspec

    from runbot_hw.recording.schemas import tick_struct

    wanted = {"t_ns": True, "sensors": {"angles_deg": True, "contact": True},
              "leg": {"stance": True}, "a_as": True, "ubc_deg": True}
    decoder: Callable[[bytes], Any] = msgspec.json.Decoder(
        tick_struct("IdentifyTick", wanted)).decode
    return decoder


def log_traces(ticks: Sequence[Any], rate_hz: float) -> Traces:
    """A log's calibrated signals (the tick messages' sensors, stance flip-flop, a_AS, UBC)."""
    def num(v: float | None) -> float:
        return math.nan if v is None else v

    joints = ("lhip", "lknee", "rhip", "rknee")
    return Traces(
        angles_deg=np.array([[num(t.sensors.angles_deg[j]) for j in joints] for t in ticks]),
        contact=np.array([[t.sensors.contact["left"], t.sensors.contact["right"]]
                          for t in ticks], dtype=bool),
        stance=np.array([[t.leg.stance["left"], t.leg.stance["right"]] for t in ticks],
                        dtype=bool),
        a_as=np.array([num(t.a_as) for t in ticks]),
        ubc_deg=np.array([num(t.ubc_deg) for t in ticks]), rate_hz=rate_hz)


def _rate(metadata: Mapping[str, Any], ticks: Sequence[Any], source: str) -> float:
    """The tick rate: the config's, which the ticks' own sample times must agree with (within
    10 %), or theirs alone when the config has none."""
    rate = section(metadata, "config").get("rate_hz")
    steps = np.diff([t.t_ns for t in ticks[:1000]])
    measured = float(1e9 / np.median(steps)) if len(steps) and np.median(steps) > 0 else None
    if isinstance(rate, int | float) and not isinstance(rate, bool) and 0 < rate <= 100_000:
        if measured is not None and abs(measured / rate - 1) > 0.1:
            raise LogError(f"{source}: config.rate_hz says {rate:g} Hz but the ticks' sample "
                           f"times are {measured:.4g} Hz apart")
        return float(rate)
    if measured is None:
        raise LogError(f"{source}: neither config.rate_hz nor the ticks' t_ns give the rate")
    return measured


FLOOR_RANGES = {"lean_deg": (0.0, 180.0), "lean_from_m": (0.0, 1000.0),
                "noise": (0.0, 100.0), "irregularity": (0.0, 10.0), "slope": (0.0, 30.0)}
"""What ``sim://`` accepts of each (firmware_io.sim.board), so that a log's claim outside it
is refused here, naming the log, rather than in a worker."""


def _floor_value(board: Mapping[str, Any], key: str, default: float | None,
                 source: str) -> float | None:
    value = board.get(key)
    if value is None:
        return default
    lo, hi = FLOOR_RANGES[key]
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    try:
        number = float(value) if ok else math.nan
    except OverflowError:
        number = math.nan
    if not (math.isfinite(number) and lo <= number <= hi):
        raise LogError(f"{source}: its board metadata says {key} = {str(value)[:40]!r}; the "
                       f"simulator takes a number in [{lo:g}, {hi:g}]")
    return number


def _floor(metadata: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The floor and the held lean a log ran on: a ``sim://`` log's own track, slope, lean,
    noise and roughness; any other board's a level floor (the protocol's). A value the
    simulator would not take is a :class:`LogError` naming the log."""
    from firmware_io.sim.tracks import TRACK_NAMES

    board = section(metadata, "board")
    if board.get("scheme") != "sim":
        return {"track": "level", "slope": None, "lean_deg": None, "lean_from_m": 0.0}
    track = str(board.get("track", "level"))
    slope = None
    ramp = re.fullmatch(r"ramp ([0-9]+(?:\.[0-9]+)?)°", track)
    if ramp:
        track, slope = "ramp", _floor_value({"slope": float(ramp.group(1))}, "slope", 0.0,
                                            source)
    elif track not in TRACK_NAMES:
        raise LogError(f"{source}: its board metadata names the track {track[:40]!r}; the "
                       f"simulator has {', '.join(TRACK_NAMES)} and ramps")
    out = {"track": track, "slope": slope,
           "lean_deg": _floor_value(board, "lean_deg", None, source),
           "lean_from_m": _floor_value(board, "lean_from_m", 0.0, source)}
    for key in ("noise", "irregularity"):
        if key in board:
            out[key] = _floor_value(board, key, 1.0, source)
    return out


def ubc_moves(metadata: Mapping[str, Any]) -> bool:
    """Whether the body controller moved the UBC during the log (w ≠ 0, or w learning): then
    the walk is not stationary, and its features depend on how long into it they are taken."""
    w = section(metadata, "controller").get("w")
    return "w_learning" in metadata or (isinstance(w, int | float) and w != 0)


def head(traces: Traces, seconds: float) -> Traces:
    """The first ``seconds`` of ``traces``."""
    n = round(seconds * traces.rate_hz)
    return Traces(traces.angles_deg[:n], traces.contact[:n], traces.stance[:n],
                  traces.a_as[:n], traces.ubc_deg[:n], traces.rate_hz)


def load_run(path: Path, span_s: float | None = None) -> tuple[LoggedRun, Traces]:
    """A log's run and its traces; :class:`LogError` naming the log when it cannot be used
    (not a complete runbot log, no controller settings in its metadata, too short a walk).
    A log whose UBC moved (:func:`ubc_moves`) has its features taken from its first
    ``span_s`` seconds, the span the simulator runs it for (``Settings.sim_s``), so that a
    lean still on its way is compared at the same time into the walk; a stationary walk's
    over the whole log, the better estimate."""
    from runbot_hw.offline.replay import pipeline_from_log
    from runbot_hw.recording.reader import read_log
    from runbot_hw.recording.schemas import TICK_TOPIC

    source = str(path)
    log = read_log(path, {TICK_TOPIC}, {TICK_TOPIC: _tick_decoder()}, strict=True)
    missing = [k for k in METADATA_KEYS if k not in log.metadata]
    if missing:
        raise LogError(f"{source}: log lacks metadata {', '.join(missing)}: the simulator "
                       "cannot run the robot's controller without it (a log of runbot run "
                       "or runbot sim has it)")
    pipeline_from_log(log, source)  # its settings, checked now rather than in a worker
    ticks = log.topic(TICK_TOPIC)
    rate = _rate(log.metadata, ticks, source)
    traces = log_traces(ticks, rate)
    span = span_s if span_s is not None and ubc_moves(log.metadata) \
        and len(ticks) / rate > span_s else None
    found = features(head(traces, span) if span is not None else traces)
    if found is None or not all(np.isfinite(v).all() for v in found.values()):
        read = (f"its first {span:g} s (--sim-s: its UBC moves, so only the span the "
                "simulator runs is compared)" if span is not None
                else f"{len(ticks) / rate:.1f} s of ticks")
        raise NotAWalk(f"{source}: {read}, not a walk of several gait cycles with finite "
                       "readings: identify needs walks (`runbot sim identify --protocol`)")
    md = {k: log.metadata[k] for k in (*METADATA_KEYS, "im_learning", "w_learning")
          if k in log.metadata}
    run = LoggedRun(name=path.name, metadata=md, rate_hz=rate, duration_s=len(ticks) / rate,
                    features=found, **_floor(log.metadata, source))
    return run, traces


def one_calibration(runs: Sequence[LoggedRun], paths: Sequence[Path]) -> None:
    """Refuse logs recorded with different calibrations (:class:`LogError` naming the log and
    the first value that differs): the motor and angle scales identify fits are the robot's
    against one calibration, and mean nothing across two. Compared as the controller reads
    them (:func:`parse_calibration`): the robot's name and free notes may differ."""
    from runbot_hw.controller.calibration import parse_calibration
    from runbot_hw.offline.replay import first_difference

    def values(run: LoggedRun, path: Path) -> dict[str, Any]:
        data = parse_calibration(run.metadata["calibration"], path).as_dict()
        return {k: v for k, v in data.items() if k != "robot"}

    first = values(runs[0], paths[0])
    for run, path in zip(runs[1:], paths[1:]):
        found = first_difference(first, values(run, path))
        if found is not None:
            raise LogError(f"{printable(str(path))}: recorded with another calibration than "
                           f"{printable(str(paths[0]))} ({found}); the motor and angle "
                           "scales identify fits hold for one calibration: give logs recorded "
                           "with one")


# -- simulating a candidate ------------------------------------------------------------------

def simulate(job: Job) -> dict[str, np.ndarray] | None:
    """Run one log's controller on the simulator with the job's physics: its features (None
    if it walked too little to have them)."""
    from firmware_io.sim.board import SimBoard
    from firmware_io.sim.hidden import HiddenRobot
    from runbot_hw.offline.replay import pipeline_from_log
    from runbot_hw.recording.reader import LogContents

    run = job.run
    pipeline = pipeline_from_log(LogContents(metadata=run.metadata), run.name)
    board = SimBoard(
        track=run.track, slope=run.slope, seed=job.seed, lean_deg=run.lean_deg,
        lean_from_m=run.lean_from_m, noise=run.noise, irregularity=run.irregularity,
        physics=ROBOT0.with_values(dict(job.physics)),
        hidden=HiddenRobot.from_calibration(run.metadata["calibration"]),
        rate_hz=run.rate_hz, ubc_zero_pulse_us=pipeline.calibration.ubc_zero_pulse_us)
    n = round(job.duration_s * run.rate_hz)
    angles, flags, signals = np.zeros((n, 4)), np.zeros((n, 4), dtype=bool), np.zeros((n, 2))
    step, state, ticks = pipeline.step, pipeline.initial_state(), 0
    with board:
        while ticks < n and not board.done:
            rec, state = step(board.read(), state)
            board.write(rec.command)
            angles[ticks] = rec.frame.angles_deg
            flags[ticks] = (*rec.frame.contact, *rec.leg.stance)
            signals[ticks] = (rec.a_as, rec.ubc_deg)
            ticks += 1
    traces = Traces(angles[:ticks], flags[:ticks, :2], flags[:ticks, 2:], signals[:ticks, 0],
                    signals[:ticks, 1], run.rate_hz)
    return features(traces, job.duration_s)


@dataclass
class Score:
    """One candidate's cost, its residuals (seeds averaged) and each seed's residuals."""

    cost: float
    residuals: np.ndarray
    per_seed: list[np.ndarray]
    features: list[dict[str, np.ndarray] | None]
    """Per log, the seeds' mean features."""


def score(runs: Sequence[LoggedRun], candidates: Sequence[Mapping[str, float]],
          seeds: Sequence[int], sim_s: float, executor: Executor) -> list[Score]:
    """Every candidate's :class:`Score`, all their simulations spread over ``executor``."""
    jobs = [Job(run, tuple(c.items()), seed, min(run.duration_s, sim_s))
            for c in candidates for run in runs for seed in seeds]
    found = iter(list(executor.map(simulate, jobs)))
    scores = []
    for _ in candidates:
        parts, means = [], []
        per_seed: list[list[np.ndarray]] = [[] for _ in seeds]
        for run in runs:
            each = [next(found) for _ in seeds]
            mean = mean_features(each)
            means.append(mean)
            parts.append(residuals(mean, run.features))
            for i, f in enumerate(each):
                per_seed[i].append(residuals(f, run.features))
        r = np.concatenate(parts)
        scores.append(Score(float(np.sum(r * r)) / len(runs), r,
                            [np.concatenate(p) for p in per_seed], means))
    return scores


# -- the search ------------------------------------------------------------------------------

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Space:
    """The search's unit box: x in [0, 1] per parameter, across its :data:`SEARCH` range."""

    names: tuple[str, ...]

    @property
    def lo(self) -> np.ndarray:
        return np.array([SEARCH[n][0] for n in self.names])

    @property
    def width(self) -> np.ndarray:
        return np.array([SEARCH[n][1] - SEARCH[n][0] for n in self.names])

    def values(self, x: Sequence[float] | np.ndarray) -> dict[str, float]:
        """The parameters at ``x``, to 6 significant digits (robot 0's own at its point)."""
        clipped = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        return {n: float(f"{v:.6g}") for n, v in zip(self.names, self.lo + clipped * self.width)}

    def unit(self, physics: Physics) -> np.ndarray:
        return (np.array([getattr(physics, n) for n in self.names]) - self.lo) / self.width


class Search:
    """The residual function of the runs and its Jacobian by forward differences, each batch of
    candidates simulated in parallel; every candidate scored is remembered (scipy asks for the
    residuals of a point and then for its Jacobian)."""

    def __init__(self, runs: Sequence[LoggedRun], space: Space, settings: Settings,
                 executor: Executor, progress: Progress | None, total: int) -> None:
        self.runs, self.space, self.settings, self.executor = runs, space, settings, executor
        self.seeds = [settings.seed * 1000 + i for i in range(settings.seeds)]
        self.progress, self.total = progress, total
        self.scored: dict[bytes, Score] = {}
        self.history: list[float] = []

    def scores(self, xs: Sequence[np.ndarray]) -> list[Score]:
        todo = [x for x in xs if x.tobytes() not in self.scored]
        fresh = score(self.runs, [self.space.values(x) for x in todo], self.seeds,
                      self.settings.sim_s, self.executor)
        self.scored.update({x.tobytes(): s for x, s in zip(todo, fresh)})
        if self.progress and todo:
            self.progress("identify", min(len(self.scored), self.total), self.total)
        return [self.scored[x.tobytes()] for x in xs]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        (s,) = self.scores([np.asarray(x, dtype=float)])
        self.history.append(s.cost)
        return s.residuals / math.sqrt(len(self.runs))

    def steps(self, x: np.ndarray) -> np.ndarray:
        """Each parameter's step, toward the inside of the box."""
        h = self.settings.step
        return np.where(x + h <= 1.0, h, -h)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        steps = self.steps(x)
        points = [x] + [x + np.eye(len(x))[i] * steps[i] for i in range(len(x))]
        at, *moved = self.scores(points)
        return np.column_stack([(m.residuals - at.residuals) / h
                                for m, h in zip(moved, steps)]) / math.sqrt(len(self.runs))


def search(runs: Sequence[LoggedRun], space: Space, settings: Settings, executor: Executor,
           progress: Progress | None = None, total: int = 0) -> tuple[np.ndarray, np.ndarray,
                                                                      Search]:
    """Trust-region least squares (scipy's ``least_squares``, method ``trf``, inside the box)
    from robot 0's physics: (the optimum, the Jacobian there, the search's record)."""
    from scipy.optimize import least_squares

    s = Search(runs, space, settings, executor, progress, total or settings.iterations)
    result = least_squares(s.residuals, space.unit(ROBOT0), jac=s.jacobian, bounds=(0.0, 1.0),
                           method="trf", max_nfev=settings.iterations, x_scale=1.0,
                           loss="soft_l1", f_scale=ROBUST_SCALE, ftol=1e-3, xtol=1e-3)
    return np.asarray(result.x), np.asarray(result.jac), s


def sensitivities(space: Space, x: np.ndarray, jac: np.ndarray, at: Score,
                  settings: Settings, n_runs: int) -> dict[str, dict[str, Any]]:
    """Per parameter: how much the residuals move with it (per 10 % of its search range),
    and its 95 % interval from the Laplace approximation (module docstring). The squared
    differences are corrected for the seeds' noise in them, which alone would make every
    parameter look determined."""
    j = jac * math.sqrt(n_runs)
    spread = np.std(np.array(at.per_seed), axis=0, ddof=1) if len(at.per_seed) > 1 \
        else np.ones_like(at.residuals)
    spread = np.maximum(spread, 0.05)
    noise = spread ** 2 * (1.0 + 1.0 / settings.seeds)  # one log's run, the seeds' mean
    fisher = j.T @ (j / noise[:, None])
    h = settings.step
    fisher[np.diag_indices_from(fisher)] -= np.sum(2 * spread[:, None] ** 2
                                                   / (settings.seeds * h * h) / noise[:, None],
                                                   axis=0)
    vals, vecs = np.linalg.eigh(fisher)
    fisher = (vecs * np.maximum(vals, 0.0)) @ vecs.T
    misfit = max(1.0, float(np.median(at.residuals ** 2 / noise)))
    cov = np.linalg.inv(fisher + np.eye(len(space.names)) / 0.5 ** 2) * misfit
    half = 1.96 * np.sqrt(np.diag(cov))
    values = space.values(x)
    out = {}
    for i, name in enumerate(space.names):
        width = float(space.width[i])
        out[name] = {
            "value": values[name], "robot0": getattr(ROBOT0, name),
            "unit": PARAMETERS[name].unit, "search": list(SEARCH[name]),
            "ci95": [values[name] - half[i] * width, values[name] + half[i] * width],
            "sensitivity": float(0.1 * np.linalg.norm(j[:, i])),
            "determined": bool(half[i] < DETERMINED)}
    return out


def identify(runs: Sequence[LoggedRun], settings: Settings, executor: Executor,
             progress: Progress | None = None) -> Result:
    """Fit the physical parameters ``settings.names`` to the logged runs (module docstring):
    the search, then robot 0's and the fit's cost with the final seeds, the sensitivities."""
    t0 = time.monotonic()
    space = Space(settings.names)
    n = len(space.names)
    total = (n + 2) * settings.iterations + 2
    x, jac, s = search(runs, space, settings, executor, progress, total)
    final = [settings.seed * 1000 + 500 + i for i in range(settings.seeds_final)]
    base, at = score(runs, [{}, space.values(x)], final, settings.sim_s, executor)
    if progress:
        progress("identify", total, total)
    parameters = sensitivities(space, x, jac, at, settings, len(runs))
    physics = ROBOT0.with_values(space.values(x))
    feats = {run.name: {"logged": run.features, "robot0": base.features[i],
                        "fitted": at.features[i]} for i, run in enumerate(runs)}
    return Result(physics, base.cost, at.cost, parameters, len(s.scored) + 2,
                  time.monotonic() - t0, s.history, feats)


# -- what it writes --------------------------------------------------------------------------

def report(result: Result, logs: Sequence[Path], settings: Settings) -> dict[str, Any]:
    """Everything identify found, for ``--report`` (JSON)."""
    return {
        "logs": [str(p) for p in logs], "cost_robot0": result.cost_robot0,
        "cost_fitted": result.cost_fitted, "parameters": result.parameters,
        "physics": result.physics.as_dict(), "evaluations": result.evaluations,
        "seconds": result.seconds, "history": result.history,
        "settings": {k: getattr(settings, k) for k in
                     ("iterations", "seeds", "seeds_final", "sim_s", "step", "seed")},
        "features": {name: {k: {f: v.tolist() for f, v in feats.items()} if feats else None
                            for k, feats in runs.items()}
                     for name, runs in result.features.items()},
    }


def write_physics(result: Result, path: Path, logs: Sequence[Path]) -> None:
    """The fitted physics as a ``sim://?physics=`` file: every parameter by name."""
    from runbot_hw.yaml_files import write_yaml

    loose = [n for n, p in result.parameters.items() if not p["determined"]]
    header = (f"Physical parameters fitted by runbot sim identify to {len(logs)} log(s): "
              f"{', '.join(printable(p.name) for p in logs)}\n"
              f"cost {result.cost_robot0:.1f} with robot 0's physics, "
              f"{result.cost_fitted:.1f} fitted; fitted: {', '.join(result.parameters)}; "
              "the others are robot 0's\n"
              f"not determined by these logs: {', '.join(loose) or 'none'}\n"
              "the *_motor_scale and *_angle_scale values hold for the calibration these logs "
              "were recorded with; run it with that one:\n"
              f"runbot sim --physics {printable(path.name)} --calibration ROBOT.yaml")
    write_yaml(path, result.physics.as_dict(), header)


def plot_identify(result: Result, path: Path) -> Path:
    """Each log's phase-averaged gait cycle of every pot and of a_AS: logged, robot 0's
    physics and the fitted physics, the same controller on the same floor."""
    from runbot_hw.experiment.identify_features import PHASES, WAVES
    from runbot_hw.offline.plots import pyplot, save_figure

    plt = pyplot()
    names = list(result.features)
    fig, axes = plt.subplots(len(names), len(WAVES), figsize=(3.2 * len(WAVES),
                                                             2.3 * len(names) + 0.8),
                             squeeze=False)
    phase = np.arange(PHASES) / PHASES
    styles = (("logged", "black", "-"), ("robot0", "grey", "--"), ("fitted", "tab:red", "-"))
    for i, (row, name) in enumerate(zip(axes, names), 1):
        ubc = float(result.features[name]["logged"]["ubc_mean"][0])
        for ax, wave in zip(row, WAVES):
            for key, colour, line in styles:
                feats = result.features[name][key]
                if feats is not None:
                    ax.plot(phase, feats[f"wave_{wave}"], color=colour, ls=line, label=key)
            ax.set_title(f"log {i} (UBC {ubc:.0f}°): {wave}", fontsize=7)
            ax.tick_params(labelsize=6)
    axes[0][0].legend(fontsize=6)
    for ax in axes[-1]:
        ax.set_xlabel("gait cycle (left touch-down to the next)", fontsize=7)
    fig.suptitle(f"runbot sim identify: cost {result.cost_robot0:.1f} with robot 0's physics, "
                 f"{result.cost_fitted:.1f} fitted\nlogs: "
                 + ", ".join(f"{i} {n}" for i, n in enumerate(names, 1)), fontsize=7)
    return save_figure(fig, path)


# -- the recording protocol ------------------------------------------------------------------

@dataclass(frozen=True)
class ProtocolRun:
    what: str
    lean_deg: float | None
    duration_s: float
    w: float = 0.0


PROTOCOL = (
    ProtocolRun("the UBC at its zero", None, 30.0),
    ProtocolRun("the UBC held back, at 30°", 30.0, 20.0),
    ProtocolRun("the UBC held forward, at 90°", 90.0, 20.0),
    ProtocolRun("the UBC held far forward, at 120°", 120.0, 20.0),
)
"""What identify needs: level-floor walks at w = 0, the UBC at its zero and held at three
leans (which move the trunk's balance as a slope does, and so show the trunk's centre of mass
and the UBC's lever): 90 s of walking."""


def protocol_commands(board: str | None = None) -> list[str]:
    """The commands that record :data:`PROTOCOL`: on ``board`` with ``runbot run``, or on a
    simulated robot (``sim://?robot=N``) with ``runbot sim``."""
    robot = re.fullmatch(r"sim://\?robot=(\d+)", board or "")
    lines = []
    for i, run in enumerate(PROTOCOL, 1):
        lean = f" --ubc-start-deg {run.lean_deg:g}" if run.lean_deg is not None else ""
        if robot:
            lines.append(f"runbot sim --robot {robot.group(1)} --calibration robot.yaml "
                         f"--w {run.w:g}{lean} --duration {run.duration_s:g} --seed {i} "
                         "--log-dir logs/identify")
        else:
            lines.append(f"runbot run --board {shlex.quote(board) if board else 'URL'} "
                         f"--calibration robot.yaml --w {run.w:g}"
                         f"{lean} --duration {run.duration_s:g} --no-socket "
                         "--log-dir logs/identify")
    return lines


def calibrate_command(board: str | None = None) -> str:
    robot = re.fullmatch(r"sim://\?robot=(\d+)", board or "")
    if robot:  # the simulated jig moves itself
        return f"runbot calibrate --board 'sim://?robot={robot.group(1)}&jig=1' --auto " \
            "-o robot.yaml"
    return f"runbot calibrate --board {shlex.quote(board) if board else 'URL'} -o robot.yaml"


def protocol_text(board: str | None = None) -> str:
    """``runbot sim identify --protocol``: the recording protocol, with its commands."""
    total = sum(r.duration_s for r in PROTOCOL)
    at = " at w = 0" if all(r.w == 0 for r in PROTOCOL) else ""
    lines = [f"Recording protocol for runbot sim identify: {len(PROTOCOL)} walks on a level "
             f"floor{at}, {total:g} s of walking (a few minutes with setting up).",
             "Let the robot go as always (a small push); the first 2 s of each walk are not "
             "used. A walk that ends in a fall is used up to the fall.", "",
             "mkdir -p logs  (the log folder's parent must exist)",
             "0. calibrate the robot, once (in the jig):", f"   {calibrate_command(board)}"]
    for i, (run, command) in enumerate(zip(PROTOCOL, protocol_commands(board)), 1):
        lines += [f"{i}. {run.duration_s:g} s, {run.what}:", f"   {command}"]
    lines += ["", "then fit the simulator to them and try it:",
              "   runbot sim identify logs/identify/*.mcap -o robot-physics.yaml "
              "--plot identify.png",
              "   runbot sim --physics robot-physics.yaml --calibration robot.yaml --track 1 "
              "--w 0.05"]
    return "\n".join(lines)
