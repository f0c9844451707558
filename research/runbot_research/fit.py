"""``runbot experiment fit``: score physical parameter sets of the simulated RunBot against the
paper's numbers, so the simulator is fitted to published data rather than tuned by hand.

One candidate is a set of :data:`PARAMETERS` values. Scoring it runs, on the process pool:

1. level walks at w = 0 on ``sim://`` with the candidate's physics and a calibration with its
   accelerometer chain: the gait's speed and cadence;
2. the IM trained on those walks for each input set by the shipped IM's recipe (the paper's
   incremental backprop, 12-3-1 tanh; ten 40 s walks, 6000 patterns, two seeds, output bias
   centred): the MSE of "both", and Fig. 4's order (a cheaper IM, six 20 s walks and one seed,
   leans more than the recipe's and misleads the Exp. 2 term);
3. Exp. 1 on tracks #1 and #2 at the paper's w grid with the IM just trained: success rates
   and where w = 0 falls (``w0_runs`` runs at w = 0, ``runs`` at the others);
4. Exp. 2 on tracks #4 and #5 at the paper's w with the same IM: the UBC's equilibrium in
   part IV.

The loss is the sum of the :func:`loss_terms`, each scaled so that 1 is the edge of its
acceptance band (the paper's number with the tolerance a reproduction is allowed). Every
candidate's parameters, measures, terms and loss are appended as one JSON line to ``fit.jsonl``
as soon as it is scored: an interrupted fit loses at most the candidate in progress, and a
rerun with the same folder skips what is already there.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_io.robot import V_AS_AT_REST, V_AS_PER_MS2
from firmware_io.sim.physics import PARAMETERS as PHYSICS
from runbot_hw.errors import ConfigError, RunbotError
from runbot_hw.experiment.executors import Executor
from runbot_hw.experiment.paper import EXP2_SETTINGS, exp1, exp2, walk_results
from runbot_hw.offline.plots import save_figure


def success_by_cell(cells: Iterable[dict[str, Any]]) -> dict[str, float]:
    """Exp. 1's success rate per cell, keyed ``"track/w"`` (the fit's and the candidate
    check's measure)."""
    return {f"{c['track']}/{c['w']:g}": c["success"] for c in cells}


