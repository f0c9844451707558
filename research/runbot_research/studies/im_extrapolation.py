"""Why an IM that fits the level as well as the shipped one may not climb: what it predicts on
the slope.

    .venv/bin/python -m runbot_research.studies.im_extrapolation [--seed 0] [--im F.yaml ...]

1. Three level walks at w = 0 (seeds 0-2) and one walk up track #1 at w = 0 (seed 3, which
   falls back), logged.
2. An IM learned by the EKF rule (stages.internal_model.ekf_step, the settings of
   ``--im-method ekf``) from a fresh random 12-3-1 over the first walk's patterns, in order,
   one pass: what ``--learn-im --im-method ekf`` does in the loop at w = 0. The same from the 8
   motor inputs alone.
3. Their MSE on each level walk (held out except the first) against the shipped IM's, and
   their mean prediction error a_AS − a_IM on track #1 by fifths of the walk up to the fall:
   the body controller leans on that error, so an IM that predicts the slope leaves it none.
   ``--im`` adds IM files to the table (any input set or delays).
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from runbot_hw.config.run_config import load_im
from runbot_hw.controller.stages.internal_model import (
    MOTOR_INPUTS,
    IMLearning,
    IMWeights,
    ekf_step,
    forward,
    initial_cov,
)
from runbot_hw.experiment.trial import run_trial
from runbot_hw.offline.im_training import Dataset, load_dataset
from runbot_research.studies.online_im import BASE, CONFIG, random_im


def walk(track: str, seed: int, log_dir: Path) -> Dataset:
    config = CONFIG.replace(log_dir=log_dir / f"{track}-{seed}")
    result = run_trial(config, track=track, seed=seed, duration_s=60.0,
                       pipeline=BASE.with_w(0.0))
    assert result.log is not None
    return load_dataset([result.log], skip_s=0.0)


def rows(data: Dataset, im: IMWeights) -> list[tuple[float, ...]]:
    return [tuple(r) for r in data.columns(im.inputs).tolist()]


def learn(data: Dataset, im: IMWeights) -> IMWeights:
    learning = IMLearning(method="ekf")
    cov = initial_cov(im, learning)
    for x, y in zip(rows(data, im), data.y.tolist()):
        im, cov = ekf_step(im, cov, x, y, learning)
    return im


def errors(data: Dataset, im: IMWeights) -> np.ndarray:
    """a_AS − a_IM per pattern (a delayed input from the same log, Dataset.columns)."""
    return data.y - np.array([forward(im, x) for x in rows(data, im)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="the random IM's seed")
    ap.add_argument("--im", type=Path, nargs="*", default=[], help="more IM files to compare")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        level = [walk("level", s, Path(tmp)) for s in range(3)]
        slope = walk("1", 3, Path(tmp))
    both = random_im(args.seed, BASE.im)
    motor_like = replace(BASE.im, inputs=MOTOR_INPUTS,
                         hidden=tuple(row[:len(MOTOR_INPUTS)] + row[-1:] for row in
                                      BASE.im.hidden))
    models = {"shipped IM": BASE.im, "EKF, all 12 inputs": learn(level[0], both),
              "EKF, motor inputs only": learn(level[0], random_im(args.seed, motor_like)),
              **{str(path): load_im(path) for path in args.im}}
    print("| IM | MSE, level seed 0 (learned on) / 1 / 2 | track #1 at w = 0: mean a_AS − a_IM "
          "by fifths up to the fall |")
    print("|---|---|---|")
    for name, im in models.items():
        mses = " / ".join(f"{float(np.mean(errors(d, im)[500:] ** 2)):.4f}" for d in level)
        e = errors(slope, im)
        fifths = " / ".join(f"{float(np.mean(part)):+.3f}" for part in np.array_split(e, 5))
        print(f"| {name} | {mses} | {fifths} |", flush=True)


if __name__ == "__main__":
    main()
