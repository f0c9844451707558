"""``runbot experiment``: the paper's experiments on the simulated RunBot."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from firmware_io.robot import UBC_RANGE_DEG
from runbot_hw.cli.common import add_out, add_settings, integer, number, positive, seed
from runbot_hw.errors import ConfigError
from runbot_hw.stages.ico import DEFAULTS as ICO_DEFAULTS
from runbot_hw.stages.ico import RANGES as ICO_RANGES


def register(sub: Any) -> None:
    exp = sub.add_parser(
        "experiment", help="the paper's experiments on the simulated RunBot",
        description="walks: level walks with the UBC at zero, logged for train-im. "
        "fig4: learning curves by input set. exp1: Fig. 8, section of fall per w. "
        "exp2: Fig. 10, UBC equilibrium over track position. report: walks, fig4, exp1 and "
        "exp2 with the defaults, written to docs/experiments.md with its figures. "
        "learn-w (beyond the paper): K trials in a row on one track, each from the w that "
        "ICO learning (runbot_hw.stages.ico) took from the falls before it. steepest: success "
        "on ramps of --slopes per fixed w (0 included) and for the w learned on each ramp. "
        "fig9: one logged walk up track #1 (--w, default 0.05; --seed), replayed and drawn "
        "as the paper's Fig. 9. fit: score the simulator's physical parameters (--grid) "
        "against the paper's numbers (runbot_hw.fit states the loss); each candidate's "
        "result goes to OUT/fit.jsonl as soon as it is scored, and a rerun skips what is "
        "there. lean-map (beyond the paper): the prediction error with the UBC held at "
        "--leans on ramps of --slopes, w = 0; where each slope's line crosses zero the UBC "
        "would settle (Fig. 10's 63° at 1.3° and 122° at 2.6°).")
    exp.add_argument("which", choices=("walks", "fig4", "exp1", "exp2", "report", "learn-w",
                                       "steepest", "fit", "fig9", "lean-map"),
                     help="the experiment to run")
    exp.add_argument("--track", action="append", metavar="N",
                     help="track of Table 1 (repeatable; exp1 default 1 and 2, exp2 4 and 5)")
    add_settings(exp, "config", "im", "w", sweep_w=True)
    exp.add_argument("--runs", type=integer(1, 100_000),
                     help="runs per setting (default 20; fit: 4 per Exp. 1 cell and per "
                          "Exp. 2 track; lean-map: 6 per slope and lean)")
    exp.add_argument("--jobs", type=integer(1, 256), default=2,
                     help="worker processes (default 2)")
    exp.add_argument("--cluster", metavar="ADDRESS",
                     help="run the trials as Ray tasks on this cluster instead (ray://HOST:PORT, "
                     "auto, or local for a Ray instance here); needs the 'cluster' extra")
    exp.add_argument("--logs", nargs="*", type=Path, metavar="LOG",
                     help="fig4: training logs (from `experiment walks`)")
    exp.add_argument("--epochs", type=integer(1, 10**7), default=1500,
                     help="fig4: epochs (default 1500)")
    exp.add_argument("--method", choices=("incremental", "batch"), default="incremental",
                     help="fig4: incremental backpropagation on 6000 patterns drawn from the "
                     "logs, as the paper trained (default; about 2.5 min per input set at 1500 "
                     "epochs), or batch iRPROP on all of them")
    exp.add_argument("--duration", type=positive, default=60.0, metavar="S",
                     help="walks: seconds each (default 60)")
    exp.add_argument("--slopes", type=_slopes, metavar="DEG[,DEG...]",
                     help="ramp slopes: steepest (default 1,2,3,4,5,6,8,10), lean-map "
                     "(default 0,1.3,2.6)")
    exp.add_argument("--leans", type=_leans, metavar="DEG[,DEG...]",
                     help="lean-map: UBC angles held besides its zero (default "
                     "25,40,70,85,100,115,130,145,157)")
    learn = exp.add_argument_group("learn-w")
    learn.add_argument("--trials", type=integer(1, 10_000), default=23,
                       help="trials in a row (default 23: up to 3 falls, then 20)")
    learn.add_argument("--seed", type=seed, default=0,
                       help="trial k runs with seed S + k (default 0); fig9: its seed; "
                       "lean-map: the first seed of each cell's runs")
    learn.add_argument("--mu", type=number(*ICO_RANGES["mu"]), default=ICO_DEFAULTS.mu,
                       help="ICO learning rate: Δw per unit of low-passed error at a fall "
                       f"(default {ICO_DEFAULTS.mu:g})")
    learn.add_argument("--tau", type=number(*ICO_RANGES["tau_s"]), default=ICO_DEFAULTS.tau_s,
                       metavar="S", help="the predictive signal's low-pass time constant "
                       f"(default {ICO_DEFAULTS.tau_s:g} s)")
    learn.add_argument("--lead", type=number(*ICO_RANGES["lead_s"]), default=ICO_DEFAULTS.lead_s,
                       metavar="S", help="read the predictive signal this long before the "
                       f"fall was detected, when it began (default {ICO_DEFAULTS.lead_s:g} s)")
    learn.add_argument("--log-dir", type=Path, metavar="DIR",
                       help="learn-w: log every trial into DIR (each log's metadata holds "
                       "its w; replay --check reproduces it)")
    learn.add_argument("--json", action="store_true",
                       help="one JSON object with a 'trials' list of "
                       "{w, reached_end, section, w_after}")
    fitting = exp.add_argument_group("fit")
    fitting.add_argument("--grid", default="accel_bw_hz=1600,10,5;v_as_per_ms2=0.2,0.1,0.05",
                         metavar="NAME=V[,V...][;NAME=...]",
                         help="candidates: every combination; names: accel_bw_hz (1600 is "
                         "nearly the ideal sensor), pitch_damping, trunk_com_x_m, trunk_com_z_m, "
                         "hip_gear_nm, hip_damping_nms, boom_mass_kg, ubc_lever_m, "
                         "foot_radius_m, accel_height_m (none = the model's), boom_drag_nsm, "
                         "boom_load_kg, v_as_per_ms2, v_as_at_rest; the rest stay at the shipped "
                         "simulator's (default "
                         "'accel_bw_hz=1600,10,5;v_as_per_ms2=0.2,0.1,0.05')")
    fitting.add_argument("--epochs-fit", type=integer(1, 10**6), default=60, metavar="N",
                         help="fit: incremental epochs of each IM (default 60, as the "
                         "shipped IM)")
    fitting.add_argument("--w0-runs", type=integer(1, 10**4), default=12, metavar="N",
                         help="fit: Exp. 1 runs at w = 0 per track, where w = 0 falls "
                         "(default 12; --runs sets the other cells)")
    fitting.add_argument("--walks", type=integer(2, 1000), default=10, metavar="N",
                         help="fit: level walks each IM is trained on (default 10, the "
                         "shipped IM's recipe; the last is held out)")
    fitting.add_argument("--walk-s", type=positive, default=40.0, metavar="S",
                         help="fit: seconds of each level walk (default 40, the recipe's)")
    add_out(exp, "folder for PNG, CSV and JSON (default logs/experiments)", metavar="DIR")
    exp.set_defaults(func=experiment_command)


def _leans(text: str) -> list[float]:
    convert = number(*UBC_RANGE_DEG)
    try:
        return [convert(item) for item in text.split(",")]
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"--leans {text!r}: {exc}") from None


def _slopes(text: str) -> list[float]:
    convert = number(0.0, 30.0)
    try:
        return [convert(item) for item in text.split(",")]
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"--slopes {text!r}: {exc}") from None


def _executor(args: argparse.Namespace) -> Any:
    """The local process pool, or the Ray cluster of --cluster (shut down at exit)."""
    from runbot_hw import experiments as ex

    if not args.cluster:
        return ex.ProcessExecutor(args.jobs)
    import atexit

    executor = ex.RayExecutor(args.cluster)
    atexit.register(executor.close)
    return executor


def _out_folder(out: Path | None, default: Path = Path("logs/experiments")) -> Path:
    folder = out or default
    if out is None:  # the default folder is made as needed; a given one must have a home
        folder.mkdir(parents=True, exist_ok=True)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: exists and is not a folder (experiment --out)")
    if not folder.parent.is_dir():
        raise ConfigError(f"{folder}: folder {folder.parent} does not exist (experiment --out)")
    folder.mkdir(exist_ok=True)
    return folder


def experiment_command(args: argparse.Namespace) -> int:
    from runbot_hw import experiments as ex
    from runbot_hw.progress import progress_bar

    if args.which == "learn-w":
        return _learn_w(args)
    if args.json:  # it used to be ignored: the table printed as if it had not been given
        raise ConfigError(f"experiment {args.which} --json: only learn-w prints JSON; "
                          f"{args.which} writes its results as JSON into --out")
    if args.which == "fit":
        return _fit(args)
    args.runs = args.runs or (6 if args.which == "lean-map" else 20)
    if args.which == "fig9":
        from runbot_hw import experiments as ex

        folder = _out_folder(args.out)
        f9 = ex.fig9(str(args.config) if args.config else None, folder / "fig9.png",
                     folder / "fig9-logs", seed=args.seed, w=args.w[0] if args.w else 0.05)
        print(f"{'reached G' if f9['reached_end'] else 'fell in ' + f9['section']} after "
              f"{f9['time_s']:.1f} s; part I {f9['part_i_s']:.1f} s (paper 4.6 s); N_UBC "
              f"{f9['n_ubc_late_part_i']:.2f} late in part I (paper: slightly below 1); error "
              f"positive on the slope in {f9['error_positive_on_slope']:.0%} of the ticks")
        print(f"plot: {folder / 'fig9.png'}; log: {f9['log']}")
        return 0
    out = _out_folder(args.out)
    executor = _executor(args)
    config = str(args.config) if args.config else None
    im = str(args.im) if args.im else None
    if args.which == "report":
        from runbot_hw.report import write_report

        path = write_report(executor, runs=args.runs, config=config, progress=progress_bar)
        print(f"report: {path}")
        return 0
    if args.which == "walks":
        logs = ex.training_walks(config, range(args.runs), args.duration, out / "walks",
                                 executor, progress_bar)
        print("\n".join(map(str, logs)))
        return 0
    if args.which == "fig4":
        from runbot_hw.plots import plot_curves

        if not args.logs:
            raise ConfigError("experiment fig4 needs --logs LOG ... (from `experiment walks`)")
        rows, curves, held_out = ex.fig4(args.logs, epochs=args.epochs, method=args.method,
                                         executor=executor, progress=progress_bar)
        for row in rows:
            print(f"{row['inputs']:8s} train MSE {row['train_mse']:.5f}  "
                  f"held-out MSE {row['test_mse']:.5f}")
        plot_curves(curves, out / "fig4.png", "Fig. 4: IM learning curves by input set",
                    held_out)
        (out / "fig4.json").write_text(json.dumps(rows, indent=1))
        print(f"plot: {out / 'fig4.png'}")
        return 0
    if args.which == "lean-map":
        from runbot_hw import lean_map

        result = lean_map.lean_map(config, args.slopes or lean_map.SLOPES,
                                   args.leans or lean_map.LEANS, args.runs, executor, im=im,
                                   progress=progress_bar, first_seed=args.seed)
        (out / "lean-map.json").write_text(json.dumps(result, indent=1))
        lean_map.plot(result, out / "lean-map.png")
        for slope, lean in result["settles_deg"].items():
            paper = result["paper_settled_deg"].get(slope)
            where = "no held angle (the error stays on one side)" if lean is None \
                else f"{lean:.1f}°"
            print(f"{slope}° ramp: the UBC would settle at {where}"
                  + ("" if paper is None else f" (paper, Fig. 10: {paper:g}°)"))
        print(f"plot: {out / 'lean-map.png'}; table: {out / 'lean-map.json'}")
        return 0
    if args.which == "steepest":
        ws = sorted({0.0, *(args.w or [0.025, 0.05, 0.1])})
        slopes = args.slopes or [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0]
        result = ex.steepest(config, slopes, ws, args.runs, executor, im=im,
                             progress=progress_bar)
        (out / "steepest.json").write_text(json.dumps(result, indent=1))
        ex.plot_steepest(result, out / "steepest.png")
        for controller, slope in result["steepest"].items():
            learned = [r["w"] for r in result["rows"] if r["controller"] == controller
                       and "w" in r]
            extra = f" (learned w: {', '.join(f'{w:.3f}' for w in learned)})" if learned else ""
            print(f"{controller:10s} steepest slope climbed in >= 80 %: "
                  f"{'none' if slope is None else f'{slope:g}°'}{extra}")
        print(f"plot: {out / 'steepest.png'}; table: {out / 'steepest.json'}")
        return 0
    if args.which == "exp1":
        tracks = args.track or ["1", "2"]
        ws = args.w or [0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2]
        table = ex.exp1(config, tracks, ws, args.runs, executor, im=im, progress=progress_bar)
        (out / "exp1.json").write_text(json.dumps(table, indent=1))
        ex.write_exp1_csv(table, out / "exp1.csv")
        ex.plot_exp1(table, out / "exp1.png")
        for c in table["cells"]:
            low, high = c["success_95"]
            print(f"track {c['track']} w={c['w']:<6g} success {c['success']:5.0%} "
                  f"(95 % {low:.0%}–{high:.0%})  "
                  + " ".join(f"{k}:{v}" for k, v in c["counts"].items() if v))
        print(f"plot: {out / 'exp1.png'}; table: {out / 'exp1.csv'}")
        return 0
    settings = list(ex.EXP2_SETTINGS)
    if args.track:
        settings = [(t, w) for t in args.track for w in (args.w or [0.05])]
    result = ex.exp2(config, settings, args.runs, executor, im=im, progress=progress_bar)
    (out / "exp2.json").write_text(json.dumps(result))
    ex.plot_exp2(result, out / "exp2.png")
    for c in result["curves"]:
        eq, lvl, sd = c["equilibrium_part_iv_deg"], c["level_mean_deg"], \
            c["equilibrium_runs_std_deg"]
        print(f"track {c['track']} w={c['w']:g}: {c['n']} of {args.runs} reached G; "
              f"UBC in part IV {eq if eq is None else f'{eq:.1f}°'}"
              f"{'' if sd is None else f' (runs spread {sd:.1f}°)'}, "
              f"on the level {lvl if lvl is None else f'{lvl:.1f}°'}")
    print(f"plot: {out / 'exp2.png'}")
    return 0


def _learn_w(args: argparse.Namespace) -> int:
    from runbot_hw import experiments as ex
    from runbot_hw.progress import progress_bar

    if not args.track or len(args.track) != 1:
        raise ConfigError("experiment learn-w needs exactly one --track N")
    w0 = args.w[0] if args.w else 0.0
    spec = ex.LearnWSpec(str(args.config) if args.config else None, args.track[0],
                         args.trials, args.seed, w0, args.mu, args.tau, lead_s=args.lead,
                         im=str(args.im) if args.im else None,
                         log_dir=str(args.log_dir) if args.log_dir else None)
    if args.log_dir is not None and not args.log_dir.is_dir():
        raise ConfigError(f"{args.log_dir}: not a folder (experiment learn-w --log-dir)")
    result = ex.learn_w(spec, None if args.json else progress_bar)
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


def _fit(args: argparse.Namespace) -> int:
    from runbot_hw import fit
    from runbot_hw.progress import progress_bar

    candidates = fit.parse_grid(args.grid)
    out = _out_folder(args.out, Path("logs/experiments/fit"))
    runs = args.runs or 4
    settings = fit.FitSettings(runs=runs, exp2_runs=runs, w0_runs=args.w0_runs,
                               walks=args.walks, walk_s=args.walk_s,
                               epochs=args.epochs_fit,
                               config=str(args.config) if args.config else None)

    def show(row: dict[str, Any]) -> None:
        if "error" in row:
            print(f"failed        {row['key']}  ({row['error']})", flush=True)
            return
        terms = " ".join(f"{k} {v:.2f}" for k, v in row["terms"].items())
        print(f"loss {row['loss']:7.2f}  {row['key']}  ({terms})", flush=True)

    print(f"fit: {len(candidates)} candidates, {settings.runs} runs per Exp. 1 cell, "
          f"results in {out / 'fit.jsonl'}", flush=True)
    rows = fit.fit(candidates, settings, out, _executor(args), progress_bar,
                   on_result=show)
    fit.plot_fit(rows, out / "fit.png")
    best = rows[0]
    print(f"best: {best['key']} loss {best['loss']:.2f}; plot: {out / 'fit.png'}")
    return 0
