"""The UBC's equilibrium against the slope: ramps of one constant slope (part I level, then
parts II–IV at the slope), Exp. 2's measure (the mean from 0.3 m into part IV on, runs that
reached the end), for each w; beside the paper's two points (Fig. 10: 1.3° → ≈ 63°,
2.6° → ≈ 122°) and their ±15° bands.

    .venv/bin/python -m runbot_research.studies.lean_curve OUT [NAME=VALUE ...] [--runs 10]
        [--slopes 0.6,1.3,2,2.6,3.2] [--w 0.05,0.1] [--im YAML]

NAME=VALUE are ``sim://`` options or the chain's calibration, as for ``sim_candidate.py``
(``irregularity=0`` is the ground without its tiles). Writes OUT/lean-curve.json and
OUT/lean-curve.png; about 1 minute on 2 cores at the defaults.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from firmware_io.sim.board import UBC_ZERO_DEG
from firmware_io.sim.tracks import RAMP, track
from runbot_hw.controller.stages.body_controller import W_RANGE
from runbot_hw.experiment.executors import ProcessExecutor
from runbot_hw.experiment.paper import TrialSpec, run_all, ubc_curve
from runbot_hw.offline.plots import save_figure
from runbot_research.studies.sim_candidate import (
    candidate_parser,
    check_ramps,
    numbers,
    ramp_arguments,
)

PAPER = {1.3: 63.0, 2.6: 122.0}
"""Fig. 10: the UBC's equilibrium in part IV of tracks #5 (1.3°) and #4 (2.6°)."""
BAND_DEG = 15.0


def main() -> None:
    parser = candidate_parser(__doc__)
    ramp_arguments(parser, 10, [0.6, 1.3, 2.0, 2.6, 3.2],
                   "the forward model (default: the config's, the shipped sim-level)")
    parser.add_argument("--w", type=numbers, default=[0.05, 0.1])
    args = parser.parse_args()
    if not all(W_RANGE[0] <= w <= W_RANGE[1] for w in args.w):
        parser.error(f"--w: every w must be within {W_RANGE[0]:g}…{W_RANGE[1]:g}")
    board, calibration = check_ramps(parser, args)
    executor = ProcessExecutor(args.jobs)
    t0 = time.perf_counter()
    rows = []
    for w in args.w:
        for slope in args.slopes:
            specs = [TrialSpec(None, RAMP, seed, w, 60.0, slope_deg=slope, board=board,
                               im=None if args.im is None else str(args.im),
                               calibration=calibration)
                     for seed in range(args.runs)]
            results = run_all(specs, executor, f"w {w:g} slope {slope:g}")
            curve = ubc_curve(results, track(RAMP, slope))
            rows.append({"w": w, "slope_deg": slope, "reached": curve["n"], "runs": args.runs,
                         "equilibrium_deg": curve["equilibrium_part_iv_deg"],
                         "std_deg": curve["equilibrium_runs_std_deg"]})
            print(json.dumps(rows[-1]), flush=True)
    result = {"options": dict(args.options), "im": None if args.im is None else str(args.im),
              "rows": rows, "paper": PAPER,
              "seconds": time.perf_counter() - t0}
    (args.out / "lean-curve.json").write_text(json.dumps(result, indent=1) + "\n")
    print(f"plot: {plot(result, args.out / 'lean-curve.png')}")


def plot(result: dict, path: Path) -> Path:
    from runbot_hw.offline.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for w in sorted({r["w"] for r in result["rows"]}):
        rows = [r for r in result["rows"] if r["w"] == w and r["equilibrium_deg"] is not None]
        ax.errorbar([r["slope_deg"] for r in rows], [r["equilibrium_deg"] for r in rows],
                    yerr=[r["std_deg"] or 0.0 for r in rows], marker="o", capsize=3,
                    label=f"sim, w = {w:g} (±1 std over runs)")
    slopes = sorted(result["paper"])
    ax.errorbar(slopes, [result["paper"][s] for s in slopes], yerr=BAND_DEG, fmt="s",
                color="black", capsize=4, label="paper, Fig. 10 (±15° band)")
    ax.axhline(UBC_ZERO_DEG, color="grey", lw=0.6, ls=":", label=f"UBC zero ({UBC_ZERO_DEG}°)")
    ax.set_xlabel("slope of parts II–IV (deg)")
    ax.set_ylabel("UBC equilibrium in part IV (deg)")
    options = ", ".join([f"{k}={v:g}" for k, v in result["options"].items()]
                        + ([f"IM {Path(result['im']).name}"] if result.get("im") else [])) \
        or "defaults"
    ax.set_title(f"UBC lean against slope (sim: {options})")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


if __name__ == "__main__":
    main()
