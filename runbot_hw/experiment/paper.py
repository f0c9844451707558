"""The paper's experiments on the simulated RunBot.

- ``training_walks``: level-floor walks with the UBC fixed at zero, logged, to train the IM.
- ``exp1`` (Fig. 8): for each track and w, the section where each run falls (or G).
- ``exp2`` (Fig. 10): mean ± std of the UBC angle over track position, and its equilibrium
  in part IV.

Trials run through an :class:`Executor`; :class:`ProcessExecutor` spreads them over local
cores, :class:`RayExecutor` over a Ray cluster (``--cluster``) with the same ``map``.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_io.sim.tracks import SECTIONS, Track, track
from runbot_hw.config.run_config import load_config
from runbot_hw.experiment.executors import Executor, ProcessExecutor
from runbot_hw.offline.plots import save_figure
from runbot_hw.output_files import replacing
from runbot_hw.provenance import csv_header

if TYPE_CHECKING:
    from runbot_hw.offline.im_training import Dataset

OUTCOME_ORDER = ("I", "II", *SECTIONS, "G")


@dataclass(frozen=True)
class TrialSpec:
    """One trial, picklable for a worker process."""

    config: str | None
    track: str
    seed: int
    w: float
    duration_s: float = 60.0
    im: str | None = None
    log_dir: str | None = None
    lean_deg: float | None = None
    lean_from_m: float = 0.0
    x1_tau_s: float | None = None
    """If given, the result carries ICO's predictive signal (stages.ico) ``x1_lead_s`` before
    the trial's end."""
    x1_lead_s: float = 0.0
    slope_deg: float | None = None
    """The slope of ``track="ramp"``."""
    learn_im_rate: float | None = None
    """If given, the IM learns online at this rate, gated (stages.internal_model.IMLearning)."""
    calibration: str | None = None
    """A calibration file instead of the config's (the fit's accelerometer chain)."""
    board: tuple[tuple[str, Any], ...] = ()
    """More ``sim://`` options, (name, value) pairs: the fit's physical parameters."""


_pipelines: dict[tuple[Any, ...], Any] = {}


def config_of(spec: TrialSpec) -> Any:
    """The trial's config: the spec's file (or the shipped one) with its IM, log folder and
    calibration."""
    config = load_config(Path(spec.config) if spec.config else None)
    if spec.im:
        config = config.replace(im=Path(spec.im))
    if spec.log_dir:
        config = config.replace(log_dir=Path(spec.log_dir))
    if spec.calibration:
        config = config.replace(calibration=Path(spec.calibration))
    return config


def trial_of(spec: TrialSpec, config: Any = None) -> Any:
    """Run one trial (``config``: ``config_of(spec)`` when None); its whole
    ``trial.TrialResult``, every series tick by tick."""
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.experiment.trial import run_trial

    if config is None:
        config = config_of(spec)
    key = (spec.config, spec.im, spec.calibration)
    if key not in _pipelines:
        _pipelines[key] = build_pipeline(config)
    pipeline = _pipelines[key].with_w(spec.w)
    if spec.learn_im_rate is not None:
        from dataclasses import replace

        from runbot_hw.controller.stages.internal_model import IMLearning

        pipeline = replace(pipeline, im_learning=IMLearning(rate=spec.learn_im_rate))
    options: dict[str, Any] = {"lean_deg": spec.lean_deg, "lean_from_m": spec.lean_from_m} \
        if spec.lean_deg is not None else {}
    if spec.slope_deg is not None:
        options["slope"] = spec.slope_deg
    options.update(spec.board)
    return run_trial(config, track=spec.track, seed=spec.seed, duration_s=spec.duration_s,
                     log=spec.log_dir is not None, pipeline=pipeline, board_options=options)


