"""The gait's speed against the slope, the UBC held: ramps of one constant slope (part I level,
then the ramp), w = 0, the UBC at its zero or held at ``--leans`` from the start. For each slope
and lean: the runs that reached the end, the steady speed on the ramp (from 0.4 m to 1.2 m up
it, runs that got that far) and where the others fell. Beside it, what the paper's robot did
with the UBC at its zero (Exp. 1, w = 0): it walked part III of track #1 (1.9°) and fell in
part III of track #2 (2.6°, section B in 80 % of runs).

    .venv/bin/python benchmarks/speed_slope.py OUT [NAME=VALUE ...] [--runs 8]
        [--slopes 0,1,1.5,2,2.5,3,3.5,4] [--leans 90,122]

NAME=VALUE are ``sim://`` options, as for ``sim_candidate.py``. Writes OUT/speed-slope.json and
OUT/speed-slope.png; about 40 s on 2 cores at the defaults.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim_candidate import candidate_parser, check_board, numbers, out_folder  # noqa: E402

from firmware_io.robot import UBC_RANGE_DEG  # noqa: E402
from firmware_io.sim.board import UBC_ZERO_DEG  # noqa: E402
from firmware_io.sim.tracks import RAMP, track  # noqa: E402
from runbot_hw.experiments import ProcessExecutor, TrialSpec, run_all  # noqa: E402

STEADY_M = (0.4, 1.2)
"""Where on the ramp the steady speed is measured (m up it): past the first steps' slowing."""
SAMPLE_S = 0.02
"""``run_spec`` keeps every 5th tick of the track position: 20 ms at 250 Hz."""
PAPER_W0 = {"walked": 1.9, "fell": 2.6}
"""The paper's robot at w = 0 (Exp. 1): walked 0.8 m of 1.9° (#1, part III), fell in 2.6°."""


def steady_speed(pos_m: list[float], ramp_start_m: float) -> float | None:
    """Mean speed between the two STEADY_M marks up the ramp, or None if not reached."""
    p = np.asarray(pos_m)
    i, j = np.searchsorted(p, [ramp_start_m + STEADY_M[0], ramp_start_m + STEADY_M[1]])
    if j >= len(p) or j <= i:
        return None
    return float((p[j] - p[i]) / ((j - i) * SAMPLE_S))


def row(results: list[dict[str, Any]], slope: float, lean: float | None) -> dict[str, Any]:
    start = track(RAMP, slope).parts[0][1]
    speeds = [v for v in (steady_speed(r["pos_m"], start) for r in results) if v is not None]
    return {"slope_deg": slope, "lean_deg": lean, "runs": len(results),
            "reached": sum(r["reached_end"] for r in results),
            "steady_speed_mps": float(np.mean(speeds)) if speeds else None,
            "steady_runs": len(speeds),
            "falls_m_up_ramp": sorted(round(r["distance_m"] - start, 2)
                                      for r in results if r["fell"])}


def main() -> None:
    parser = candidate_parser(__doc__)
    parser.add_argument("--runs", type=int, default=8, help="runs per slope and lean")
    parser.add_argument("--slopes", type=numbers, default=[0, 1, 1.5, 2, 2.5, 3, 3.5, 4])
    parser.add_argument("--leans", type=numbers, default=[90.0, 122.0],
                        help="UBC angles held from the start, besides its zero (deg)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    if args.runs < 1 or args.jobs < 1:
        parser.error("--runs and --jobs must be at least 1")
    lo, hi = UBC_RANGE_DEG
    if not all(lo <= lean <= hi for lean in args.leans):
        parser.error(f"--leans: every angle must be within {lo:g}…{hi:g}°")
    board = tuple(args.options)
    for slope in args.slopes:
        check_board(parser, board, RAMP, slope=slope)
    out_folder(parser, args.out)
    executor = ProcessExecutor(args.jobs)
    t0 = time.perf_counter()
    rows = []
    for lean in [None, *args.leans]:
        for slope in args.slopes:
            specs = [TrialSpec(None, RAMP, seed, 0.0, 40.0, slope_deg=slope, board=board,
                               lean_deg=lean, lean_from_m=0.0) for seed in range(args.runs)]
            rows.append(row(run_all(specs, executor, f"lean {lean} slope {slope:g}"), slope,
                            lean))
            print(json.dumps(rows[-1]), flush=True)
    result = {"options": dict(board), "rows": rows, "paper_w0": PAPER_W0,
              "seconds": time.perf_counter() - t0}
    (args.out / "speed-slope.json").write_text(json.dumps(result, indent=1) + "\n")
    print(f"plot: {plot(result, args.out / 'speed-slope.png')}")


def plot(result: dict[str, Any], path: Path) -> Path:
    from runbot_hw.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, lean in enumerate(dict.fromkeys(r["lean_deg"] for r in result["rows"])):
        rows = [r for r in result["rows"] if r["lean_deg"] == lean]
        label = f"UBC {UBC_ZERO_DEG:g}° (zero)" if lean is None else f"UBC held at {lean:g}°"
        line, = ax.plot([r["slope_deg"] for r in rows if r["steady_speed_mps"] is not None],
                        [r["steady_speed_mps"] for r in rows if r["steady_speed_mps"] is not None],
                        marker="o", label=label)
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
    options = ", ".join(f"{k}={v:g}" for k, v in result["options"].items()) or "defaults"
    ax.set_title(f"Speed against slope, w = 0 (sim: {options}); n/N: runs that reached the end")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main()
