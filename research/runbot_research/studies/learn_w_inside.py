"""ICO learning of w inside one run (``--learn-w``, stages.ico.IcoOnline), from w = 0, on the
tracks of Table 1: does the first trial already reach G, what w does it end with, and does
that w walk 60 s on the level with the UBC near its zero (53.6°)?

    .venv/bin/python -m runbot_research.studies.learn_w_inside [--seeds 20] [--jobs 2]

Each trial starts from w = 0 and learns from its own near-falls; the level walk then runs at
the median learned w of track #1 without learning.
"""

from __future__ import annotations

import argparse
import statistics

from runbot_hw.config.run_config import load_config
from runbot_hw.experiment.executors import ProcessExecutor
from runbot_hw.experiment.trial import run_trial

PAPER_W = {"1": "0.05", "2": "0.075", "4": "0.1", "5": "0.05"}


def one(job: tuple[str, int, float | None]) -> tuple[str, int, bool, str, float, float]:
    track, seed, fixed_w = job
    config = load_config().replace(learn_w=fixed_w is None, w=fixed_w or 0.0)
    r = run_trial(config, track=track, seed=seed, duration_s=60.0, log=False)
    ubc = r.series.ubc_deg
    last = statistics.fmean(ubc[-2500:]) if track == "level" else max(ubc)
    w = fixed_w if r.w_learned is None else r.w_learned
    return track, seed, r.outcome.reached_end, r.outcome.section, float(w or 0.0), last


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    ex = ProcessExecutor(args.jobs)
    jobs = [(t, s, None) for t in PAPER_W for s in range(args.seeds)]
    rows: dict[str, list[tuple[bool, str, float, float]]] = {}
    for track, _seed, ok, section, w, ubc in ex.map(one, jobs):
        rows.setdefault(track, []).append((ok, "G" if ok else section, w, ubc))
    print("| track | paper's w | reached G, first trial from w = 0 | falls | learned w "
          "(median, range) | UBC max |")
    print("|---|---|---|---|---|---|")
    for track, rs in rows.items():
        ws = [w for *_, w, _ in rs]
        falls = sorted({s for _, s, _, _ in rs if s != "G"})
        print(f"| #{track} | {PAPER_W[track]} | {sum(ok for ok, *_ in rs)} of {len(rs)} | "
              f"{', '.join(falls) or '–'} | {statistics.median(ws):.3f} "
              f"({min(ws):.3f}–{max(ws):.3f}) | {min(u for *_, u in rs):.0f}–"
              f"{max(u for *_, u in rs):.0f}° |")
    w1 = statistics.median(w for *_, w, _ in rows["1"])
    level = list(ex.map(one, [("level", s, w1) for s in range(3)]))
    learning = list(ex.map(one, [("level", s, None) for s in range(3)]))
    print(f"\nlevel, 60 s at track #1's median learned w {w1:.3f}: walked "
          f"{sum(not r[2] and r[3] == 'I' for r in level)} of 3 (fell: "
          f"{[r[1] for r in level if r[3] != 'I']}); UBC over the last 10 s "
          f"{min(r[5] for r in level):.1f}–{max(r[5] for r in level):.1f}° (zero 53.6°)")
    print(f"level, 60 s learning from w = 0: w at the end "
          f"{max(r[4] for r in learning):.3f} at most")


if __name__ == "__main__":
    main()