def run_spec(spec: TrialSpec) -> dict[str, Any]:
    """Run one trial; returns the outcome plus the UBC angle over track position."""
    config = config_of(spec)
    result = trial_of(spec, config)
    s = result.series
    step = 5  # every 20 ms is plenty for Fig. 10
    extra = {}
    if spec.x1_tau_s is not None:
        from runbot_hw.controller.stages.ico import predictive_signal

        extra["x1"] = predictive_signal(s.a_as, s.a_im, 1.0 / config.rate_hz, spec.x1_tau_s,
                                        spec.x1_lead_s)
    return {
        **result.outcome.as_dict(), "track": spec.track, "seed": spec.seed, "w": spec.w,
        "slope": spec.slope_deg, "log": str(result.log) if result.log else None,
        "pos_m": s.track_pos_m[::step], "ubc_deg": s.ubc_deg[::step], **extra,
    }


def run_all(specs: Sequence[Any], executor: Executor, label: str,
            progress: Callable[[str, int, int], None] | None = None,
            fn: Callable[[Any], dict[str, Any]] = run_spec) -> list[dict[str, Any]]:
    """``fn`` (a trial by default) of every spec over ``executor``, in order, with progress."""
    results = []
    for i, r in enumerate(executor.map(fn, specs), 1):
        results.append(r)
        if progress:
            progress(label, i, len(specs))
    return results


# -- training walks -------------------------------------------------------------------------

def training_walks(config_path: str | None, seeds: Iterable[int], duration_s: float,
                   log_dir: Path, executor: Executor,
                   progress: Callable[[str, int, int], None] | None = None,
                   calibration: str | None = None, board: tuple[tuple[str, Any], ...] = ()
                   ) -> list[Path]:
    """Level walks at w = 0 (UBC fixed at zero), each logged, for ``runbot train-im``."""
    return [Path(r["log"]) for r in walk_results(config_path, seeds, duration_s, log_dir,
                                                 executor, progress, calibration, board)]


def walk_results(config_path: str | None, seeds: Iterable[int], duration_s: float,
                 log_dir: Path, executor: Executor,
                 progress: Callable[[str, int, int], None] | None = None,
                 calibration: str | None = None, board: tuple[tuple[str, Any], ...] = ()
                 ) -> list[dict[str, Any]]:
    """The training walks' full results (outcome, log path), for the fit's gait measures."""
    specs = [TrialSpec(config_path, "level", s, 0.0, duration_s, log_dir=str(log_dir),
                       calibration=calibration, board=board) for s in seeds]
    return run_all(specs, executor, "training walks", progress)


# -- Fig. 4 ---------------------------------------------------------------------------------

FIG4_INPUTS = ("motor", "sensors", "both")
FIG4_PATTERNS = 6000
"""Patterns drawn from the walks for Fig. 4's incremental training: one update per pattern
costs about 15 µs here, so 1500 epochs of 6000 take about 2.5 minutes per input set."""


@dataclass(frozen=True, eq=False)
class Fig4Spec:
    """One input set's training for Fig. 4, a job for the executor: the patterns travel with
    it, so a cluster's node needs no access to the logs."""

    data: Dataset
    inputs: str
    epochs: int
    method: str
    restarts: int
    max_patterns: int | None
    seed: int = 0


def _fig4_one(spec: Fig4Spec) -> dict[str, Any]:
    from runbot_hw.offline.im_training import train

    r = train(spec.data, inputs=spec.inputs, method=spec.method, epochs=spec.epochs,
              restarts=spec.restarts, max_patterns=spec.max_patterns, held_out_curve=True,
              seed=spec.seed)
    return {"inputs": spec.inputs, "train_mse": r.train_mse, "test_mse": r.test_mse,
            "curve": r.curve, "test_curve": r.test_curve}


