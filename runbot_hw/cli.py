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
from runbot_hw.errors import ConfigError, LogError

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
    return parser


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
    except (ConfigError, BoardConfigError) as exc:
        print(f"runbot: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (BoardError, LogError) as exc:
        print(f"runbot: error: {exc}", file=sys.stderr)
        return EXIT_BOARD
    except KeyboardInterrupt:
        return 130
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())
