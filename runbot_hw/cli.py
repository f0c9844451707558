"""The ``runbot`` command. The only module that prints.

Exit status: 0 done, 1 the run ended on a fault (board in safe-off), 2 bad input (config,
calibration, URL), 3 a board or log error.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from pathlib import Path

from firmware_io.board import known_schemes
from firmware_io.errors import BoardConfigError, BoardError
from runbot_hw import __version__
from runbot_hw.config import load_config
from runbot_hw.errors import ConfigError, LogError, RunbotError

EXIT_FAULT = 1
EXIT_INPUT = 2
EXIT_BOARD = 3


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="runbot",
        description="Controller for RunBot, a reflexive neural biped with an efference-copy "
        "body controller (Schröder-Schetelig et al. 2010).",
    )
    parser.add_argument("--version", action="version", version=f"runbot_hw {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser(
        "run",
        help="run the controller against a board and log to MCAP",
        description="Run read → pipeline → write → record at a fixed rate until --duration "
        "ends or SIGINT/SIGTERM arrives; then put the board in safe-off and finish the log. "
        f"Board URL schemes: {', '.join(known_schemes())}.",
    )
    run.add_argument("--config", type=Path, help="YAML config (default: config/runbot.yaml)")
    run.add_argument("--board", help="board URL, e.g. mock:// or 'sim://?track=1&seed=3'")
    run.add_argument("--rate", type=_positive, dest="rate_hz", help="control rate in Hz")
    run.add_argument("--w", type=float, help="UBC control weight w of eq. (2)")
    run.add_argument("--calibration", type=Path, help="calibration YAML file")
    run.add_argument("--im", type=Path, help="internal-model weights YAML file")
    run.add_argument("--gait", help="gait profile name in the gaits file")
    run.add_argument("--log-dir", type=Path, help="directory for the MCAP log")
    run.add_argument("--duration", type=_positive, help="seconds of control ticks, then stop")
    sim = sub.add_parser(
        "sim",
        help="one trial of the simulated RunBot on a track",
        description="Run the controller against sim:// in lockstep (or --realtime) until the "
        "robot falls, reaches the end of the track (G), or --duration ends. Prints the outcome, "
        "mean speed and steps, and writes the MCAP log (with the simulator's ground truth on "
        "/sim/truth).",
    )
    sim.add_argument("--track", default="level", choices=("1", "2", "3", "4", "5", "level"),
                     help="track of Table 1, or a long level floor (default)")
    sim.add_argument("--w", type=float, help="UBC control weight w (default from the config)")
    sim.add_argument("--seed", type=int, default=0, help="trial seed: start pose, noise, ground")
    sim.add_argument("--robot", type=int, default=0,
                     help="hidden robot number (0 matches calibration/sim.yaml)")
    sim.add_argument("--duration", type=_positive, default=60.0, help="seconds (default 60)")
    sim.add_argument("--realtime", action="store_true", help="pace to wall-clock time")
    sim.add_argument("--lean", type=float, metavar="DEG",
                     help="hold the UBC at DEG degrees, overriding the controller")
    sim.add_argument("--lean-from", type=float, default=0.0, metavar="M",
                     help="track position (m) from which --lean holds (default 0)")
    sim.add_argument("--plot", type=Path, metavar="PNG",
                     help="write joint angles, accelerometer and UBC over time")
    sim.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    sim.add_argument("--no-log", action="store_true", help="do not write an MCAP log")
    sim.add_argument("--config", type=Path, help="YAML config (default: config/runbot.yaml)")
    sim.add_argument("--calibration", type=Path, help="calibration YAML file")
    sim.add_argument("--im", type=Path, help="internal-model weights YAML file")
    sim.add_argument("--gait", help="gait profile name in the gaits file")
    sim.add_argument("--log-dir", type=Path, help="directory for the MCAP log")
    return parser


def _sim(args: argparse.Namespace) -> int:
    import json

    from runbot_hw.trial import run_trial

    config = load_config(args.config).replace(
        w=args.w, calibration=args.calibration, im=args.im, gait=args.gait,
        log_dir=args.log_dir,
    )
    options = {"robot": args.robot, "lean_deg": args.lean,
               "lean_from_m": args.lean_from if args.lean is not None else None}
    result = run_trial(config, track=args.track, seed=args.seed, duration_s=args.duration,
                       realtime=args.realtime, log=not args.no_log, board_options=options)
    o = result.outcome
    if args.plot:
        from runbot_hw.plots import plot_trial

        plot_trial(result, args.plot,
                   f"track {args.track}, seed {args.seed}, w = {config.w:g}: {_verdict(o)}")
    if args.json:
        print(json.dumps({**o.as_dict(), "log": str(result.log) if result.log else None,
                          "plot": str(args.plot) if args.plot else None}))
    else:
        print(f"{_verdict(o)}; {o.distance_m:.2f} m at {o.mean_speed_mps:.3f} m/s mean, "
              f"{o.steps} steps")
        if result.log:
            print(f"log: {result.log}")
        if args.plot:
            print(f"plot: {args.plot}")
    return 0


def _verdict(o) -> str:  # type: ignore[no-untyped-def]
    if o.reached_end:
        return f"reached G after {o.time_s:.1f} s"
    if o.fell:
        return f"fell {o.fall_direction} in section {o.section} after {o.time_s:.1f} s"
    return f"walking after {o.time_s:.1f} s (section {o.section})"


def _run(args: argparse.Namespace) -> int:
    from runbot_hw.daemon import run_daemon

    config = load_config(args.config).replace(
        board=args.board, rate_hz=args.rate_hz, w=args.w, calibration=args.calibration,
        im=args.im, gait=args.gait, log_dir=args.log_dir,
    )
    result = asyncio.run(run_daemon(config, args.duration))
    loop = result.loop
    print(f"{loop.ticks} ticks at {config.rate_hz:g} Hz, {loop.missed} missed; log: {result.log}")
    if loop.fault:
        print(f"runbot: fault, board put in safe-off: {loop.fault}", file=sys.stderr)
        return EXIT_FAULT
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "sim":
            return _sim(args)
    except (ConfigError, BoardConfigError) as exc:
        print(f"runbot: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (BoardError, LogError, RunbotError) as exc:
        print(f"runbot: error: {exc}", file=sys.stderr)
        return EXIT_BOARD
    except KeyboardInterrupt:
        return 130
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())
