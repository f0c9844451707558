"""The gait's speed, and what the body controller senses, against the slope with the UBC held:
ramps of one constant slope (part I level, then the ramp), w = 0, the UBC at its zero or held
at ``--leans`` from the start. For each slope and lean: the runs that reached the end, and
over 0.4–1.2 m up the ramp (runs that got that far) the steady speed and the mean prediction
error a_AS − a_IM, the signal eq. (2) integrates (its zero is where the UBC would settle),
taken apart into its two means and the trunk's pitch (what moves a_AS), and against the lean
(a line per slope: its zero is where the UBC would settle there, its slope the loop's gain);
where the others fell. Beside it, what the paper's robot did with the UBC at its zero (Exp. 1,
w = 0): it walked part III of track #1 (1.9°) and fell in part III of track #2 (2.6°, section
B in 80 % of runs), and where its UBC settled (Fig. 10: 63° at 1.3°, 122° at 2.6°).

    .venv/bin/python -m runbot_research.studies.speed_slope OUT [NAME=VALUE ...] [--runs 8]
        [--slopes 0,1,1.5,2,2.5,3,3.5,4] [--leans 90,122] [--im YAML]

NAME=VALUE are ``sim://`` options or the chain's calibration, as for ``sim_candidate.py``.
Writes OUT/speed-slope.json and OUT/speed-slope.png; about 40 s on 2 cores at the defaults.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from firmware_io.robot import UBC_RANGE_DEG
from firmware_io.sim.board import UBC_ZERO_DEG
from runbot_hw.experiment.executors import ProcessExecutor
from runbot_hw.offline.plots import save_figure
from runbot_research import lean_map
from runbot_research.lean_map import PAPER_SETTLED, STEADY_M
from runbot_research.studies.sim_candidate import (
    candidate_parser,
    check_ramps,
    numbers,
    ramp_arguments,
)

PAPER_W0 = {"walked": 1.9, "fell": 2.6}
"""The paper's robot at w = 0 (Exp. 1): walked 0.8 m of 1.9° (#1, part III), fell in 2.6°."""


def main() -> None:
    parser = candidate_parser(__doc__)
    ramp_arguments(parser, 8, [0, 1, 1.5, 2, 2.5, 3, 3.5, 4],
                   "the forward model for the error (default: the config's, trained on the "
                   "default simulator; a candidate's own is sim_candidate.py's OUT/im.yaml)")
    parser.add_argument("--leans", type=numbers, default=[90.0, 122.0],
                        help="UBC angles held from the start, besides its zero (deg)")
    args = parser.parse_args()
    lo, hi = UBC_RANGE_DEG
    if not all(lo <= lean <= hi for lean in args.leans):
        parser.error(f"--leans: every angle must be within {lo:g}…{hi:g}°")
    board, calibration = check_ramps(parser, args)
    if args.im is None and args.options:
        print("speed_slope.py: note: the error is the config's IM's, trained on the default "
              "simulator; give --im for this candidate's", file=sys.stderr)
    executor = ProcessExecutor(args.jobs)
    t0 = time.perf_counter()
    rows = lean_map.lean_map(None, args.slopes, args.leans, args.runs, executor,
                             im=None if args.im is None else str(args.im), board=board,
                             calibration=calibration,
                             on_row=lambda row: print(json.dumps(row), flush=True))["rows"]
    result = {"options": dict(args.options), "rows": rows, "paper_w0": PAPER_W0,
              "paper_lean": PAPER_SETTLED, "im": None if args.im is None else str(args.im),
              "seconds": time.perf_counter() - t0}
    (args.out / "speed-slope.json").write_text(json.dumps(result, indent=1) + "\n")
    print(f"plot: {plot(result, args.out / 'speed-slope.png')}")


def plot(result: dict[str, Any], path: Path) -> Path:
    from runbot_hw.offline.plots import pyplot

    plt = pyplot()
    fig, (ax, ax_e, ax_p, ax_l) = plt.subplots(1, 4, figsize=(22, 4.5))
    for k, lean in enumerate(dict.fromkeys(r["lean_deg"] for r in result["rows"])):
        rows = [r for r in result["rows"] if r["lean_deg"] == lean]
        walked = [r for r in rows if r["steady_speed_mps"] is not None]
        label = f"UBC {UBC_ZERO_DEG:g}° (zero)" if lean is None else f"UBC held at {lean:g}°"
        line, = ax.plot([r["slope_deg"] for r in walked], [r["steady_speed_mps"] for r in walked],
                        marker="o", label=label)
        slopes = [r["slope_deg"] for r in walked]
        ax_e.plot(slopes, [r["steady_error"] for r in walked], marker="o",
                  color=line.get_color(), label=label)
        ax_p.plot(slopes, [r["steady_a_as"] for r in walked], marker="o",
                  color=line.get_color(), label=f"a_AS, {label}")
        ax_p.plot(slopes, [r["steady_a_im"] for r in walked], marker="x", ls="--",
                  color=line.get_color(), label="a_IM")
        for r in rows:
            if r["reached"] < r["runs"]:
                ax.annotate(f"{r['reached']}/{r['runs']}", (r["slope_deg"], 0.02),
                            color=line.get_color(), fontsize=7, ha="center",
                            xytext=(0, 10 * k), textcoords="offset points")
    ax.axvspan(PAPER_W0["walked"], PAPER_W0["fell"], color="grey", alpha=0.2,
               label="paper, UBC at zero: walked 1.9°, fell on 2.6°")
    ax.set_xlabel("slope of the ramp (deg)")
    ax.set_ylabel(f"steady speed {STEADY_M[0]:g}–{STEADY_M[1]:g} m up the ramp (m/s)")
    ax.set_ylim(0.0, None)
    ax.set_title("speed; n/N: runs that reached the end")
    ax.legend(fontsize=8)
    ax_e.axhline(0.0, color="grey", lw=0.8)
    for slope, lean in PAPER_SETTLED.items():
        ax_e.plot([slope], [0.0], "ks")
        ax_e.annotate(f"paper: settled at {lean:g}°", (slope, 0.0), fontsize=7,
                      xytext=(4, -12), textcoords="offset points")
    ax_e.set_xlabel("slope of the ramp (deg)")
    ax_e.set_ylabel("mean prediction error a_AS − a_IM")
    ax_e.set_title("what eq. (2) integrates (zero: where the UBC settles)")
    ax_e.legend(fontsize=8)
    ax_p.set_xlabel("slope of the ramp (deg)")
    ax_p.set_ylabel("mean a_AS (solid), mean a_IM (dashed)")
    ax_p.set_title("the error's two terms")
    ax_p.legend(fontsize=7, ncol=2)
    lean_map.draw(ax_l, result["rows"])
    options = ", ".join(f"{k}={v:g}" for k, v in result["options"].items()) or "defaults"
    fig.suptitle(f"Against the slope, w = 0, the UBC held (sim: {options})")
    return save_figure(fig, path)


if __name__ == "__main__":
    main()
