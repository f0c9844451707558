"""``runbot experiment``: the paper's experiments on the simulated RunBot, one subcommand each
(walks, fig4, exp1, exp2, fig9). Other packages add theirs through the entry-point group
:data:`ENTRY_POINT_GROUP`: each entry point is a function that takes the subparsers and adds
one parser (the research package adds fit, lean-map, learn-w, steepest and report)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType
from typing import Any

from runbot_hw.cli.common import (
    add_out,
    add_settings,
    check_output,
    integer,
    log,
    number,
    positive,
    seed,
)
from runbot_hw.errors import ConfigError

ENTRY_POINT_GROUP = "runbot_hw.experiments"
DEFAULT_OUT = Path("logs/experiments")
PLUGINS: dict[str, str] = {}
"""The experiments that entry points added, by name: where each came from."""


def register(sub: Any) -> None:
    exp = sub.add_parser(
        "experiment", help="the paper's experiments on the simulated RunBot",
        description="The paper's experiments on the simulated RunBot (sim://), over a process "
        "pool or a Ray cluster. `runbot experiment NAME --help` explains each.")
    kinds = exp.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    for add in (_add_walks, _add_fig4, _add_exp1, _add_exp2, _add_fig9):
        add(kinds)
    for point in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda p: p.name):
        try:
            point.load()(kinds)
            PLUGINS[point.name] = point.value
        except Exception as exc:  # a broken plug-in must not take the product's commands down
            log.warning(f"experiment {point.name} ({point.value}) not loaded: {exc}")


# -- what every experiment shares ------------------------------------------------------------

def add_trial_options(parser: argparse.ArgumentParser, runs_help: str | None, *,
                      sweep_w: bool = True, out_help: str | None = None,
                      seeds: bool = True) -> None:
    """The options of an experiment that runs trials: the settings, --runs and (``seeds``)
    their first --seed, where they run (--jobs, --cluster) and the output folder; no --runs
    where ``runs_help`` is None."""
    add_settings(parser, "config", "im", "w", sweep_w=sweep_w)
    if runs_help is not None:
        parser.add_argument("--runs", type=integer(1, 100_000), help=runs_help)
    if seeds:
        parser.add_argument("--seed", type=seed, default=0,
                            help="the first run's seed; run k has seed S + k (default 0)")
    parser.add_argument("--jobs", type=integer(1, 256), default=2,
                        help="worker processes (default 2)")
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run the trials as Ray tasks on this cluster instead "
                        "(ray://HOST:PORT, auto, or local for a Ray instance here); needs the "
                        "'cluster' extra")
    add_out(parser, out_help or f"folder for PNG, CSV and JSON (default {DEFAULT_OUT})",
            metavar="DIR")


def value_list(name: str, lo: float, hi: float) -> Any:
    """An argparse type: comma-separated numbers in [lo, hi], errors naming ``name``."""
    convert = number(lo, hi)

    def parse(text: str) -> list[float]:
        try:
            return [convert(item) for item in text.split(",")]
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{name} {text!r}: {exc}") from None

    return parse


def executor(args: argparse.Namespace, modules: Sequence[ModuleType] = ()) -> Any:
    """The local process pool, or the Ray cluster of --cluster (shut down at exit);
    ``modules``: packages beyond runbot_hw and firmware_io the trials' code lives in."""
    from runbot_hw.experiment.executors import ProcessExecutor, RayExecutor

    if not args.cluster:
        return ProcessExecutor(args.jobs)
    import atexit

    pool = RayExecutor(args.cluster, modules=modules)
    atexit.register(pool.close)
    return pool


def out_folder(out: Path | None, default: Path = DEFAULT_OUT) -> Path:
    """The output folder: the default one is made as needed, a given one must have a home."""
    folder = out or default
    if out is None:
        folder.mkdir(parents=True, exist_ok=True)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: exists and is not a folder (experiment --out)")
    if not folder.parent.is_dir():
        raise ConfigError(f"{folder}: folder {folder.parent} does not exist (experiment --out)")
    folder.mkdir(exist_ok=True)
    return folder


def begin_outputs_in(out: Path, names: Sequence[str], args: argparse.Namespace,
                     logs: Sequence[Path] = ()) -> None:
    """Before an experiment runs: refuse an output (``out/NAME``) that would overwrite one of
    its inputs or cannot be written (exit 2), and make the one provenance record its JSON, CSV
    and PNG all carry: every file it reads (config, calibration, gait, IM, logs) and its
    first seed."""
    from runbot_hw.config.run_config import load_config
    from runbot_hw.config.shipped_files import resolve_file
    from runbot_hw.provenance import begin_outputs

    config = load_config(Path(args.config) if getattr(args, "config", None) else None)
    im = getattr(args, "im", None)
    files: dict[str, Path] = {
        "calibration": config.calibration, "gait": config.gait_file,
        "im": resolve_file("im", Path(im)) if im else config.im,
        **({"config": Path(config.source)} if Path(config.source).is_file() else {}),
        **{f"log{n}": Path(log) for n, log in enumerate(logs)}}
    for name in names:
        check_output(out / name, f"experiment output {name}", *files.values())
    begin_outputs(files, {"first_seed": getattr(args, "seed", None)})