def fig4(logs: list[Path], epochs: int = 1500, restarts: int = 1, method: str = "incremental",
         max_patterns: int | None = FIG4_PATTERNS, executor: Executor | None = None,
         progress: Callable[[str, int, int], None] | None = None, seed: int = 0
         ) -> tuple[list[dict[str, Any]], dict[str, list[float]], dict[str, list[float]]]:
    """Train the IM on each input set: (rows of train/held-out MSE, training curves,
    held-out curves).

    The default is the paper's method, incremental backpropagation for 1500 epochs: the
    order of the input sets is a matter of how far training went (the joint angles learn
    slowly and pass the motor neurons after a few hundred epochs; docs/experiments.md), so a
    shorter or a batch run does not show the paper's Fig. 4. The three input sets train in
    parallel over ``executor``."""
    from runbot_hw.offline.im_training import load_dataset

    data = load_dataset(logs)
    specs = [Fig4Spec(data, inputs, epochs, method, restarts,
                      max_patterns if method == "incremental" else None, seed)
             for inputs in FIG4_INPUTS]
    results = run_all(specs, executor or ProcessExecutor(1), "Fig. 4", progress, _fig4_one)
    rows = [{k: r[k] for k in ("inputs", "train_mse", "test_mse")} for r in results]
    return (rows, {r["inputs"]: r["curve"] for r in results},
            {r["inputs"]: r["test_curve"] for r in results})


# -- experiment 1 ---------------------------------------------------------------------------

def exp1(config_path: str | None, tracks: list[str], ws: list[float], runs: int,
         executor: Executor, im: str | None = None, duration_s: float = 60.0,
         progress: Callable[[str, int, int], None] | None = None,
         calibration: str | None = None, board: tuple[tuple[str, Any], ...] = (),
         first_seed: int = 0) -> dict[str, Any]:
    """Fig. 8: the outcome section of ``runs`` trials per track and w (seeds ``first_seed``
    on)."""
    table: dict[str, Any] = {"tracks": tracks, "w": ws, "runs": runs, "first_seed": first_seed,
                             "cells": []}
    for t in tracks:
        specs = [TrialSpec(config_path, t, seed, w, duration_s, im=im, calibration=calibration,
                           board=board)
                 for w in ws for seed in range(first_seed, first_seed + runs)]
        results = run_all(specs, executor, f"exp1 track {t}", progress)
        for w in ws:
            cell = [r for r in results if r["w"] == w]
            counts = Counter(r["section"] if r["fell"] or r["reached_end"] else "walking"
                             for r in cell)
            reached = sum(r["reached_end"] for r in cell)
            table["cells"].append({
                "track": t, "w": w,
                "counts": {k: counts.get(k, 0) for k in (*OUTCOME_ORDER, "walking")},
                "success": reached / len(cell),
                "success_95": success_interval(reached, len(cell)),
                "fell_forward": sum(r["fall_direction"] == "forward" for r in cell),
            })
    return table


