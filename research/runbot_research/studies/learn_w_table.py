"""ICO learning of w (runbot_hw.controller.stages.ico) on tracks 1, 2, 4 and 5 from w = 0,
three seeds each, over the process pool: the table of docs/experiments.md, "Learning w".

    .venv/bin/python -m runbot_research.studies.learn_w_table [--trials 23] \
        [--seeds 0,100,200] [--jobs 2]

Per sequence: the falls before the first G (the target: at most 3), how many of the 20
trials after the first G reached G (at least 18), the falls among them, the learned w, and
60 s on the level at it (the UBC's range and its mean over the last 10 s; its zero is 53.6°,
its back end 19.0°).
"""

from __future__ import annotations

import argparse

from runbot_hw.experiment.executors import ProcessExecutor
from runbot_research.learning import LearnWSpec, learn_w

PAPER_W = {"1": "0.05 (90 %)", "2": "0.075 (45 %)", "4": "0.1", "5": "0.05"}
"""The paper's hand-picked w: Exp. 1 (Fig. 8) for #1 and #2, Exp. 2 (Fig. 10) for #4 and #5."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=23)
    ap.add_argument("--seeds", default="0,100,200")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    specs = [LearnWSpec(None, track, args.trials, int(seed))
             for track in ("1", "2", "4", "5") for seed in args.seeds.split(",")]
    print("| track | paper's w | seed | falls before the first G | G in the 20 after it | "
          "later falls | learned w | level 60 s: UBC range, last 10 s |")
    print("|---|---|---|---|---|---|---|---|")
    for spec, r in zip(specs, ProcessExecutor(args.jobs).map(learn_w, specs), strict=True):
        trials = r["trials"]
        first = next((i for i, t in enumerate(trials) if t["reached_end"]), len(trials))
        before = [t for t in trials[:first] if t["fell"]]
        after = trials[first:first + 20]
        later = [t for t in after if t["fell"]]
        later_text = ", ".join(f"{t['section']} at w {t['w']:.3f}" for t in later) or "–"
        lvl = r["level"]
        print(f"| {spec.track} | {PAPER_W[spec.track]} | {spec.seed} | {len(before)} "
              f"({', '.join(t['section'] for t in before) or '–'}) | "
              f"{sum(t['reached_end'] for t in after)} of {len(after)} | "
              f"{later_text} | "
              f"{r['w_learned']:.3f} | {'fell' if lvl['fell'] else 'walked'}, "
              f"{lvl['ubc_deg_min']:.0f}–{lvl['ubc_deg_max']:.0f}°, "
              f"{lvl['ubc_deg_last_10s']:.0f}° |", flush=True)


if __name__ == "__main__":
    main()