def write_json(path: Path, result: dict[str, Any], indent: int | None = 1) -> None:
    """An experiment's result as JSON, with the command's provenance; written aside and
    renamed into place (a link at ``path`` is replaced, not followed)."""
    from runbot_hw.output_files import replacing
    from runbot_hw.provenance import output_record

    with replacing(path) as partial:
        partial.write_text(json.dumps({**result, "provenance": output_record()}, indent=indent))


def config_name(args: argparse.Namespace) -> str | None:
    return str(args.config) if args.config else None


def im_name(args: argparse.Namespace) -> str | None:
    return str(args.im) if getattr(args, "im", None) else None


# -- walks -----------------------------------------------------------------------------------

def _add_walks(kinds: Any) -> None:
    p = kinds.add_parser("walks", help="level walks with the UBC at zero, logged for train-im",
                         description="Level walks at w = 0 (the UBC fixed at zero), each "
                         "logged into OUT/walks, for `runbot train-im`; prints the logs.")
    add_trial_options(p, "walks (default 20), seeds 0..N-1")
    p.add_argument("--duration", type=positive, default=60.0, metavar="S",
                   help="seconds each (default 60)")
    p.set_defaults(func=_walks)


def _walks(args: argparse.Namespace) -> int:
    from runbot_hw.experiment.paper import training_walks
    from runbot_hw.progress import progress_bar

    out = out_folder(args.out)
    logs = training_walks(config_name(args), range(args.seed, args.seed + (args.runs or 20)),
                          args.duration,
                          out / "walks", executor(args), progress_bar)
    print("\n".join(map(str, logs)))
    return 0


# -- Fig. 4 ----------------------------------------------------------------------------------

def _add_fig4(kinds: Any) -> None:
    p = kinds.add_parser("fig4", help="the IM's learning curves by input set (Fig. 4)",
                         description="Train the internal model on logs of level walks (from "
                         "`experiment walks`) with each input set (motor neurons, sensors, "
                         "both) and draw the learning curves, as the paper's Fig. 4.")
    p.add_argument("--logs", nargs="+", type=Path, metavar="LOG", required=True,
                   help="training logs (from `experiment walks`)")
    p.add_argument("--epochs", type=integer(1, 10**7), default=1500,
                   help="epochs (default 1500)")
    p.add_argument("--method", choices=("incremental", "batch"), default="incremental",
                   help="incremental backpropagation on 6000 patterns drawn from the logs, as "
                   "the paper trained (default; about 2.5 min per input set at 1500 epochs), "
                   "or batch iRPROP on all of them")
    p.add_argument("--jobs", type=integer(1, 256), default=2,
                   help="worker processes (default 2)")
    p.add_argument("--cluster", metavar="ADDRESS", help="run on this Ray cluster instead")
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the patterns drawn and the first restart (default 0)")
    add_out(p, f"folder for PNG and JSON (default {DEFAULT_OUT})", metavar="DIR")
    p.set_defaults(func=_fig4)


def _fig4(args: argparse.Namespace) -> int:
    from runbot_hw.experiment.paper import fig4
    from runbot_hw.offline.plots import plot_curves
    from runbot_hw.progress import progress_bar

    out = out_folder(args.out)
    begin_outputs_in(out, ("fig4.png", "fig4.json"), args, args.logs)
    rows, curves, held_out = fig4(args.logs, epochs=args.epochs, method=args.method,
                                  executor=executor(args), progress=progress_bar,
                                  seed=args.seed)
    for row in rows:
        print(f"{row['inputs']:8s} train MSE {row['train_mse']:.5f}  "
              f"held-out MSE {row['test_mse']:.5f}")
    plot_curves(curves, out / "fig4.png", "Fig. 4: IM learning curves by input set", held_out)
    write_json(out / "fig4.json", {"rows": rows})
    print(f"plot: {out / 'fig4.png'}")
    return 0


# -- Exp. 1 ----------------------------------------------------------------------------------

def _add_exp1(kinds: Any) -> None:
    p = kinds.add_parser("exp1", help="the section where each run falls, per track and w "
                         "(Fig. 8)",
                         description="Experiment 1 (Fig. 8): for each track and w, the "
                         "section of the track where each run falls, or G for the end; the "
                         "success rate with its 95 % interval. Writes exp1.json, exp1.csv and "
                         "exp1.png.")
    p.add_argument("--track", action="append", metavar="N",
                   help="track of Table 1 (repeatable; default 1 and 2)")
    add_trial_options(p, "runs per track and w (default 20)")
    p.set_defaults(func=_exp1)


