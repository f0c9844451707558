"""One simulator candidate measured as the report measures the default: the shipped recipe
trains its IM, then Exp. 1 and Exp. 2 run with it (docs/experiments.md, "The boom's mass and
drag" and "The UBC's lever"). Where ``runbot experiment fit`` scores many candidates coarsely
(four runs a cell, w up to 0.1), this scores one as the report would.

    .venv/bin/python -m runbot_research.studies.sim_candidate OUT [NAME=VALUE ...] [--runs 20]

NAME=VALUE are ``sim://`` options (``boom_drag_nsm=0.15``, ``ubc_lever_m=0.04``, the
ground's ``irregularity`` scale) or the accelerometer chain's calibration (``v_as_at_rest``,
``v_as_per_ms2``); none is the default simulator. Steps: ten 40 s level walks at the UBC's
zero (speed, cadence); the IM by ``train-im --method incremental --epochs 60 --max-patterns
6000 --restarts 2 --center-bias`` (``--epochs``, ``--restarts``); Exp. 1 on tracks #1 and #2
at w = 0 … 0.15; the UBC's equilibrium in part IV of track #4 at w = 0.1 and #5 at w = 0.05
(Exp. 2 as the paper ran it, ten runs each; ``experiments.exp2``'s measure, the report's);
the UBC on the level over 60 s at Exp. 2's two w (four seeds each; from 10 s on against its
zero, raw and as 1 s means: the must-show is ±10°). Writes OUT/result.json; about 2.5 minutes
on 2 cores (the IM at 1500 epochs adds about 2.5 minutes per restart).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from firmware_io import BoardConfigError, open_board
from firmware_io.sim.board import UBC_ZERO_DEG
from firmware_io.sim.physics import NAMES as PHYSICS_NAMES
from runbot_hw.experiment.executors import ProcessExecutor
from runbot_hw.experiment.paper import (
    EXP2_SETTINGS,
    TrialSpec,
    exp1,
    exp2,
    run_all,
    trial_of,
    walk_results,
)
from runbot_hw.experiment.trial import sim_url
from runbot_hw.offline.im_training import load_dataset, train, weights_yaml
from runbot_hw.yaml_files import write_yaml
from runbot_research.fit import success_by_cell, w0_sections

W_GRID = [0.0, 0.025, 0.05, 0.075, 0.1, 0.15]
CHAIN = ("v_as_per_ms2", "v_as_at_rest")
"""The accelerometer chain's calibration (runbot_research/fit.py), not ``sim://`` options."""
OPTIONS = (*PHYSICS_NAMES, "irregularity", "noise", *CHAIN)
LEVEL_S, LEVEL_FROM_S, LEVEL_SEEDS, LEVEL_BAND_DEG = 60.0, 10.0, 4, 10.0
"""The level must-show: the UBC within ±10° of its zero over a 60 s walk, once settled."""


def level_trial(spec: TrialSpec) -> dict[str, Any]:
    """A level walk: the UBC against its zero from LEVEL_FROM_S on, raw and as 1 s means."""
    result = trial_of(spec)
    t = np.asarray(result.series.t_s)
    ubc = np.asarray(result.series.ubc_deg)[t >= LEVEL_FROM_S] - UBC_ZERO_DEG
    per_s = round(1.0 / (t[1] - t[0]))
    mean_1s = np.convolve(ubc, np.ones(per_s) / per_s, mode="valid") if len(ubc) >= per_s \
        else ubc
    return {"fell": result.outcome.fell,
            "raw_deg": [float(ubc.min()), float(ubc.max())] if len(ubc) else None,
            "mean_1s_deg": [float(mean_1s.min()), float(mean_1s.max())] if len(ubc) else None}


def level_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Over the runs: how many fell, the widest raw and 1 s mean range, and whether every run
    stayed within the band."""
    kept = [r for r in runs if r["raw_deg"] is not None]
    widest = {key: [min(r[key][0] for r in kept), max(r[key][1] for r in kept)]
              if kept else None for key in ("raw_deg", "mean_1s_deg")}
    return {"runs": len(runs), "fell": sum(r["fell"] for r in runs), **widest,
            "within_band": bool(kept) and not any(r["fell"] for r in runs) and all(
                max(abs(r["raw_deg"][0]), abs(r["raw_deg"][1])) <= LEVEL_BAND_DEG
                for r in kept)}


def option(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or name not in OPTIONS:
        raise argparse.ArgumentTypeError(f"{text!r}: want NAME=VALUE, NAME one of "
                                         f"{', '.join(OPTIONS)}")
    return name, float(value)


def numbers(text: str) -> list[float]:
    """A comma-separated list of finite numbers (``--slopes 0.6,1.3``)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: want numbers separated by commas") from None
    if not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be finite")
    return values


def candidate_parser(doc: str) -> argparse.ArgumentParser:
    """The arguments every candidate script takes: OUT and the ``sim://`` options."""
    parser = argparse.ArgumentParser(description=doc,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path)
    parser.add_argument("options", nargs="*", type=option, metavar="NAME=VALUE")
    return parser


