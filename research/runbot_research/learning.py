"""Learning w across trials and the steepest ramp each controller climbs (beyond the paper):
``runbot experiment learn-w`` and ``runbot experiment steepest``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runbot_hw.controller.stages.ico import DEFAULTS as ICO_DEFAULTS
from runbot_hw.experiment.executors import Executor
from runbot_hw.experiment.paper import TrialSpec, run_all, run_spec
from runbot_hw.offline.plots import save_figure


@dataclass(frozen=True)
class LearnWSpec:
    """One learning sequence: ``trials`` trials in a row on one track, each from the w the
    previous ones learned (picklable, so tracks run side by side)."""

    config: str | None
    track: str
    trials: int
    seed: int = 0
    w0: float = 0.0
    mu: float = ICO_DEFAULTS.mu
    tau_s: float = ICO_DEFAULTS.tau_s
    w_max: float = ICO_DEFAULTS.w_max
    lead_s: float = ICO_DEFAULTS.lead_s
    im: str | None = None
    duration_s: float = 60.0
    slope_deg: float | None = None
    """The slope of ``track="ramp"``."""
    level_check: bool = True
    log_dir: str | None = None
    """If given, every trial is logged there (its w in the log's metadata)."""


def learn_w(spec: LearnWSpec,
            progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """ICO learning of w across trials (stages.ico); trial k runs with seed ``seed + k``.
    Then the learned w walks 60 s on the level: where the UBC goes (``level``)."""
    from runbot_hw.controller.stages.ico import IcoSettings, ico_update, reflex

    settings = IcoSettings(spec.mu, spec.tau_s, spec.lead_s, spec.w_max)
    w, rows = spec.w0, []
    for k in range(spec.trials):
        r = run_spec(TrialSpec(spec.config, spec.track, spec.seed + k, w, spec.duration_s,
                               im=spec.im, x1_tau_s=settings.tau_s,
                               x1_lead_s=settings.lead_s,
                               slope_deg=spec.slope_deg, log_dir=spec.log_dir))
        w_after = ico_update(w, r["x1"], reflex(r["fell"], r["fall_direction"]), settings)
        rows.append({"trial": k + 1, "seed": spec.seed + k, "w": w, "log": r["log"],
                     "reached_end": r["reached_end"],
                     "section": "G" if r["reached_end"] else r["section"], "fell": r["fell"],
                     "fall_direction": r["fall_direction"], "x1": r["x1"], "w_after": w_after})
        w = w_after
        if progress:
            progress(f"learn-w track {spec.track}", k + 1, spec.trials)
    result = {"track": spec.track, "mu": spec.mu, "tau_s": spec.tau_s, "lead_s": spec.lead_s,
              "w_max": spec.w_max,
              "w0": spec.w0, "trials": rows, "w_learned": w}
    if not spec.level_check:
        return result
    level = run_spec(TrialSpec(spec.config, "level", spec.seed + spec.trials, w, 60.0,
                               im=spec.im))
    ubc = level["ubc_deg"]
    return {**result, "level": {"w": w, "fell": level["fell"], "ubc_deg_start": ubc[0],
                      "ubc_deg_min": min(ubc), "ubc_deg_max": max(ubc),
                      "ubc_deg_last_10s": sum(ubc[-500:]) / len(ubc[-500:])}}


# -- the steepest ramp (beyond the paper) ---------------------------------------------------

ONLINE_IM_RATE = 0.002
"""The online IM's rate in ``steepest``: the config's default, slow enough to keep a slope's
error (docs/experiments.md, the online IM)."""


def steepest(config_path: str | None, slopes: list[float], ws: list[float], runs: int,
             executor: Executor, learn_trials: int = 8, im: str | None = None,
             progress: Callable[[str, int, int], None] | None = None,
             first_seed: int = 0) -> dict[str, Any]:
    """Success on a ramp per slope: each fixed w (0 included), and the w that ICO learned on
    that ramp from w = 0 in ``learn_trials`` trials (seeds 1000 + first_seed on), and the IM
    learning online at the best fixed w > 0, ``runs`` trials each (seeds first_seed on).
    ``steepest``: per controller, the steepest slope climbed in ≥ 80 %."""
    seeds = range(first_seed, first_seed + runs)
    fixed = [TrialSpec(config_path, "ramp", seed, w, 60.0, im=im, slope_deg=slope)
             for slope in slopes for w in ws for seed in seeds]
    results = run_all(fixed, executor, "steepest: fixed w", progress)
    rows: list[dict[str, Any]] = [{"controller": f"w = {w:g}", "slope_deg": slope,
             "success": sum(r["reached_end"] for r in results
                            if r["w"] == w and r["slope"] == slope) / runs}
            for slope in slopes for w in ws]
    sequences = [LearnWSpec(config_path, "ramp", learn_trials, 1000 + first_seed, im=im,
                            slope_deg=slope,
                            level_check=False) for slope in slopes]
    learned = list(executor.map(learn_w, sequences))
    checks = [TrialSpec(config_path, "ramp", seed, seq["w_learned"], 60.0, im=im,
                        slope_deg=slope)
              for slope, seq in zip(slopes, learned, strict=True) for seed in seeds]
    check_results = run_all(checks, executor, "steepest: learned w", progress)
    for i, (slope, seq) in enumerate(zip(slopes, learned, strict=True)):
        cell = check_results[i * runs:(i + 1) * runs]
        rows.append({"controller": "learned w", "slope_deg": slope, "w": seq["w_learned"],
                     "falls_learning": sum(t["fell"] for t in seq["trials"]),
                     "success": sum(r["reached_end"] for r in cell) / runs})
    positive = [w for w in ws if w > 0]
    if positive:  # the online IM at the fixed w that did best over all slopes
        w_best = max(positive, key=lambda w: sum(r["success"] for r in rows
                                                 if r["controller"] == f"w = {w:g}"))
        online = [TrialSpec(config_path, "ramp", seed, w_best, 60.0, im=im, slope_deg=slope,
                            learn_im_rate=ONLINE_IM_RATE)
                  for slope in slopes for seed in seeds]
        online_results = run_all(online, executor, "steepest: online IM", progress)
        for i, slope in enumerate(slopes):
            cell = online_results[i * runs:(i + 1) * runs]
            rows.append({"controller": f"online IM, w = {w_best:g}", "slope_deg": slope,
                         "success": sum(r["reached_end"] for r in cell) / runs})
    best: dict[str, float | None] = {}
    for row in rows:
        if row["success"] >= 0.8:
            best[row["controller"]] = max(best.get(row["controller"]) or 0.0, row["slope_deg"])
        else:
            best.setdefault(row["controller"], None)
    return {"slopes": slopes, "ws": ws, "runs": runs, "rows": rows, "steepest": best}


def plot_steepest(result: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for controller in dict.fromkeys(r["controller"] for r in result["rows"]):
        rows = [r for r in result["rows"] if r["controller"] == controller]
        ax.plot([r["slope_deg"] for r in rows], [100 * r["success"] for r in rows], "o-",
                label=controller)
    ax.axhline(80, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("ramp slope (°)")
    ax.set_ylabel(f"reached G (% of {result['runs']})")
    ax.set_title("The steepest ramp, per controller (simulated RunBot)")
    ax.legend()
    return save_figure(fig, path)