def w0_sections(cells: Iterable[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Where w = 0 fell, per track: each outcome that occurred and how often."""
    return {c["track"]: {k: n for k, n in c["counts"].items() if n}
            for c in cells if c["w"] == 0.0}


@dataclass(frozen=True)
class Parameter:
    """One physical parameter the fit may move: its range, its default and why it is there."""

    name: str
    unit: str
    lo: float
    hi: float
    default: float
    where: str
    """``board``: a ``sim://`` option; ``calibration``: the accelerometer chain's scale."""
    source: str


SEARCH_RANGES: dict[str, tuple[float, float]] = {
    "accel_bw_hz": (0.5, 1600.0), "pitch_damping": (0.0, 0.05),
    "trunk_com_x_m": (-0.02, 0.06), "trunk_com_z_m": (-0.02, 0.05),
    "hip_gear_nm": (0.2, 1.5), "hip_damping_nms": (0.01, 0.3),
    "boom_mass_kg": (0.03, 0.4), "boom_drag_nsm": (0.0, 0.5), "ubc_lever_m": (0.02, 0.08),
    "foot_radius_m": (0.015, 0.05), "boom_load_kg": (0.0, 0.2), "accel_height_m": (0.0, 0.05),
}
"""The physical parameters the fit may move, within these physically chosen bounds (narrower
than what the board accepts); unit, robot 0's value and source are the dataclass's."""
BOTH_SLIDES = {"boom_mass_kg": "boom_lift_mass_kg"}
"""A fitted boom mass acts on the robot's travel and its height alike."""

PARAMETERS: dict[str, Parameter] = {
    **{name: Parameter(name, PHYSICS[name].unit, lo, hi, PHYSICS[name].default, "board",
                       PHYSICS[name].source)
       for name, (lo, hi) in SEARCH_RANGES.items()},
    "v_as_per_ms2": Parameter(
        "v_as_per_ms2", "V/(m/s²)", 0.02, 0.4, V_AS_PER_MS2, "calibration",
        "the chain's scale into eq. (3); eq. (3) is graded for V_AS 0.28–1.05 V "
        "(docs/robot.md §6b), the real scale is not published"),
    "v_as_at_rest": Parameter(
        "v_as_at_rest", "V", -0.5, 1.5, V_AS_AT_REST, "calibration",
        "the chain's V_AS at 0 m/s² (its offset); the walking trunk leans back, so "
        "the level walk's mean sits above it; the real offset is not published"),
}

PAPER_EXP1: dict[tuple[str, float], float] = {
    ("1", 0.0): 0.0, ("1", 0.025): 0.20, ("1", 0.05): 0.90, ("1", 0.075): 0.625,
    ("1", 0.1): 0.625, ("2", 0.0): 0.0, ("2", 0.025): 0.0, ("2", 0.075): 0.45,
}
"""Exp. 1 success rates the paper gives (runbot-robot.md §0.9); 'larger' w on #1 as 60–65 %."""
PAPER_W0_SECTION = {"1": "D", "2": "B"}
PAPER_EXP2_DEG = {"4": 122.0, "5": 63.0}
"""Exp. 2: the UBC's equilibrium in part IV, track #4 at w = 0.1 and #5 at w = 0.05."""
EXP2_BAND_DEG = 15.0
EXP2_NONE_TERM = 4.0
"""The exp2 term of a track where no run reached the end: twice the band's edge."""
PAPER_IM_MSE = 0.00127
PAPER_SPEED_MPS = 0.47
PAPER_CADENCE_HZ = (3.0, 4.0)
FIG4_ORDER = ("both", "sensors", "motor")
"""Fig. 4: MSE rising in this order."""
W_GRID = (0.0, 0.025, 0.05, 0.075, 0.1)
FAILED_LOSS = 1e6
"""The loss of a candidate that could not be scored (its walks fell at once): last, not fatal."""


@dataclass(frozen=True)
class FitSettings:
    runs: int = 4
    """Exp. 1 runs per track and w (the paper: 20)."""
    walks: int = 10
    walk_s: float = 40.0
    epochs: int = 60
    """Incremental backprop epochs of each IM: the paper's method, as the shipped IM."""
    restarts: int = 2
    max_patterns: int | None = 6000
    """Walks, seeds and patterns of each IM: the shipped IM's recipe (``train-im --help``)."""
    trial_s: float = 60.0
    config: str | None = None
    exp2_runs: int = 4
    """Exp. 2 runs per track (the paper: 18 and 19 successful ones); ``--runs`` sets both."""
    w0_runs: int = 12
    """Exp. 1 runs at w = 0 per track: where w = 0 falls is a share of runs, and at four runs
    every candidate scored the same (no run in the paper's section); w = 0 trials are short,
    since the robot falls on the slope."""


def parse_grid(text: str) -> list[dict[str, float]]:
    """``name=v1,v2;name=v3`` → every combination. Unnamed parameters keep robot 0's."""
    axes: dict[str, list[float]] = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        name, sep, values = part.partition("=")
        name = name.strip()
        if not sep or name not in PARAMETERS:
            raise ConfigError(f"--grid {part!r}: want NAME=V[,V...] with NAME one of "
                              f"{', '.join(PARAMETERS)}")
        if name in axes:
            raise ConfigError(f"--grid: {name} is given twice")
        p = PARAMETERS[name]
        axes[name] = []
        for item in values.split(","):
            item = item.strip()
            try:
                value = float(item)
            except ValueError:
                raise ConfigError(f"--grid {name}={item!r}: not a number") from None
            if not p.lo <= value <= p.hi:
                raise ConfigError(f"--grid {name}={item}: outside {p.lo:g}–{p.hi:g} {p.unit}")
            axes[name].append(value)
    defaults = {n: p.default for n, p in PARAMETERS.items()}
    names = list(axes)
    return [{**defaults, **dict(zip(names, combo))}
            for combo in itertools.product(*(axes[n] for n in names))]


def key_of(params: Mapping[str, float]) -> str:
    """A candidate's identity in fit.jsonl and its folder name."""
    return "_".join(f"{n}-{params[n]:g}" for n in PARAMETERS)


def loss_terms(m: Mapping[str, Any]) -> dict[str, float]:
    """Each term is 1 at the edge of its acceptance band, 0 on the paper's value.

    - ``im``: (ln(MSE_both / 0.00127) / ln 3)², the 3× band;
    - ``fig4_order``: pairs of Fig. 4's order (both < sensors < motor) the wrong way round,
      at the fit's short training: there it is the order of early convergence (the joint
      angles learn slowly and pass the motor neurons only after a few hundred epochs), nearly
      the same for every candidate; the report's Fig. 4 (1500 epochs) is the measure;
    - ``exp1``: mean over the paper's cells of ((success − paper) / 0.20)², the ±20 pp band;
    - ``w0_section``: mean over tracks of ((0.70 − share falling in the paper's section)⁺
      / 0.70)² · 4, 1 when half the ≥ 70 % is missing;
    - ``speed``: ((v − 0.47) / (0.15 · 0.47))², the ±15 % band;
    - ``cadence``: (distance of steps/s from 3–4 / 0.5)²;
    - ``exp2``: mean over tracks #4 and #5 of ((UBC in part IV − paper) / 15°)², the ±15° band;
      4 for a track where no run reached the end.
    """
    mse = m["im_mse"]
    order = [mse[k] for k in FIG4_ORDER]
    exp = [((m["exp1"][f"{t}/{w:g}"] - want) / 0.20) ** 2
           for (t, w), want in PAPER_EXP1.items() if f"{t}/{w:g}" in m["exp1"]]
    w0 = [((max(0.0, 0.70 - m["w0_share"][t]) / 0.70) ** 2) * 4 for t in PAPER_W0_SECTION]
    lo, hi = PAPER_CADENCE_HZ
    cadence = m["cadence_hz"]
    off = lo - cadence if cadence < lo else cadence - hi if cadence > hi else 0.0
    return {
        "im": (math.log(max(mse["both"], 1e-12) / PAPER_IM_MSE) / math.log(3.0)) ** 2,
        "fig4_order": float(sum(a >= b for a, b in itertools.pairwise(order))),
        "exp1": sum(exp) / len(exp) if exp else 0.0,
        "w0_section": sum(w0) / len(w0),
        "speed": ((m["speed_mps"] - PAPER_SPEED_MPS) / (0.15 * PAPER_SPEED_MPS)) ** 2,
        "cadence": (off / 0.5) ** 2,
        "exp2": sum(EXP2_NONE_TERM if m["exp2"].get(t) is None
                    else ((m["exp2"][t] - want) / EXP2_BAND_DEG) ** 2
                    for t, want in PAPER_EXP2_DEG.items()) / len(PAPER_EXP2_DEG),
    }


def _board_options(params: Mapping[str, float]) -> tuple[tuple[str, Any], ...]:
    """The ``sim://`` options of a candidate: the physical parameters it moves from robot 0."""
    moved = [(n, v) for n, v in params.items()
             if PARAMETERS[n].where == "board" and v != PARAMETERS[n].default]
    return tuple(moved + [(BOTH_SLIDES[n], v) for n, v in moved if n in BOTH_SLIDES])


def calibration_file(params: Mapping[str, float], folder: Path) -> Path:
    from firmware_io.sim.hidden import HiddenRobot, calibration_data
    from runbot_hw.yaml_files import write_yaml

    chain = {n: PARAMETERS[n].default if params.get(n) is None else params[n]
             for n in ("v_as_per_ms2", "v_as_at_rest")}
    path = folder / "calibration.yaml"
    write_yaml(path, calibration_data(HiddenRobot.draw(0), "sim", **chain),  # type: ignore[arg-type]
               "robot 0's exact calibration with the fit's accelerometer chain "
               + ", ".join(f"{n} {v:g}" for n, v in chain.items()))
    return path


def score(params: Mapping[str, float], settings: FitSettings, folder: Path,
          executor: Executor,
          progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Measure one candidate (walks, Fig. 4, Exp. 1, Exp. 2) and score it."""
    from runbot_hw.offline.im_training import load_dataset, train, weights_yaml
    from runbot_hw.yaml_files import write_yaml

    t0 = time.perf_counter()
    folder.mkdir(parents=True, exist_ok=True)
    board = _board_options(params)
    calibration = str(calibration_file(params, folder))
    walks = walk_results(settings.config, range(settings.walks), settings.walk_s,
                         folder / "walks", executor, progress, calibration, board)
    fell = sum(r["fell"] for r in walks)
    speed = sum(r["mean_speed_mps"] for r in walks) / len(walks)
    cadence = sum(r["steps"] / r["time_s"] for r in walks) / len(walks)
    logs = [Path(r["log"]) for r in walks]
    try:
        data = load_dataset(logs)
    except RunbotError as exc:  # e.g. every walk fell before the IM's 2 s run-in ended
        return {"key": key_of(params), "params": dict(params), "settings": settings.__dict__,
                "measures": {"walks_fell": fell, "speed_mps": speed, "cadence_hz": cadence},
                "error": f"no IM could be trained: {exc}", "terms": {}, "loss": FAILED_LOSS,
                "seconds": time.perf_counter() - t0}
    mse: dict[str, float] = {}
    for inputs in FIG4_ORDER:
        result = train(data, inputs=inputs, method="incremental", epochs=settings.epochs,
                       restarts=settings.restarts, max_patterns=settings.max_patterns,
                       center_bias=inputs == "both")
        mse[inputs] = result.train_mse
        if inputs == "both":
            im_path = folder / "im.yaml"
            write_yaml(im_path, weights_yaml(result, "fit", logs, "incremental", settings.epochs),
                       "Forward internal model trained by runbot experiment fit")
    graded = float(((data.y > 0.1) & (data.y < 0.9)).mean())
    cells = []
    for ws, runs in (([0.0], settings.w0_runs), ([w for w in W_GRID if w], settings.runs)):
        cells += exp1(settings.config, ["1", "2"], ws, runs, executor, im=str(im_path),
                      duration_s=settings.trial_s, progress=progress, calibration=calibration,
                      board=board)["cells"]
    success = success_by_cell(cells)
    sections = w0_sections(cells)
    w0_share = {t: counts.get(PAPER_W0_SECTION[t], 0) / settings.w0_runs
                for t, counts in sections.items()}
    equilibrium = exp2(settings.config, list(EXP2_SETTINGS), settings.exp2_runs, executor,
                       im=str(im_path), progress=progress, calibration=calibration, board=board,
                       duration_s=settings.trial_s)
    measures = {"im_mse": mse, "a_as_graded": graded, "a_as_std": float(data.y.std()),
                "exp1": success, "w0_share": w0_share, "w0_sections": sections,
                "speed_mps": speed, "cadence_hz": cadence, "walks_fell": fell,
                "exp2": {c["track"]: c["equilibrium_part_iv_deg"]
                         for c in equilibrium["curves"]}}
    terms = loss_terms(measures)
    return {"key": key_of(params), "params": dict(params), "settings": settings.__dict__,
            "measures": measures, "terms": terms, "loss": sum(terms.values()),
            "seconds": time.perf_counter() - t0}


_ROW_FIELDS: dict[str, type | tuple[type, ...]] = {
    "key": str, "params": dict, "settings": dict, "terms": dict, "loss": (int, float)}


def read_journal(journal: Path) -> list[dict[str, Any]]:
    """The rows of a ``fit.jsonl`` (none if it does not exist); a line that is not one whole
    result row is refused by file and line, so a damaged journal is never half-trusted."""
    if not journal.exists():
        return []
    try:
        lines = journal.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{journal}: cannot read the fit journal: "
                          f"{getattr(exc, 'strerror', None) or exc}") from None
    rows = []
    for n, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if not isinstance(row, dict) or not all(
                isinstance(row.get(k), t) for k, t in _ROW_FIELDS.items()):
            raise ConfigError(f"{journal}:{n}: not a fit result line; move the file away or "
                              "pick another --out")
        rows.append(row)
    return rows


def fit(candidates: Sequence[Mapping[str, float]], settings: FitSettings, out: Path,
        executor: Executor, progress: Callable[[str, int, int], None] | None = None,
        on_result: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Score every candidate not yet in ``out/fit.jsonl`` (same settings); all rows, best
    first."""
    journal = out / "fit.jsonl"
    done = {(row["key"], json.dumps(row["settings"], sort_keys=True)): row
            for row in read_journal(journal)}
    same = json.dumps(settings.__dict__, sort_keys=True)
    rows = []
    for params in candidates:
        row = done.get((key_of(params), same))
        if row is None:
            row = score(params, settings, out / key_of(params), executor, progress)
            with journal.open("a", encoding="utf-8") as f:
                f.write(json.dumps(row) + "\n")
        rows.append(row)
        if on_result:
            on_result(row)
    return sorted(rows, key=lambda r: r["loss"])


def plot_fit(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Each candidate's loss, split into its terms, best first; each bar labelled by the
    parameters that differ between the candidates."""
    from runbot_hw.offline.plots import pyplot

    plt = pyplot()
    rows = [r for r in rows if r["terms"]]  # a failed candidate has no terms to draw
    names = list(dict.fromkeys(name for r in rows for name in r["terms"]))  # every row's
    varying = [n for n in PARAMETERS if len({str(r["params"].get(n)) for r in rows}) > 1]
    labels = [", ".join(f"{n}={r['params'].get(n)}" for n in varying) or "default"
              for r in rows]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(rows) + 3), 4.5))
    bottom = [0.0] * len(rows)
    for name in names:
        values = [r["terms"].get(name, 0.0) for r in rows]  # older rows lack newer terms
        ax.bar(range(len(rows)), values, bottom=bottom, label=name)
        bottom = [b + v for b, v in zip(bottom, values)]
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels(labels, fontsize=6, rotation=90)
    ax.set_ylabel("loss (1 per term = edge of its band)")
    ax.set_title("experiment fit: loss by candidate, best first")
    if names:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    return save_figure(fig, path, bbox_inches="tight")