def prepare(parser: argparse.ArgumentParser, options: list[tuple[str, float]], out: Path,
            track: str, slopes: list[float] | None = None
            ) -> tuple[tuple[tuple[str, float], ...], str | None]:
    """The ``sim://`` options, checked by the board on ``track`` (at each of ``slopes``), and
    the chain's as OUT/calibration.yaml (robot 0's exact calibration with that chain, as the
    fit writes it; None when none was given). Everything is checked before OUT is made."""
    from runbot_research.fit import PARAMETERS, calibration_file

    board = tuple((n, v) for n, v in options if n not in CHAIN)
    chain = {n: v for n, v in options if n in CHAIN}
    for name, value in chain.items():
        lo, hi = PARAMETERS[name].lo, PARAMETERS[name].hi
        if not lo <= value <= hi:
            parser.error(f"{name}={value:g} is outside {lo:g}–{hi:g} {PARAMETERS[name].unit}")
    urls: list[dict[str, float]] = [{}] if slopes is None else [{"slope": x} for x in slopes]
    for url in urls:
        check_board(parser, board, track, **url)
    out_folder(parser, out)
    return board, str(calibration_file(chain, out)) if chain else None


def ramp_arguments(parser: argparse.ArgumentParser, runs: int, slopes: list[float],
                   im_help: str) -> None:
    """The arguments of a script that runs ramps: --runs, --slopes, --jobs, --im."""
    parser.add_argument("--runs", type=int, default=runs, help="runs per setting")
    parser.add_argument("--slopes", type=numbers, default=slopes)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--im", type=Path, metavar="YAML", help=im_help)


def check_ramps(parser: argparse.ArgumentParser, args: argparse.Namespace
                ) -> tuple[tuple[tuple[str, float], ...], str | None]:
    """``ramp_arguments``' values checked, then ``prepare`` on the ramps of --slopes."""
    if args.runs < 1 or args.jobs < 1:
        parser.error("--runs and --jobs must be at least 1")
    if args.im is not None:
        from runbot_hw.config.run_config import load_im
        from runbot_hw.errors import RunbotError

        try:
            load_im(args.im)
        except RunbotError as exc:
            parser.error(str(exc))
    from firmware_io.sim.tracks import RAMP

    return prepare(parser, args.options, args.out, RAMP, args.slopes)


def check_board(parser: argparse.ArgumentParser, board: tuple[tuple[str, float], ...],
                track: str, **url: float) -> None:
    """The board checks each value's range, once here rather than in every worker."""
    try:
        open_board(sim_url(track, 0, **url, **dict(board)))
    except BoardConfigError as exc:
        parser.error(str(exc))


def out_folder(parser: argparse.ArgumentParser, out: Path) -> None:
    """OUT as a folder, made if missing; a file there, or one that cannot be made, is refused."""
    if out.exists() and not out.is_dir():
        parser.error(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        parser.error(f"{out}: cannot make the folder: {exc.strerror or exc}")


def main() -> None:
    from runbot_research.fit import FitSettings

    recipe = FitSettings()  # the shipped IM's recipe, as the fit trains each candidate's
    parser = candidate_parser(__doc__)
    parser.add_argument("--runs", type=int, default=20, help="Exp. 1 runs per cell")
    parser.add_argument("--epochs", type=int, default=recipe.epochs,
                        help=f"the IM's incremental epochs (default {recipe.epochs}, the "
                        "shipped recipe; the paper trained about 2000)")
    parser.add_argument("--restarts", type=int, default=recipe.restarts,
                        help=f"the IM's seeds (default {recipe.restarts})")
    args = parser.parse_args()
    if min(args.runs, args.epochs, args.restarts) < 1:
        parser.error("--runs, --epochs and --restarts must be at least 1")
    board, calibration = prepare(parser, args.options, args.out, "level")
    executor = ProcessExecutor(2)
    t0 = time.perf_counter()
    walks = walk_results(None, range(recipe.walks), recipe.walk_s, args.out / "walks", executor,
                         None, calibration, board)
    logs = [Path(r["log"]) for r in walks]
    result: dict[str, Any] = {
        "options": dict(args.options), "im_epochs": args.epochs,
        "walks_fell": sum(r["fell"] for r in walks),
        "speed_mps": float(np.mean([r["mean_speed_mps"] for r in walks])),
        "cadence_hz": float(np.mean([r["steps"] / r["time_s"] for r in walks]))}
    trained = train(load_dataset(logs), inputs="both", method="incremental",
                    epochs=args.epochs, max_patterns=recipe.max_patterns, restarts=args.restarts,
                    center_bias=True)
    im = args.out / "im.yaml"
    write_yaml(im, weights_yaml(trained, "candidate", logs, "incremental", args.epochs),
               f"IM of the candidate {dict(board)}, by the shipped recipe")
    result["im_train_mse"] = trained.train_mse
    table = exp1(None, ["1", "2"], W_GRID, args.runs, executor, im=str(im),
                 calibration=calibration, board=board)
    result["exp1"] = success_by_cell(table["cells"])
    result["w0_sections"] = w0_sections(table["cells"])
    for curve in exp2(None, list(EXP2_SETTINGS), 10, executor, im=str(im),
                      calibration=calibration, board=board)["curves"]:
        result[f"exp2_{curve['track']}_deg"] = curve["equilibrium_part_iv_deg"]
        result[f"exp2_{curve['track']}_reached"] = curve["n"]
    result["level"] = {}
    for _track, w in EXP2_SETTINGS:
        specs = [TrialSpec(None, "level", seed, w, LEVEL_S, im=str(im), calibration=calibration,
                           board=board) for seed in range(LEVEL_SEEDS)]
        result["level"][f"{w:g}"] = level_summary(
            run_all(specs, executor, f"level w={w:g}", fn=level_trial))
    result["seconds"] = time.perf_counter() - t0
    (args.out / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
