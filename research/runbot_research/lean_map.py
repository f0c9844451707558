"""``runbot experiment lean-map`` (beyond the paper): the body controller's prediction error
against a held UBC lean, on ramps of a few slopes.

Each trial walks a ramp (part I level, then one constant slope) at w = 0 with the UBC held at
one angle from the start, and averages a_AS − a_IM (what eq. (2) integrates) over the
steady stretch :data:`STEADY_M` up the ramp. On each slope the UBC would settle where its line
crosses zero, and the line's slope there is the loop's restoring gain: a line that rises
with the lean would run the UBC to its front end. The paper's Fig. 10 gives two such
settling points (63° at 1.3°, 122° at 2.6°); docs/experiments.md, "Why no w is too large",
reads the simulator's map against them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from firmware_io.sim.board import UBC_ZERO_DEG
from firmware_io.sim.tracks import RAMP, track
from runbot_hw.experiment.executors import Executor
from runbot_hw.experiment.paper import TrialSpec, run_all, trial_of
from runbot_hw.offline.plots import save_figure

STEADY_M = (0.4, 1.2)
"""Where on the ramp the steady means are taken (m up it): past the first steps' slowing."""
SLOPES = (0.0, 1.3, 2.6)
"""The level, and the slopes of Fig. 10's two tracks (#5 and #4)."""
LEANS = (25.0, 40.0, 70.0, 85.0, 100.0, 115.0, 130.0, 145.0, 157.0)
"""Held UBC angles besides its zero, across the UBC's range (19–157.4°)."""
PAPER_SETTLED = {1.3: 63.0, 2.6: 122.0}
"""Fig. 10: where the paper's UBC settled, i.e. where its error was zero, per slope."""
STEADY_MEANS = {"speed_mps": "steady_speed_mps", "error": "steady_error", "a_as": "steady_a_as",
                "a_im": "steady_a_im", "pitch_deg": "steady_pitch_deg"}
"""Each steady measure of a trial and its row's key: the mean over the runs that got there."""


def ramp_trial(spec: TrialSpec) -> dict[str, Any]:
    """One ramp trial: its outcome, and speed, error and its terms over STEADY_M."""
    result = trial_of(spec)
    s, o = result.series, result.outcome
    assert spec.slope_deg is not None
    start = track(RAMP, spec.slope_deg).parts[0][1]
    pos = np.asarray(s.track_pos_m)
    inside = np.flatnonzero((pos >= start + STEADY_M[0]) & (pos <= start + STEADY_M[1]))
    steady: dict[str, float] | None = None
    if len(inside) > 1 and pos[-1] > start + STEADY_M[1]:
        i, j = inside[0], inside[-1]
        a_as, a_im = np.asarray(s.a_as[i:j + 1]), np.asarray(s.a_im[i:j + 1])
        steady = {"speed_mps": float((pos[j] - pos[i]) / (s.t_s[j] - s.t_s[i])),
                  "error": float((a_as - a_im).mean()), "a_as": float(a_as.mean()),
                  "a_im": float(a_im.mean()), "pitch_deg": float(np.mean(s.pitch_deg[i:j + 1]))}
    return {"reached_end": o.reached_end, "fell": o.fell,
            "fall_m_up_ramp": round(o.distance_m - start, 2) if o.fell else None,
            "steady": steady}


def steady_row(results: list[dict[str, Any]], slope: float, lean: float | None
               ) -> dict[str, Any]:
    """The runs of one slope and lean (None: the UBC at its zero), summed up."""
    steady = [r["steady"] for r in results if r["steady"] is not None]
    means = {key: float(np.mean([x[name] for x in steady])) if steady else None
             for name, key in STEADY_MEANS.items()}
    return {"slope_deg": slope, "lean_deg": lean, "runs": len(results),
            "reached": sum(r["reached_end"] for r in results), **means,
            "steady_runs": len(steady),
            "falls_m_up_ramp": sorted(r["fall_m_up_ramp"] for r in results if r["fell"])}


def lean_map(config: str | None, slopes: Sequence[float], leans: Sequence[float], runs: int,
             executor: Executor, im: str | None = None,
             progress: Callable[[str, int, int], None] | None = None, first_seed: int = 0,
             board: tuple[tuple[str, Any], ...] = (), calibration: str | None = None,
             on_row: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Every slope with the UBC at its zero and at each lean, ``runs`` seeds each
    (``first_seed``, ``first_seed`` + 1, …); ``board`` and ``calibration`` as a
    :class:`TrialSpec`'s; ``on_row`` sees each row as it is done."""
    rows = []
    for lean in [None, *leans]:
        for slope in slopes:
            specs = [TrialSpec(config, RAMP, seed, 0.0, 40.0, slope_deg=slope, lean_deg=lean,
                               im=im, calibration=calibration, board=board)
                     for seed in range(first_seed, first_seed + runs)]
            label = f"slope {slope:g}°, UBC {'zero' if lean is None else f'{lean:g}°'}"
            rows.append(steady_row(run_all(specs, executor, label, progress, fn=ramp_trial),
                                   slope, lean))
            if on_row:
                on_row(rows[-1])
    return {"runs": runs, "rows": rows,
            "settles_deg": {f"{slope:g}": settles(rows, slope) for slope in slopes},
            "paper_settled_deg": {f"{k:g}": v for k, v in PAPER_SETTLED.items()}}


def line(rows: list[dict[str, Any]], slope: float) -> list[tuple[float, float]]:
    """(lean, mean error) of one slope's rows that had a steady stretch, by lean."""
    return sorted((UBC_ZERO_DEG if r["lean_deg"] is None else r["lean_deg"], r["steady_error"])
                  for r in rows if r["slope_deg"] == slope and r["steady_error"] is not None)


def settles(rows: list[dict[str, Any]], slope: float) -> float | None:
    """Where the slope's line first falls through zero as the lean grows (linear between
    the two leans around it): where the UBC would settle; None when it never does."""
    points = line(rows, slope)
    for (x0, e0), (x1, e1) in pairwise(points):
        if e0 > 0.0 >= e1:
            return x0 + (x1 - x0) * e0 / (e0 - e1)
    return None


def draw(ax: Any, rows: list[dict[str, Any]]) -> None:
    """The map on one axes: a line per slope, the paper's settling points as squares."""
    for slope in dict.fromkeys(r["slope_deg"] for r in rows):
        points = line(rows, slope)
        drawn, = ax.plot([x for x, _ in points], [e for _, e in points], marker="o",
                         label=f"{slope:g}° ramp")
        if slope in PAPER_SETTLED:
            ax.plot([PAPER_SETTLED[slope]], [0.0], "s", color=drawn.get_color(), ms=8, mec="k")
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.axvline(UBC_ZERO_DEG, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("UBC held at (deg); dotted: its zero")
    ax.set_ylabel("mean prediction error a_AS − a_IM")
    ax.set_title("against the lean (squares: the paper's UBC settled)")
    ax.legend(fontsize=8)


def plot(result: dict[str, Any], path: Path) -> Path:
    from runbot_hw.offline.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    draw(ax, result["rows"])
    fig.suptitle(f"Lean map: w = 0, the UBC held, {STEADY_M[0]:g}–{STEADY_M[1]:g} m up each "
                 f"ramp, {result['runs']} runs each")
    return save_figure(fig, path)