def _exp1(args: argparse.Namespace) -> int:
    from runbot_hw.experiment.paper import exp1, plot_exp1, write_exp1_csv
    from runbot_hw.progress import progress_bar

    out = out_folder(args.out)
    begin_outputs_in(out, ("exp1.json", "exp1.csv", "exp1.png"), args)
    ws = args.w or [0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2]
    table = exp1(config_name(args), args.track or ["1", "2"], ws, args.runs or 20,
                 executor(args), im=im_name(args), progress=progress_bar, first_seed=args.seed)
    write_json(out / "exp1.json", table)
    write_exp1_csv(table, out / "exp1.csv")
    plot_exp1(table, out / "exp1.png")
    for c in table["cells"]:
        low, high = c["success_95"]
        print(f"track {c['track']} w={c['w']:<6g} success {c['success']:5.0%} "
              f"(95 % {low:.0%}–{high:.0%})  "
              + " ".join(f"{k}:{v}" for k, v in c["counts"].items() if v))
    print(f"plot: {out / 'exp1.png'}; table: {out / 'exp1.csv'}")
    return 0


# -- Exp. 2 ----------------------------------------------------------------------------------

def _add_exp2(kinds: Any) -> None:
    p = kinds.add_parser("exp2", help="the UBC's equilibrium over track position (Fig. 10)",
                         description="Experiment 2 (Fig. 10): mean ± std of the UBC angle "
                         "over track position of the runs that reach G, and its equilibrium "
                         "in part IV. Default: the paper's track #4 with w = 0.1 and #5 with "
                         "w = 0.05; --track N [--w W,...] for others.")
    p.add_argument("--track", action="append", metavar="N",
                   help="track of Table 1 (repeatable; default the paper's 4 and 5)")
    add_trial_options(p, "runs per setting (default 20)")
    p.set_defaults(func=_exp2)


def _exp2(args: argparse.Namespace) -> int:
    from runbot_hw.experiment.paper import EXP2_SETTINGS, exp2, plot_exp2
    from runbot_hw.progress import progress_bar

    out = out_folder(args.out)
    begin_outputs_in(out, ("exp2.json", "exp2.png"), args)
    runs = args.runs or 20
    settings = list(EXP2_SETTINGS)
    if args.track:
        settings = [(t, w) for t in args.track for w in (args.w or [0.05])]
    result = exp2(config_name(args), settings, runs, executor(args), im=im_name(args),
                  progress=progress_bar, first_seed=args.seed)
    write_json(out / "exp2.json", result, indent=None)
    plot_exp2(result, out / "exp2.png")
    for c in result["curves"]:
        eq, lvl, sd = (c["equilibrium_part_iv_deg"], c["level_mean_deg"],
                       c["equilibrium_runs_std_deg"])
        print(f"track {c['track']} w={c['w']:g}: {c['n']} of {runs} reached G; "
              f"UBC in part IV {eq if eq is None else f'{eq:.1f}°'}"
              f"{'' if sd is None else f' (runs spread {sd:.1f}°)'}, "
              f"on the level {lvl if lvl is None else f'{lvl:.1f}°'}")
    print(f"plot: {out / 'exp2.png'}")
    return 0


# -- Fig. 9 ----------------------------------------------------------------------------------

def _add_fig9(kinds: Any) -> None:
    p = kinds.add_parser("fig9", help="one logged walk up track #1, replayed and drawn (Fig. 9)",
                         description="One logged walk up track #1, replayed and drawn as the "
                         "paper's Fig. 9 (a_AS and a_IM, their difference, N_UBC), with the "
                         "numbers the paper's text gives of it.")
    add_settings(p, "config", "w")
    p.add_argument("--seed", type=seed, default=0, help="the walk's seed (default 0)")
    add_out(p, f"folder for the PNG and the log (default {DEFAULT_OUT})", metavar="DIR")
    p.set_defaults(func=_fig9)


def _fig9(args: argparse.Namespace) -> int:
    from runbot_hw.experiment.paper import fig9

    folder = out_folder(args.out)
    begin_outputs_in(folder, ("fig9.png",), args)
    f9 = fig9(config_name(args), folder / "fig9.png", folder / "fig9-logs", seed=args.seed,
              w=0.05 if args.w is None else args.w)
    print(f"{'reached G' if f9['reached_end'] else 'fell in ' + f9['section']} after "
          f"{f9['time_s']:.1f} s; part I {f9['part_i_s']:.1f} s (paper 4.6 s); N_UBC "
          f"{f9['n_ubc_late_part_i']:.2f} late in part I (paper: slightly below 1); error "
          f"positive on the slope in {f9['error_positive_on_slope']:.0%} of the ticks")
    print(f"plot: {folder / 'fig9.png'}; log: {f9['log']}")
    return 0
