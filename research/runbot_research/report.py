"""``runbot experiment report``: every experiment with its defaults, written to
docs/experiments.md beside the paper's numbers, figures in docs/figures/."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from runbot_hw.config.run_config import load_config
from runbot_hw.experiment import executors
from runbot_hw.experiment import paper as ex
from runbot_hw.offline.plots import plot_curves
from runbot_research import lean_map

DOCS = Path("docs")
"""The report's folder, in the working folder (the source tree's docs/ when run there)."""
W_GRID = [0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2]
LEAN_MAP_RUNS = 6
"""Runs per cell of the lean map (30 cells, 33 s): its crossings moved by up to 2° between
three sets of six seeds (docs/experiments.md)."""


@dataclass
class Results:
    """What the report's experiments gave, and how long each part took (s)."""

    runs: int
    fig4: list[tuple[str, float, float]]
    exp1: dict[str, Any]
    exp2: dict[str, Any]
    fig9: dict[str, Any]
    lean_map: dict[str, Any]
    seconds: dict[str, float]


def write_report(executor: executors.Executor, runs: int = 20, config: str | None = None,
                 progress: Callable[[str, int, int], None] | None = None,
                 docs: Path = DOCS) -> Path:
    """Run every experiment with its defaults and write ``docs/experiments.md`` with its
    figures in ``docs/figures/``."""
    results = measure(executor, runs, config, progress, docs / "figures")
    path = docs / "experiments.md"
    path.write_text(render(results), encoding="utf-8")
    return path


def measure(executor: executors.Executor, runs: int, config: str | None,
            progress: Callable[[str, int, int], None] | None, figures: Path) -> Results:
    """The experiments, each plotted into ``figures``."""
    figures.mkdir(parents=True, exist_ok=True)
    walks_dir = Path(load_config(Path(config) if config else None).log_dir) / "report-walks"
    t0 = time.perf_counter()
    logs = ex.training_walks(config, range(10), 40.0, walks_dir, executor, progress)
    rows, curves, held_out = ex.fig4(logs, executor=executor, progress=progress)
    plot_curves(curves, figures / "fig4.png", "Fig. 4: IM learning curves by input set (sim)",
                held_out)
    t1 = time.perf_counter()
    table = ex.exp1(config, ["1", "2"], W_GRID, runs, executor, progress=progress)
    ex.plot_exp1(table, figures / "fig8.png")
    t2 = time.perf_counter()
    # The paper's settings, plus track #4 at w = 0.05 where w = 0.1 is too strong here.
    eq = ex.exp2(config, [("4", 0.1), ("4", 0.05), ("5", 0.05)], runs, executor,
                 progress=progress)
    ex.plot_exp2(eq, figures / "fig10.png")
    f9 = ex.fig9(config, figures / "fig9.png", walks_dir.parent / "report-fig9")
    t3 = time.perf_counter()
    lm = lean_map.lean_map(config, lean_map.SLOPES, lean_map.LEANS, LEAN_MAP_RUNS, executor,
                           progress=progress)
    lean_map.plot(lm, figures / "lean-map.png")
    t4 = time.perf_counter()
    return Results(runs, [(r["inputs"], r["train_mse"], r["test_mse"]) for r in rows], table,
                   eq, f9, lm, {"walks and Fig. 4": t1 - t0, "Exp. 1": t2 - t1,
                                "Exp. 2 and Fig. 9": t3 - t2, "the lean map": t4 - t3})


def render(r: Results) -> str:
    """The report's Markdown."""
    parts = (_header(r), _fig4_section(r), _exp1_section(r), _fig9_section(r),
             _exp2_section(r), _lean_map_section(r))
    return "\n".join(line for part in parts for line in part) + "\n"


def _header(r: Results) -> list[str]:
    took = ", ".join(f"{name} {s:.0f} s" for name, s in r.seconds.items())
    return [
        "# The paper's experiments on the simulated RunBot",
        "",
        f"Written by `runbot experiment report` on {datetime.now(UTC):%Y-%m-%d %H:%M} UTC "
        f"({r.runs} runs per setting; {took}). Regenerate with "
        "`.venv/bin/runbot experiment report` (the research package, installed by `make`).",
        "The controller, the IM and the body controller are the daemon's own; the robot is",
        "`sim://` (docs/boards.md) seen through its calibration. The IM used in Exp. 1",
        "and 2 is the config's (shipped `sim-level`), trained by `runbot train-im` on",
        "ten 40 s level walks with the UBC at zero, as the paper did. Where the simulated",
        "robot differs from the paper's and why: [paper-differences.md](paper-differences.md).",
        "",
    ]


