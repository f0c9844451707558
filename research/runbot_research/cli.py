"""The research subcommands of ``runbot experiment`` (fit, lean-map, learn-w, steepest,
report), each registered through the entry-point group ``runbot_hw.experiments``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from firmware_io.robot import UBC_RANGE_DEG
from runbot_hw.cli.common import integer, number, positive
from runbot_hw.cli.experiment import (
    add_trial_options,
    begin_outputs_in,
    config_name,
    executor,
    im_name,
    out_folder,
    value_list,
    write_json,
)
from runbot_hw.controller.stages.ico import DEFAULTS as ICO_DEFAULTS
from runbot_hw.controller.stages.ico import RANGES as ICO_RANGES
from runbot_hw.errors import ConfigError
from runbot_hw.progress import progress_bar


def _pool(args: argparse.Namespace) -> Any:
    import runbot_research

    return executor(args, modules=(runbot_research,))


# -- fit -------------------------------------------------------------------------------------

def register_fit(kinds: Any) -> None:
    p = kinds.add_parser("fit", help="score the simulator's physical parameters against the "
                         "paper's numbers",
                         description="Score candidate physical parameters of the simulated "
                         "RunBot (--grid: every combination) against the paper's numbers with "
                         "the loss runbot_research.fit states. Each candidate's IM is trained "
                         "as the shipped one was; each result goes to OUT/fit.jsonl as soon as "
                         "it is scored, and a rerun skips what is there.")
    add_trial_options(p, "runs per Exp. 1 cell and per Exp. 2 track (default 4)",
                      out_help="folder for fit.jsonl and fit.png (default "
                      "logs/experiments/fit)", seeds=False)
    p.add_argument("--grid", default="accel_bw_hz=1600,10,5;v_as_per_ms2=0.2,0.1,0.05",
                   metavar="NAME=V[,V...][;NAME=...]",
                   help="candidates: every combination; names: accel_bw_hz (1600 is nearly "
                   "the ideal sensor), pitch_damping, trunk_com_x_m, trunk_com_z_m, "
                   "hip_gear_nm, hip_damping_nms, boom_mass_kg, ubc_lever_m, foot_radius_m, "
                   "accel_height_m (none = the model's), boom_drag_nsm, boom_load_kg, "
                   "v_as_per_ms2, v_as_at_rest; the rest stay at the shipped simulator's "
                   "(default "
                   "'accel_bw_hz=1600,10,5;v_as_per_ms2=0.2,0.1,0.05')")
    p.add_argument("--epochs-fit", type=integer(1, 10**6), default=60, metavar="N",
                   help="incremental epochs of each IM (default 60, as the shipped IM)")
    p.add_argument("--w0-runs", type=integer(1, 10**4), default=12, metavar="N",
                   help="Exp. 1 runs at w = 0 per track, where w = 0 falls (default 12)")
    p.add_argument("--walks", type=integer(2, 1000), default=10, metavar="N",
                   help="level walks each IM is trained on (default 10; the last is held out)")
    p.add_argument("--walk-s", type=positive, default=40.0, metavar="S",
                   help="seconds of each level walk (default 40)")
    p.set_defaults(func=_fit)


def _fit(args: argparse.Namespace) -> int:
    from runbot_research import fit

    candidates = fit.parse_grid(args.grid)
    out = out_folder(args.out, Path("logs/experiments/fit"))
    runs = args.runs or 4
    settings = fit.FitSettings(runs=runs, exp2_runs=runs, w0_runs=args.w0_runs,
                               walks=args.walks, walk_s=args.walk_s, epochs=args.epochs_fit,
                               config=config_name(args))

    def show(row: dict[str, Any]) -> None:
        if "error" in row:
            print(f"failed        {row['key']}  ({row['error']})", flush=True)
            return
        terms = " ".join(f"{k} {v:.2f}" for k, v in row["terms"].items())
        print(f"loss {row['loss']:7.2f}  {row['key']}  ({terms})", flush=True)

    print(f"fit: {len(candidates)} candidates, {settings.runs} runs per Exp. 1 cell, "
          f"results in {out / 'fit.jsonl'}", flush=True)
    rows = fit.fit(candidates, settings, out, _pool(args), progress_bar, on_result=show)
    fit.plot_fit(rows, out / "fit.png")
    best = rows[0]
    print(f"best: {best['key']} loss {best['loss']:.2f}; plot: {out / 'fit.png'}")
    return 0


# -- lean-map --------------------------------------------------------------------------------

def register_lean_map(kinds: Any) -> None:
    p = kinds.add_parser("lean-map", help="the prediction error with the UBC held at each lean "
                         "on each slope",
                         description="The body controller's prediction error with the UBC "
                         "held at --leans on ramps of --slopes, w = 0; where each slope's "
                         "line crosses zero the UBC would settle (the paper's Fig. 10: 63° at "
                         "1.3° and 122° at 2.6°).")
    add_trial_options(p, "runs per slope and lean (default 6)")
    p.add_argument("--slopes", type=value_list("--slopes", 0.0, 30.0), metavar="DEG[,DEG...]",
                   help="ramp slopes (default 0,1.3,2.6)")
    p.add_argument("--leans", type=value_list("--leans", *UBC_RANGE_DEG),
                   metavar="DEG[,DEG...]", help="UBC angles held besides its zero (default "
                   "25,40,70,85,100,115,130,145,157)")
    p.set_defaults(func=_lean_map)


def _lean_map(args: argparse.Namespace) -> int:
    from runbot_research import lean_map

    out = out_folder(args.out)
    begin_outputs_in(out, ("lean-map.json", "lean-map.png"), args)
    result = lean_map.lean_map(config_name(args), args.slopes or lean_map.SLOPES,
                               args.leans or lean_map.LEANS, args.runs or 6, _pool(args),
                               im=im_name(args), progress=progress_bar, first_seed=args.seed)
    write_json(out / "lean-map.json", result)
    lean_map.plot(result, out / "lean-map.png")
    for slope, lean in result["settles_deg"].items():
        paper = result["paper_settled_deg"].get(slope)
        where = "no held angle (the error stays on one side)" if lean is None \
            else f"{lean:.1f}°"
        print(f"{slope}° ramp: the UBC would settle at {where}"
              + ("" if paper is None else f" (paper, Fig. 10: {paper:g}°)"))
    print(f"plot: {out / 'lean-map.png'}; table: {out / 'lean-map.json'}")
    return 0


# -- learn-w ---------------------------------------------------------------------------------

def register_learn_w(kinds: Any) -> None:
    p = kinds.add_parser("learn-w", help="learn w by ICO learning from the falls, trial after "
                         "trial", description="K trials in a row on one track, each from the "
                         "w that ICO learning took from the falls before it; then 60 s on the "
                         "level at the learned w.")
    p.add_argument("--track", action="append", metavar="N", help="the track (exactly one)")
    add_trial_options(p, None, sweep_w=False)
    p.add_argument("--trials", type=integer(1, 10_000), default=23,
                   help="trials in a row (default 23: up to 3 falls, then 20)")
    p.add_argument("--mu", type=number(*ICO_RANGES["mu"]), default=ICO_DEFAULTS.mu,
                   help="ICO learning rate: Δw per unit of low-passed error at a fall "
                   f"(default {ICO_DEFAULTS.mu:g})")
    p.add_argument("--tau", type=number(*ICO_RANGES["tau_s"]), default=ICO_DEFAULTS.tau_s,
                   metavar="S", help="the predictive signal's low-pass time constant "
                   f"(default {ICO_DEFAULTS.tau_s:g} s)")
    p.add_argument("--lead", type=number(*ICO_RANGES["lead_s"]), default=ICO_DEFAULTS.lead_s,
                   metavar="S", help="read the predictive signal this long before the fall "
                   f"was detected, when it began (default {ICO_DEFAULTS.lead_s:g} s)")
    p.add_argument("--log-dir", type=Path, metavar="DIR",
                   help="log every trial into DIR (each log's metadata holds its w; replay "
                   "--check reproduces it)")
    p.add_argument("--json", action="store_true", help="one JSON object with a 'trials' list "
                   "of {w, reached_end, section, w_after}")
    p.set_defaults(func=_learn_w)


def _learn_w(args: argparse.Namespace) -> int:
    from runbot_research.learning import LearnWSpec, learn_w

    if not args.track or len(args.track) != 1:
        raise ConfigError("experiment learn-w needs exactly one --track N")
    if args.log_dir is not None and not args.log_dir.is_dir():
        raise ConfigError(f"{args.log_dir}: not a folder (experiment learn-w --log-dir)")
    spec = LearnWSpec(config_name(args), args.track[0], args.trials, args.seed,
                      args.w if args.w is not None else 0.0, args.mu, args.tau,
                      lead_s=args.lead, im=im_name(args),
                      log_dir=str(args.log_dir) if args.log_dir else None)
    result = learn_w(spec, None if args.json else progress_bar)
    if args.json:
        print(json.dumps(result))
        return 0
    for row in result["trials"]:
        outcome = "G" if row["reached_end"] else (
            f"fell {row['fall_direction']} in {row['section']}" if row["fell"]
            else f"walking in {row['section']}")
        print(f"trial {row['trial']:3d}  w = {row['w']:.4f}  {outcome:22s}  "
              f"w after = {row['w_after']:.4f}")
    reached = sum(r["reached_end"] for r in result["trials"])
    level = result["level"]
    print(f"track {spec.track}: reached G in {reached} of {spec.trials}; "
          f"learned w = {result['w_learned']:.4f}; 60 s on the level at it: "
          f"{'fell' if level['fell'] else 'walked'}, UBC {level['ubc_deg_min']:.1f}–"
          f"{level['ubc_deg_max']:.1f}°, {level['ubc_deg_last_10s']:.1f}° over the last 10 s")
    return 0


# -- steepest --------------------------------------------------------------------------------

def register_steepest(kinds: Any) -> None:
    p = kinds.add_parser("steepest", help="the steepest ramp each fixed w and the learned w "
                         "climb", description="Success on ramps of --slopes per fixed w (0 "
                         "included), for the w ICO learned on each ramp, and for the IM "
                         "learning online at the best fixed w.")
    add_trial_options(p, "runs per slope and controller (default 20)")
    p.add_argument("--slopes", type=value_list("--slopes", 0.0, 30.0), metavar="DEG[,DEG...]",
                   help="ramp slopes (default 1,2,3,4,5,6,8,10)")
    p.set_defaults(func=_steepest)


def _steepest(args: argparse.Namespace) -> int:
    from runbot_research.learning import plot_steepest, steepest

    out = out_folder(args.out)
    begin_outputs_in(out, ("steepest.json", "steepest.png"), args)
    ws = sorted({0.0, *(args.w or [0.025, 0.05, 0.1])})
    slopes = args.slopes or [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0]
    result = steepest(config_name(args), slopes, ws, args.runs or 20, _pool(args),
                      im=im_name(args), progress=progress_bar, first_seed=args.seed)
    write_json(out / "steepest.json", result)
    plot_steepest(result, out / "steepest.png")
    for controller, slope in result["steepest"].items():
        learned = [r["w"] for r in result["rows"] if r["controller"] == controller
                   and "w" in r]
        extra = f" (learned w: {', '.join(f'{w:.3f}' for w in learned)})" if learned else ""
        print(f"{controller:10s} steepest slope climbed in >= 80 %: "
              f"{'none' if slope is None else f'{slope:g}°'}{extra}")
    print(f"plot: {out / 'steepest.png'}; table: {out / 'steepest.json'}")
    return 0


# -- report ----------------------------------------------------------------------------------

def register_report(kinds: Any) -> None:
    p = kinds.add_parser("report", help="every experiment with its defaults, written to "
                         "docs/experiments.md", description="Training walks, Fig. 4, Exp. 1, "
                         "Exp. 2, Fig. 9 and the lean map with their defaults, written to "
                         "docs/experiments.md (in the working folder) with its figures in "
                         "docs/figures/, the paper's numbers beside the simulator's.")
    add_trial_options(p, "runs per setting (default 20)", seeds=False)
    p.set_defaults(func=_report)


def _report(args: argparse.Namespace) -> int:
    from runbot_research.report import write_report

    path = write_report(_pool(args), runs=args.runs or 20, config=config_name(args),
                        progress=progress_bar)
    print(f"report: {path}")
    return 0
