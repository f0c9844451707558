"""What ``runbot sim identify`` compares between a logged run and a simulated one: features of
the traces that survive phase drift.

A reflexive walker's steps are chaotic: two runs of the same robot, or the robot and a
simulator that matches it, drift apart in phase within a few steps, so their traces cannot be
compared tick by tick. What stays is each run's statistics, computed the same way from the
log's calibrated signals and from the simulator's (both through the log's calibration):

- ``wave_<joint>`` and ``wave_a_as``: the phase-averaged gait cycle of each joint angle and of
  a_AS, :data:`PHASES` points from one left touch-down (the leg network's stance flip-flop) to
  the next;
- ``cadence``: touch-downs (either foot) per second; ``duty``: the share of time each foot's
  switch is closed, both feet averaged; ``double``: the share with both closed; ``chatter``:
  switch closings per touch-down (a foot that bounces or slides closes it more than once);
- ``step``: the step length from the hips at each touch-down and the leg's length
  (2·L·sin(Δ/2) with Δ the angle between the thighs), and ``speed`` = step × cadence;
- ``a_as_mean``, ``a_as_std``: the accelerometer neuron's mean and spread; ``ubc_mean``: the
  UBC's mean angle (it moves when w > 0);
- ``walked``: the share of the run the robot walked before it fell (1 for a log).

Each feature is divided by its :data:`SCALES` (about its spread from one 10 s run to another of
the same robot), so a residual of 1 is a difference the noise of one run could make.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

PHASES = 20
"""Points per phase-averaged gait cycle."""
LEG_M = 0.23
"""Hip axis to sole with the knee straight (the model's standing hip height)."""
SETTLE_S = 2.0
"""The start a run's features leave out: the push the robot is let go with, and the first
steps from its start pose."""
MIN_CYCLES = 3
JOINT_NAMES = ("lhip", "lknee", "rhip", "rknee")
WAVES = (*JOINT_NAMES, "a_as")
SCALES: dict[str, float] = {
    "wave_angle": 1.0, "wave_a_as": 0.01, "cadence": 0.05, "duty": 0.01, "double": 0.01,
    "chatter": 0.5, "step": 0.003, "speed": 0.01, "a_as_mean": 0.004, "a_as_std": 0.004,
    "ubc_mean": 1.0, "walked": 0.05,
}
"""What a residual of 1 is, per feature, in its unit (°, a_AS, steps/s, share, m, m/s)."""
SCALARS = ("cadence", "duty", "double", "chatter", "step", "speed", "a_as_mean", "a_as_std",
           "ubc_mean", "walked")
FAILED_RESIDUAL = 10.0
"""Each residual of a run whose simulation fell before it walked :data:`MIN_CYCLES` cycles."""


@dataclass
class Traces:
    """One run's calibrated signals, one row per tick."""

    angles_deg: np.ndarray
    """(ticks, 4): lhip, lknee, rhip, rknee."""
    contact: np.ndarray
    """(ticks, 2) booleans: the foot switches through the calibration."""
    stance: np.ndarray
    """(ticks, 2) booleans: the leg network's ground-contact flip-flop."""
    a_as: np.ndarray
    ubc_deg: np.ndarray
    rate_hz: float


def rises(flags: np.ndarray) -> np.ndarray:
    """Indices where a boolean series turns true."""
    f = flags.astype(np.int8)
    return np.flatnonzero(np.diff(f) > 0) + 1


def _waves(signals: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(signals, PHASES): each signal's mean over the cycles between successive starts."""
    phase = np.arange(PHASES) / PHASES
    at = np.concatenate([np.round(a + (b - a) * phase).astype(int)
                         for a, b in itertools.pairwise(starts)])
    return signals[at].reshape(len(starts) - 1, PHASES, -1).mean(axis=0).T


def features(tr: Traces, duration_s: float | None = None) -> dict[str, np.ndarray] | None:
    """The run's features (each an array), or None when it walked too little to have them.
    ``duration_s`` is how long the run was meant to be (for ``walked``; default its own)."""
    skip = round(SETTLE_S * tr.rate_hz)
    ticks = len(tr.a_as)
    meant = ticks if duration_s is None else round(duration_s * tr.rate_hz)
    window = slice(skip, ticks)
    stance, contact = tr.stance[window], tr.contact[window]
    left, right = rises(stance[:, 0]), rises(stance[:, 1])
    if len(left) < MIN_CYCLES + 1:
        return None
    seconds = (ticks - skip) / tr.rate_hz
    downs = np.sort(np.concatenate([left, right]))
    angles = tr.angles_deg[window]
    spread = np.radians(np.abs(angles[downs, 0] - angles[downs, 2]))
    step = float(np.mean(2.0 * LEG_M * np.sin(spread / 2.0)))
    cadence = len(downs) / seconds
    signals = np.column_stack([angles, tr.a_as[window]])
    waves = _waves(signals, left)
    closings = len(rises(contact[:, 0])) + len(rises(contact[:, 1]))
    out = {f"wave_{name}": waves[i] for i, name in enumerate(WAVES)}
    a_as = tr.a_as[window]
    out.update({
        "cadence": cadence, "duty": float(contact.mean()),
        "double": float(np.mean(contact[:, 0] & contact[:, 1])),
        "chatter": closings / max(1, len(downs)), "step": step, "speed": step * cadence,
        "a_as_mean": float(a_as.mean()), "a_as_std": float(a_as.std()),
        "ubc_mean": float(tr.ubc_deg[window].mean()),
        "walked": min(1.0, ticks / max(1, meant)),
    })
    return {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in out.items()}


def scale_of(name: str) -> float:
    if name == "wave_a_as":
        return SCALES["wave_a_as"]
    return SCALES["wave_angle"] if name.startswith("wave_") else SCALES[name]


FEATURE_NAMES = (*(f"wave_{n}" for n in WAVES), *SCALARS)
N_RESIDUALS = len(WAVES) * PHASES + len(SCALARS)


def residuals(sim: dict[str, np.ndarray] | None,
              logged: dict[str, np.ndarray]) -> np.ndarray:
    """(simulated − logged) / scale for every feature, a waveform's points each weighted
    1/√PHASES so that a whole waveform counts as much as one scalar feature."""
    if sim is None:
        return np.full(N_RESIDUALS, FAILED_RESIDUAL)
    parts = []
    for name in FEATURE_NAMES:
        weight = 1.0 / math.sqrt(PHASES) if name.startswith("wave_") else 1.0
        parts.append(weight * (sim[name] - logged[name]) / scale_of(name))
    return np.concatenate(parts)


def mean_features(runs: list[dict[str, np.ndarray] | None]
                  ) -> dict[str, np.ndarray] | None:
    """The mean of several seeds' features of one run; a seed that fell before it had
    features counts in ``walked`` only. None when none of them walked."""
    walking = [f for f in runs if f is not None]
    if not walking:
        return None
    out = {k: np.mean([f[k] for f in walking], axis=0) for k in walking[0]}
    out["walked"] = np.atleast_1d(np.mean([f["walked"][0] if f is not None else 0.0
                                           for f in runs]))
    return out