def _fig4_section(r: Results) -> list[str]:
    paper4 = {"motor": "≈ 0.0047", "sensors": "≈ 0.0017", "both": "≈ 0.0011 after 1500 epochs"}
    return [
        "## Fig. 4: learning curves by input set",
        "",
        "![Fig. 4](figures/fig4.png)",
        "",
        "Trained as the paper trained its IM: a 12-3-1 tanh network, incremental "
        f"backpropagation for 1500 epochs, one restart, on {ex.FIG4_PATTERNS} patterns drawn "
        "from the eight training walks.",
        "",
        "| inputs | training MSE | held-out MSE (2 unseen walks) | paper (MSE) |",
        "|---|---|---|---|",
        *(f"| {inputs} | {tr:.5f} | {te:.5f} | {paper4[inputs]} |" for inputs, tr, te in r.fig4),
        "",
    ]


def _exp1_section(r: Results) -> list[str]:
    rows = []
    for c in r.exp1["cells"]:
        outcomes = ", ".join(f"{k}: {v}" for k, v in c["counts"].items() if v)
        low, high = c["success_95"]
        rows.append(f"| #{c['track']} | {c['w']:g} | {c['success']:.0%} | "
                    f"{low:.0%}–{high:.0%} | {outcomes} |")
    return [
        "## Exp. 1 (Fig. 8): where RunBot falls, per w",
        "",
        "![Fig. 8](figures/fig8.png)",
        "",
        "| track | w | reached G | 95 % interval | outcomes |",
        "|---|---|---|---|---|",
        *rows,
        "",
        "The interval is Wilson's 95 % score interval of the success rate: where the true rate "
        f"may lie, given {r.exp1['runs']} runs.",
        "",
        "Paper: track #1, w = 0 always falls (90 % D, 10 % E), w = 0.025 20 % success, w = 0.05 "
        "90 %, larger w 60–65 %; track #2, w = 0 80 % in B, best w = 0.075 with 45 %.",
        "",
    ]


def _fig9_section(r: Results) -> list[str]:
    f9 = r.fig9
    return [
        "## Fig. 9: one walk up track #1, w = 0.05",
        "",
        "![Fig. 9](figures/fig9.png)",
        "",
        "| | paper (Fig. 9 text) | sim |",
        "|---|---|---|",
        f"| outcome | reached the end | {'reached G' if f9['reached_end'] else f9['section']} |",
        f"| time on the level part I | 4.6 s | {f9['part_i_s']:.1f} s |",
        "| UBC in the second half of part I | an equilibrium slightly below zero (N < 1), "
        f"oscillating | mean N_UBC {f9['n_ubc_late_part_i']:.2f} |",
        "| prediction error on the slope | mostly positive, the UBC rises to the end | "
        f"positive in {f9['error_positive_on_slope']:.0%} of the ticks |",
        "",
    ]


def _degrees(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}°"


def _exp2_section(r: Results) -> list[str]:
    paper10 = {"4": "≈ 122° (n = 18)", "5": "≈ 63° (n = 19)"}
    rows = [f"| #{c['track']} | {c['w']:g} | {c['n']}/{r.runs} | "
            f"{_degrees(c['equilibrium_part_iv_deg'])} | "
            f"{_degrees(c['equilibrium_runs_std_deg'])} | {_degrees(c['level_mean_deg'])} | "
            f"{paper10.get(c['track'], '')} |" for c in r.exp2["curves"]]
    return [
        "## Exp. 2 (Fig. 10): UBC equilibrium",
        "",
        "![Fig. 10](figures/fig10.png)",
        "",
        "| track | w | runs that reached G | UBC in part IV | spread of the runs (std) | "
        "UBC on the level | paper |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def _lean_map_section(r: Results) -> list[str]:
    lm = r.lean_map
    rows = [f"| {slope}° | {_degrees(lean)} | "
            f"{'–' if (p := lm['paper_settled_deg'].get(slope)) is None else f'{p:g}°'} |"
            for slope, lean in lm["settles_deg"].items()]
    return [
        "## Beyond the paper: the lean map",
        "",
        "![the prediction error against the held lean](figures/lean-map.png)",
        "",
        "The mean prediction error a_AS − a_IM (what eq. (2) integrates) with the UBC held at "
        f"each angle, w = 0, {lean_map.STEADY_M[0]:g}–{lean_map.STEADY_M[1]:g} m up ramps of "
        f"one slope, {LEAN_MAP_RUNS} runs a cell (`runbot experiment lean-map`). Where a "
        "slope's line falls through zero the UBC would settle on it; a line that rises with "
        "the lean would run the UBC to its front end.",
        "",
        "| slope | the UBC would settle at | paper (Fig. 10) |",
        "|---|---|---|",
        *rows,
    ]
