"""``runbot calibrate``: measure the robot in its jig and write (or check) its calibration."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import EXIT_FAULT, add_out, add_settings, check_output, number
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import resolve_file


def register(sub: Any) -> None:
    cal = sub.add_parser(
        "calibrate",
        help="measure pots, motor signs, foot switches and accelerometer; write the YAML",
        description="With the robot hanging level in its jig: drive each joint to its "
        "mechanical stops at the calibration voltage, find directions from how the legs hang, "
        "read the foot switches lifted and standing and the accelerometer at rest. Each step "
        "checks what it measured and refuses with a reason. A person confirms each step (and "
        "can redo it) unless --auto. Ctrl-C or a refused step leaves the board in safe-off. "
        "--check compares the robot with an existing file and reports drift (exit 1).")
    add_settings(cal, "config")
    cal.add_argument("--board", metavar="URL",
                     help="board URL (default: the config's board in its jig, e.g. "
                     "sim://?jig=1)")
    cal.add_argument("--robot", default="robot", help="robot name written into the file")
    cal.add_argument("--auto", action="store_true", help="no prompts")
    add_out(cal, "output (default ./<robot>.yaml; an old file is kept as .bak)",
            metavar="YAML")
    cal.add_argument("--check", type=Path, metavar="YAML",
                     help="compare against this calibration instead of writing one")
    cal.add_argument("--drive", type=number(hi=4.0, positive=True), default=0.6, metavar="V",
                     help="calibration voltage limit (default 0.6 V)")
    cal.set_defaults(func=calibrate_command)


def calibrate_command(args: argparse.Namespace) -> int:
    from firmware_io.board import open_board
    from runbot_hw.controller.calibration import load_calibration
    from runbot_hw.offline.calibrate import Procedure, drift, write_calibration

    config = load_config(resolve_file("config", args.config) if args.config else None)
    out = args.out or Path(f"{args.robot}.yaml")
    if not args.check:
        check_output(out, "the calibration")
    else:
        load_calibration(args.check)  # a bad file is refused before the robot moves
    url = args.board or (config.board + ("&" if "?" in config.board else "?") + "jig=1"
                         if config.board.startswith("sim://") else config.board)
    board = open_board(url, rate_hz=config.rate_hz)
    ask = None if args.auto else (lambda prompt: input(prompt + " "))
    with board:
        procedure = Procedure(board, rate_hz=config.rate_hz, drive_v=args.drive, ask=ask)
        data = procedure.run(args.robot, board.calibration_kind)
    if args.check:
        problems = drift(data, load_calibration(args.check))
        for line in problems:
            print(f"drift: {line}")
        print(f"{args.check}: " + ("matches the robot" if not problems
                                   else f"{len(problems)} problem(s)"))
        return EXIT_FAULT if problems else 0
    backup = write_calibration(data, out)
    print(f"calibration: {out}" + (f" (previous kept as {backup})" if backup else ""))
    return 0
