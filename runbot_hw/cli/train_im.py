"""``runbot train-im``: train the forward internal model from level-floor logs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import add_out, check_output, integer, log, number, positive, seed
from runbot_hw.cli.log import add_max_chunk, max_bytes
from runbot_hw.controller.stages.internal_model import delays_problem
from runbot_hw.errors import ConfigError
from runbot_hw.terminal import printable


def register(sub: Any) -> None:
    train = sub.add_parser(
        "train-im", help="train the forward internal model from level-floor logs",
        description="Train the 12-3-1 internal model as the paper did: drop the transient, "
        "shuffle, weights from [0.01, 0.05], target = a_AS of the next tick; incremental "
        "backpropagation (weights updated after each pattern) or batch iRPROP (fast); "
        "several seeds, the best on held-out logs kept. The logs must be walks with the UBC "
        "fixed at zero (w = 0), e.g. from `runbot experiment walks`. The shipped IM was "
        "trained with --method incremental --epochs 60 --center-bias. On the simulator before "
        "2026-12-17 (a saturated a_AS), models trained to convergence predicted a slope's "
        "lean and climbed less; on the fitted simulator a batch-trained model climbs as well "
        "(docs/experiments.md).")
    train.add_argument("logs", nargs="+", type=Path, metavar="LOG",
                       help="MCAP logs of level walks (the last one is held out)")
    add_out(train, "the weights file to write", required=True, metavar="YAML")
    train.add_argument("--inputs", default="both", choices=("both", "motor", "sensors"),
                       help="input set: efference copy and angles (both), or one of them")
    train.add_argument("--arch", default="12-3-1", choices=ARCHES,
                       help="12-3-1: the paper's network (default); tdnn: a forward model with "
                       "memory, each input also as it was --delays ticks ago (a time-delay "
                       "network; runs in the pipeline, FANN holds it as a wider n-3-1)")
    train.add_argument("--delays", type=_delays, default=None, metavar="D[,D...]",
                       help="--arch tdnn: the delays in ticks (default 25,50: 100 and 200 ms "
                       "at 250 Hz, the best held-out MSE measured, docs/experiments.md)")
    train.add_argument("--method", default="batch", choices=("batch", "incremental"),
                       help="batch iRPROP (default) or the paper's incremental backprop")
    train.add_argument("--epochs", type=integer(1, 10**7), default=2000,
                       help="training epochs (default 2000)")
    train.add_argument("--restarts", type=integer(1, 1000), default=3,
                       help="seeds tried (default 3)")
    train.add_argument("--learning-rate", type=positive, default=0.01, metavar="ETA",
                       help="incremental learning rate (default 0.01)")
    train.add_argument("--seed", type=seed, default=0, help="seed of the first restart")
    train.add_argument("--skip", type=number(0.0, 1e6), default=2.0, metavar="S",
                       help="seconds of transient dropped from each log (default 2)")
    train.add_argument("--max-patterns", type=integer(1), metavar="N",
                       help="train on a random subset of N patterns (incremental is slow)")
    train.add_argument("--center-bias", action="store_true",
                       help="after training, set the output bias so the mean residual on the "
                       "training patterns is zero (what a converged fit has; any offset makes "
                       "eq. (2) drift the UBC on the level)")
    train.add_argument("--slope-log", type=Path, metavar="LOG",
                       help="a walk up a slope with the UBC fixed (w = 0, until it falls): "
                       "prints the trained model's mean prediction error over its last "
                       "fifth, the signal eq. (2) leans on, and keeps it in the weights file "
                       "(what value climbs depends on the sensor chain: docs/experiments.md)")
    train.add_argument("--name", help="model name (default: the output file's stem)")
    train.add_argument("--plot", type=Path, metavar="PNG", help="plot the learning curve")
    add_max_chunk(train)
    train.set_defaults(func=train_command)


ARCHES = ("12-3-1", "tdnn")
TDNN_DELAYS = (25, 50)


def _delays(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ticks like 5,10, got {text!r}") from None
    problem = delays_problem(values)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return values


def train_command(args: argparse.Namespace) -> int:
    from runbot_hw.offline.im_training import load_dataset, slope_error, train, weights_yaml
    from runbot_hw.progress import Progress
    from runbot_hw.yaml_files import write_yaml

    if args.delays is not None and args.arch != "tdnn":
        raise ConfigError("train-im --delays belongs to --arch tdnn")
    delays = (args.delays or TDNN_DELAYS) if args.arch == "tdnn" else ()
    check_output(args.out, "train-im --out", *args.logs, args.slope_log)
    check_output(args.plot, "train-im --plot", *args.logs, args.slope_log, args.out,
                 png=True)
    limit = max_bytes(args)
    data = load_dataset(args.logs, skip_s=args.skip, limit=limit)
    slope = load_dataset([args.slope_log], skip_s=args.skip, limit=limit) \
        if args.slope_log else None
    if slope is not None and slope.rate_hz != data.rate_hz:
        raise ConfigError(f"{args.slope_log}: recorded at {slope.rate_hz:g} Hz, the training "
                          f"logs at {data.rate_hz:g} Hz; pass a slope log of their rate")
    log.info(f"{len(data.y)} patterns from {len(args.logs)} log(s) at {data.rate_hz:g} Hz")
    bar = Progress("train-im")

    def progress(restart: int, epoch: int, epochs: int, mse: float) -> None:
        bar.update(restart * epochs + epoch + 1, args.restarts * epochs,
                   f"seed {restart + 1}/{args.restarts} MSE {mse:.5f}")

    result = train(data, inputs=args.inputs, method=args.method, epochs=args.epochs,
                   restarts=args.restarts, seed=args.seed, max_patterns=args.max_patterns,
                   rate=args.learning_rate, center_bias=args.center_bias, progress=progress,
                   delays=delays)
    name = args.name or args.out.stem
    weights = weights_yaml(result, name, args.logs, args.method, args.epochs)
    if slope is not None:
        weights["training"]["slope_log"] = str(args.slope_log)
        weights["training"]["slope_error_last_fifth"] = error = slope_error(result, slope)
    write_yaml(args.out, weights,
               f"Forward internal model trained by runbot train-im ({args.method}, "
               f"{args.inputs}, {args.arch}{' ' + ','.join(map(str, delays)) if delays else ''})")
    print(f"train MSE {result.train_mse:.5f}, held-out MSE {result.test_mse:.5f} "
          f"({result.seconds:.1f} s); weights: {printable(args.out)}")
    if slope is not None:
        # no verdict: what climbed depends on the sensor chain (docs/experiments.md: ≥ 0.15
        # on the simulator before 2026-12-17; on the fitted one the shipped IM climbs at 0.002)
        print(f"slope error over the last fifth of {printable(args.slope_log)}: {error:+.3f} "
              "(the mean a_AS − a_IM that eq. (2) leans on there)")
    if args.plot:
        from runbot_hw.offline.plots import plot_curves

        plot_curves({args.inputs: result.curve}, args.plot, printable(f"train-im {name}"),
                    {args.inputs: result.test_curve} if result.test_curve else None)
        print(f"learning curve: {printable(args.plot)}")
    return 0