def success_interval(successes: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson's score interval for a success rate of ``successes`` in ``runs``: what the true
    rate may be, given 20 runs (60 % of 20 is 39–78 %). It stays inside 0–1 and is not empty
    at 0 or 20 of 20, where the normal approximation is."""
    if not 0 <= successes <= runs or runs < 1:
        raise ValueError(f"success_interval: {successes} successes in {runs} runs")
    z = statistics.NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / runs
    centre = (p + z * z / (2 * runs)) / (1 + z * z / runs)
    half = z / (1 + z * z / runs) * math.sqrt(p * (1 - p) / runs + z * z / (4 * runs * runs))
    return max(0.0, centre - half), min(1.0, centre + half)


def write_exp1_csv(table: dict[str, Any], path: Path) -> None:
    import csv

    with replacing(path) as partial, partial.open("w", newline="", encoding="utf-8") as f:
        f.write(csv_header())
        out = csv.writer(f)
        out.writerow(["track", "w", "success", "success_low_95", "success_high_95",
                      *OUTCOME_ORDER, "walking", "fell_forward"])
        for c in table["cells"]:
            out.writerow([c["track"], c["w"], c["success"], *c["success_95"],
                          *(c["counts"][k] for k in (*OUTCOME_ORDER, "walking")),
                          c["fell_forward"]])


def plot_exp1(table: dict[str, Any], path: Path) -> Path:
    from runbot_hw.offline.plots import pyplot

    plt = pyplot()
    tracks = table["tracks"]
    fig, axes = plt.subplots(1, len(tracks), figsize=(6 * len(tracks), 4.5), squeeze=False)
    # a qualitative palette: neighbouring sections must not look alike
    colours = plt.get_cmap("tab10")(np.arange(len(OUTCOME_ORDER)) % 10)
    for ax, t in zip(axes[0], tracks):
        cells = [c for c in table["cells"] if c["track"] == t]
        labels = [f"{c['w']:g}" for c in cells]
        bottom = np.zeros(len(cells))
        for k, colour in zip(OUTCOME_ORDER, colours):
            vals = np.array([c["counts"][k] for c in cells], dtype=float)
            if vals.any():
                ax.bar(labels, vals, bottom=bottom, color=colour, label=k,
                       edgecolor="black" if k == "G" else None)
                bottom += vals
        ax.set_title(f"track #{t}: section of fall, G = reached the end")
        ax.set_xlabel("w")
        ax.set_ylabel(f"runs (of {table['runs']})")
        ax.yaxis.get_major_locator().set_params(integer=True)
        ax.legend(title="section", fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  borderaxespad=0)
    fig.suptitle("Experiment 1 (Fig. 8) on the simulated RunBot")
    return save_figure(fig, path)


# -- experiment 2 ---------------------------------------------------------------------------

EXP2_SETTINGS = (("4", 0.1), ("5", 0.05))
"""The paper's Exp. 2: track #4 (2.6°) with w = 0.1, track #5 (1.3°) with w = 0.05."""


def exp2(config_path: str | None, settings: list[tuple[str, float]], runs: int,
         executor: Executor, im: str | None = None,
         progress: Callable[[str, int, int], None] | None = None,
         calibration: str | None = None, board: tuple[tuple[str, Any], ...] = (),
         duration_s: float = 60.0, first_seed: int = 0) -> dict[str, Any]:
    """Fig. 10: mean ± std (n − 1) of the UBC angle over track position, successful runs;
    each curve's ``equilibrium_part_iv_deg`` is the mean from 0.3 m into part IV on."""
    out: dict[str, Any] = {"runs": runs, "first_seed": first_seed, "curves": []}
    for t, w in settings:
        specs = [TrialSpec(config_path, t, seed, w, duration_s, im=im, calibration=calibration,
                           board=board) for seed in range(first_seed, first_seed + runs)]
        results = run_all(specs, executor, f"exp2 track {t} w={w:g}", progress)
        out["curves"].append({"track": t, "w": w, **ubc_curve(results, track(t))})
    return out


def ubc_curve(results: list[dict[str, Any]], tr: Track) -> dict[str, Any]:
    """The UBC angle over position on track ``tr`` of the runs that reached its end: n, the
    2 cm grid, mean and std (n − 1), the equilibrium (the mean from 0.3 m into part IV on),
    the spread of the runs' own equilibria (std, n − 1) and the mean on the level from 1 m to
    the end of part I."""
    grid = np.arange(0.0, tr.end_m, 0.02)
    good = [r for r in results if r["reached_end"]]
    curves = np.array([np.interp(grid, r["pos_m"], r["ubc_deg"]) for r in good]) \
        if good else np.zeros((0, len(grid)))
    mean = curves.mean(axis=0) if len(good) else np.full(len(grid), np.nan)
    std = curves.std(axis=0, ddof=1) if len(good) > 1 else np.zeros(len(grid))
    iv_start = sum(length for _, length, _ in tr.parts[:3])
    part4 = (grid >= iv_start + 0.3) & (grid < tr.end_m)
    level = (grid >= 1.0) & (grid < tr.parts[0][1])
    each = curves[:, part4].mean(axis=1)
    return {
        "n": len(good), "pos_m": grid.tolist(), "mean_deg": mean.tolist(),
        "std_deg": std.tolist(),
        "equilibrium_part_iv_deg": float(np.nanmean(mean[part4])) if good else None,
        "equilibrium_runs_std_deg": float(np.std(each, ddof=1)) if len(good) > 1 else None,
        "level_mean_deg": float(np.nanmean(mean[level])) if good else None,
    }


MIN_RUNS_FOR_BAND = 5
"""Fig. 10 draws a ±1 std band only for settings with at least this many successful runs."""


def plot_exp2(result: dict[str, Any], path: Path) -> Path:
    from runbot_hw.offline.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for c in result["curves"]:
        if not c["n"]:
            continue
        pos, mean, std = (np.array(c[k]) for k in ("pos_m", "mean_deg", "std_deg"))
        label = f"track #{c['track']}, w = {c['w']:g}, n = {c['n']}"
        (line,) = ax.plot(pos, mean, label=label)
        if c["n"] >= MIN_RUNS_FOR_BAND:  # a spread of fewer runs says little
            ax.fill_between(pos, mean - std, mean + std, alpha=0.25, color=line.get_color())
    for x, name in ((0.0, "I"), (2.14, "II"), (2.94, "III"), (3.74, "IV")):
        ax.axvline(x, color="grey", lw=0.5, ls="--")
        ax.annotate(name, (x, 1.0), xycoords=("data", "axes fraction"), xytext=(2, 2),
                    textcoords="offset points", fontsize=9)
    ax.axhline(54.5, color="black", lw=0.6, ls=":", label="UBC zero (54.5°)")
    ax.set_xlabel("position along the track (m) — not time")
    ax.set_ylabel("UBC angle (deg), mean ± std")
    ax.set_title("Experiment 2 (Fig. 10): UBC equilibrium on the simulated RunBot", pad=16)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.text(0.01, 0.01, f"x: track position of the robot; bands ±1 std where n ≥ "
             f"{MIN_RUNS_FOR_BAND} runs reached G", fontsize=7, color="dimgrey")
    return save_figure(fig, path)


# -- Fig. 9 ---------------------------------------------------------------------------------

def fig9(config_path: str | None, png: Path, log_dir: Path, seed: int = 0,
         w: float = 0.05) -> dict[str, Any]:
    """Fig. 9: one logged walk on track #1, replayed and drawn (a_AS and a_IM, their
    difference, N_UBC, sections marked), with the numbers the paper's text gives of it."""
    from runbot_hw.daemon.assembly import build_pipeline
    from runbot_hw.experiment.trial import run_trial
    from runbot_hw.offline.plots import plot_replay
    from runbot_hw.offline.replay import replay

    config = load_config(Path(config_path) if config_path else None).replace(log_dir=log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    trial = run_trial(config, track="1", seed=seed, duration_s=60.0,
                      pipeline=build_pipeline(config).with_w(w))
    assert trial.log is not None
    result, _pipeline, _log = replay(trial.log, with_truth=True)
    rate = config.rate_hz
    plot_replay(result, png, rate, f"Fig. 9 (sim): track #1, w = {w:g}, seed {seed}: "
                f"{trial.outcome.verdict()}")
    recs, sections = result.records, result.sections
    level = [i for i, s in enumerate(sections) if s == "I"]
    slope = [i for i, s in enumerate(sections) if s not in ("I", "G")]
    late = level[len(level) // 2:]
    return {
        **trial.outcome.as_dict(), "seed": seed, "w": w, "log": str(trial.log),
        "identical_on_replay": result.identical,
        "part_i_s": len(level) / rate,
        "n_ubc_late_part_i": float(np.mean([recs[i].n_ubc for i in late])) if late else None,
        "error_positive_on_slope": float(np.mean([recs[i].a_as > recs[i].a_im
                                                  for i in slope])) if slope else None,
    }
