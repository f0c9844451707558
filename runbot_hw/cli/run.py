"""``runbot run`` (the daemon) and ``runbot safe-off`` (its ExecStopPost=)."""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

from firmware_io.board import known_schemes, parse_url
from runbot_hw.cli.common import (
    EXIT_BOARD,
    EXIT_FAULT,
    add_learn_im,
    add_live,
    add_record,
    add_settings,
    check_learn_im,
    integer,
    log,
    number,
    positive,
    record_settings,
    seed,
    settings,
    start_live,
    write_learned_im,
)
from runbot_hw.errors import ConfigError
from runbot_hw.terminal import printable


def register(sub: Any) -> None:
    run = sub.add_parser(
        "run", help="run the controller against a board and log to MCAP",
        description="Run read → pipeline → write → record at a fixed rate until --duration "
        "ends or a terminating signal arrives; then put the board in safe-off and finish the "
        "log (a second signal meanwhile is ignored); SIGUSR1 is an e-stop. A fault latches "
        "the board in safe-off until `runbot ctl reset`. Board URL "
        f"schemes: {', '.join(known_schemes())}.")
    add_settings(run, "config", "board", "calibration", "im", "gait", "w", "ubc_start_deg",
                 "log_dir")
    run.add_argument("--rate", type=number(hi=1000.0, positive=True), dest="rate_hz",
                     metavar="HZ", help="control rate in Hz (up to 1000)")
    run.add_argument("--duration", type=positive, metavar="S",
                     help="seconds of control ticks, then stop (default: until a signal)")
    run.add_argument("--socket", type=Path, metavar="PATH",
                     help="control socket (default $RUNTIME_DIRECTORY/control.sock, as the "
                     "service has it, else /tmp/runbot-UID/control.sock); its folder must be "
                     "this user's and closed to others (docs/safety.md)")
    run.add_argument("--no-socket", action="store_true", help="serve no control socket")
    run.add_argument("--no-rt", action="store_true",
                     help="no SCHED_FIFO/mlockall for the control thread (they are taken when "
                     "permitted, and the log says which)")
    run.add_argument("--cpu", type=integer(0, 4095), metavar="N",
                     help="pin the control thread to CPU N (best one the kernel sends few "
                     "interrupts to; see /proc/interrupts)")
    run.add_argument("--heartbeat", type=positive, metavar="S",
                     help="latch in safe-off when no control request (e.g. `runbot ctl "
                     "heartbeat`) arrives for S seconds: a supervisor's dead-man switch")
    run.add_argument("--fast", action="store_true",
                     help="sim:// only: step the simulator in lockstep, as fast as the CPU "
                     "allows (default: in real time, as a real robot moves; a URL's "
                     "realtime=0 does the same)")
    run.add_argument("--seed", type=seed, metavar="S",
                     help="sim:// and mock:// only: the seed their randomness is drawn from (the "
                     "board URL's seed=; the same seed gives the same run)")
    run.add_argument("--exit-on-fault", action="store_true",
                     help="end the run on a fault (exit 1) instead of latching in safe-off "
                     "until `runbot ctl reset`")
    add_live(run)
    run.add_argument("--console", action="store_true",
                     help="with --live: Foxglove may change the run (w, gait, the IM's rate; "
                     "start, stop, reset, note) through the control socket. Anyone who can "
                     "reach the port can then (on loopback: every local user); without it "
                     "the parameters are read-only and estop the one service")
    add_learn_im(run)
    add_record(run)
    run.set_defaults(func=run_command)

    off = sub.add_parser(
        "safe-off", help="put a board in safe-off and exit (for ExecStopPost=)",
        description="Open the board, set all motors to 0 V and the UBC to its zero position, "
        "close it. The board keeps its last outputs when the daemon dies; this is the cure.")
    add_settings(off, "config", "board", "calibration")
    off.set_defaults(func=safe_off_command)


def run_command(args: argparse.Namespace) -> int:
    """The daemon, with the stop signals and SIGUSR1 caught from here to the last line of
    output: a second signal during shut-down cannot cut safe-off, the log or the output."""
    from runbot_hw.daemon.signals import RunSignals

    with RunSignals(final=True) as signals:
        return _run(args, signals)


def _run(args: argparse.Namespace, signals: Any) -> int:
    from runbot_hw.daemon.control_socket import default_socket_path
    from runbot_hw.daemon.process import run_daemon

    config = record_settings(settings(args), args)
    config = config.replace(board=seeded_board(paced_board(config.board, args.fast),
                                               args.seed))
    check_learn_im(args, config, "run")
    socket_path = None if args.no_socket else (args.socket or default_socket_path())
    if args.console and (args.live is None or socket_path is None):
        raise ConfigError("--console needs --live and the control socket (no --no-socket)")
    live = start_live(args.live, socket_path, args.console)
    try:
        result = asyncio.run(run_daemon(config, args.duration, socket_path=socket_path,
                                        latch=not args.exit_on_fault, realtime=not args.no_rt,
                                        heartbeat_s=args.heartbeat, cpu=args.cpu, live=live,
                                        signals=signals))
    finally:
        if live is not None:
            live.close()
    write_learned_im(args.im_out, result.im_learned, config, f"runbot run, {config.board}")
    loop = result.loop
    print(f"{loop.ticks} ticks at {config.rate_hz:g} Hz, {loop.missed} missed; "
          f"log: {printable(result.log)}")
    if result.log_error:
        log.error(result.log_error)
    if loop.fault:
        log.error(f"fault, board put in safe-off: {loop.fault}")
        return EXIT_FAULT
    return EXIT_BOARD if result.log_error else 0


def paced_board(url: str, fast: bool) -> str:
    """The board URL a run drives: the simulator in real time unless ``fast`` or its URL says
    otherwise (``realtime=`` given); every other board is paced by its hardware."""
    scheme, _, options = parse_url(url)
    if scheme != "sim":
        if fast:
            raise ConfigError(f"--fast: only a sim:// board can run faster than real time; "
                              f"{url} is paced by its own clock")
        return url
    if "realtime" in options:
        return url
    return url + ("&" if "?" in url else "?") + f"realtime={0 if fast else 1}"


SEEDED = ("sim", "mock")
"""The boards that draw random numbers, from their URL's ``seed``."""


def seeded_board(url: str, seed: int | None) -> str:
    """The board URL with ``seed=`` set from ``--seed`` (None: as it is)."""
    if seed is None:
        return url
    scheme, _, options = parse_url(url)
    if scheme not in SEEDED:
        raise ConfigError(f"--seed: {url} draws no random numbers; only "
                          f"{' and '.join(s + '://' for s in SEEDED)} take a seed")
    if "seed" in options:
        raise ConfigError(f"--seed {seed}: the board URL {url} has a seed of its own; give one")
    return url + ("&" if "?" in url else "?") + f"seed={seed}"


def safe_off_command(args: argparse.Namespace) -> int:
    from firmware_io.board import open_board
    from runbot_hw.controller.calibration import load_calibration

    config = settings(args)
    calibration = load_calibration(config.calibration)
    with open_board(config.board, ubc_zero_pulse_us=calibration.ubc_zero_pulse_us) as board:
        board.safe_off()
    print(f"{config.board}: motors 0 V, UBC at its zero position")
    return 0
