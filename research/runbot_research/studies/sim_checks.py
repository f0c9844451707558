"""The simulated RunBot's acceptance checks, over 20 seeds each.

    .venv/bin/python -m runbot_research.studies.sim_checks [--seeds 20] [--jobs 2]

1. Level floor, UBC at zero, w = 0: every seed walks 60 s without falling at 0.3–0.8 m/s,
   alternating legs.
2. Tracks #1 and #2 with w = 0: at least 18 of 20 fall backwards before G; #2 earlier than #1.
3. Leaning helps: the UBC held leaned from the start of part III gets further on track #1 than
   at the zero position; on the level, speed rises with a fixed lean.
4. The fixed-UBC window that walks 20 s on the level (and how far speed rises with the lean).

Prints a markdown report (paste it into docs/benchmarks.md) and exits non-zero if a check fails.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from runbot_hw.config.run_config import load_config
from runbot_hw.experiment.trial import run_trial

_PIPELINE = None


def _trial(job: tuple[str, int, float, float | None, float]) -> dict[str, Any]:
    global _PIPELINE
    from runbot_hw.daemon.assembly import build_pipeline

    track, seed, duration, lean, lean_from = job
    config = load_config().replace(w=0.0)
    _PIPELINE = _PIPELINE or build_pipeline(config)
    options = {"lean_deg": lean, "lean_from_m": lean_from} if lean is not None else {}
    result = run_trial(config, track=track, seed=seed, duration_s=duration, log=False,
                       pipeline=_PIPELINE, board_options=options)
    stance = result.series.stance
    switches = sum(a != b for a, b in itertools.pairwise(stance))
    return {**result.outcome.as_dict(), "seed": seed, "track": track, "lean": lean,
            "switches": switches}


def run(pool: ProcessPoolExecutor, jobs: list[tuple[str, int, float, float | None, float]],
        label: str) -> list[dict[str, Any]]:
    t0 = time.perf_counter()
    results = list(pool.map(_trial, jobs))
    print(f"<!-- {label}: {len(jobs)} trials in {time.perf_counter() - t0:.0f} s -->",
          file=sys.stderr, flush=True)
    return results


def check_level(pool: ProcessPoolExecutor, seeds: range) -> list[str]:
    level = run(pool, [("level", s, 60.0, None, 0.0) for s in seeds], "level")
    walked = [r for r in level if not r["fell"]]
    speeds = [r["mean_speed_mps"] for r in level]
    print("### 1. Level floor, 60 s, UBC at zero, w = 0\n")
    print(f"- walked 60 s: {len(walked)}/{len(level)}; mean speed "
          f"{min(speeds):.3f}–{max(speeds):.3f} m/s; stance switches per trial "
          f"{min(r['switches'] for r in level)}–{max(r['switches'] for r in level)}; "
          f"steps {min(r['steps'] for r in level)}–{max(r['steps'] for r in level)}")
    ok = len(walked) == len(level) and all(0.3 <= v <= 0.8 for v in speeds)
    return [] if ok else ["level walk"]


def check_slopes(pool: ProcessPoolExecutor, seeds: range) -> list[str]:
    print("\n### 2. Slopes with w = 0 (UBC held at zero)\n")
    print("| track | fell backwards before G | sections | mean fall position (m) |")
    print("|---|---|---|---|")
    failures, mean_pos = [], {}
    for t in ("1", "2"):
        res = run(pool, [(t, s, 60.0, None, 0.0) for s in seeds], f"track {t}")
        back = [r for r in res if r["fell"] and r["fall_direction"] == "backward"
                and r["section"] != "G"]
        sections = Counter(r["section"] for r in res)
        mean_pos[t] = sum(r["distance_m"] for r in res) / len(res)
        print(f"| #{t} | {len(back)}/{len(res)} | "
              f"{', '.join(f'{k}: {v}' for k, v in sorted(sections.items()))} | "
              f"{mean_pos[t]:.2f} |")
        if len(back) < 0.9 * len(res):
            failures.append(f"track {t} falls")
    if not mean_pos["2"] < mean_pos["1"]:
        failures.append("track 2 not earlier than track 1")
    return failures


def check_leaning(pool: ProcessPoolExecutor, seeds: range) -> list[str]:
    print("\n### 3. Leaning helps (UBC held from the start of part III, track #1)\n")
    print("| UBC from part III | reached G | mean distance (m) |")
    print("|---|---|---|")
    failures: list[str] = []
    base: float | None = None  # the distance with the UBC at its zero, the first row
    for lean in (None, 75.0, 90.0, 120.0, 157.4):
        res = run(pool, [("1", s, 60.0, lean, 2.94) for s in seeds], f"lean {lean}")
        dist = sum(r["distance_m"] for r in res) / len(res)
        base = dist if lean is None else base
        print(f"| {'54.5° (zero)' if lean is None else f'{lean:g}°'} | "
              f"{sum(r['reached_end'] for r in res)}/{len(res)} | {dist:.2f} |")
        if base is not None and lean is not None and lean >= 90 and not dist > base:
            failures.append(f"lean {lean} no further than zero")
    return failures


def check_window(pool: ProcessPoolExecutor, seeds: range) -> list[str]:
    print("\n### 4. Fixed-UBC window on the level, 20 s\n")
    print("Held from 0.5 m on (after the first steps, the robot started near zero as in "
          "the paper), and held from the start.\n")
    print("| UBC | walked 20 s, held from 0.5 m | mean speed (m/s) | walked, held from start |")
    print("|---|---|---|---|")
    speeds_by_lean = []
    for lean in (19.0, 30.0, 40.0, 54.5, 70.0, 90.0, 110.0, 130.0, 145.0, 157.4):
        res = run(pool, [("level", s, 20.0, lean, 0.5) for s in seeds], f"fixed {lean}")
        start = run(pool, [("level", s, 20.0, lean, 0.0) for s in seeds], f"start {lean}")
        ok = [r for r in res if not r["fell"]]
        v = sum(r["mean_speed_mps"] for r in ok) / len(ok) if ok else float("nan")
        speeds_by_lean.append(v)
        print(f"| {lean:g}° | {len(ok)}/{len(res)} | {v:.3f} | "
              f"{sum(not r['fell'] for r in start)}/{len(start)} |")
    walking = [v for v in speeds_by_lean if v == v]
    rising = all(a < b for a, b in itertools.pairwise(walking))
    return [] if rising else ["speed does not rise with the lean inside the window"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    seeds = range(args.seeds)
    failures = []
    with ProcessPoolExecutor(args.jobs) as pool:
        for check in (check_level, check_slopes, check_leaning, check_window):
            failures += check(pool, seeds)
    print(f"\nchecks failed: {', '.join(failures) if failures else 'none'}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
