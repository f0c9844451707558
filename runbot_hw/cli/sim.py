"""``runbot sim``: one trial of the controller against the simulated RunBot."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from runbot_hw.cli.common import (
    EXIT_FAULT,
    add_learn_im,
    add_live,
    add_record,
    add_settings,
    check_learn_im,
    check_output,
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

if TYPE_CHECKING:
    from firmware_io.sim.board import Outcome


def register(sub: Any) -> None:
    sim = sub.add_parser(
        "sim", help="one trial of the simulated RunBot on a track",
        description="Run the controller against sim:// in lockstep (or --realtime) until the "
        "robot falls, reaches the end of the track (G), or --duration ends. Prints the outcome, "
        "mean speed and steps, and writes the MCAP log (with the simulator's ground truth on "
        "/sim/truth). A fault (a non-finite sample, an output unfit to write, a board error) "
        "ends the trial in safe-off with exit status 1.")
    sim.add_argument("--track", default="level",
                     choices=("1", "2", "3", "4", "5", "level", "ramp"),
                     help="track of Table 1, a long level floor (default), or a ramp of "
                     "--slope degrees after a level run-in")
    sim.add_argument("--slope", type=number(0.0, 30.0), metavar="DEG",
                     help="--track ramp: its constant slope (0–30°)")
    sim.add_argument("--seed", type=seed, default=0,
                     help="trial seed: start pose, noise, ground (default 0)")
    sim.add_argument("--robot", type=seed,
                     help="hidden robot number (default 0, whose calibration is the shipped "
                     "calibration/sim.yaml); N >= 1 also has hidden physics")
    sim.add_argument("--physics", type=Path, metavar="YAML",
                     help="the robot's physical parameters from this file (name: value, e.g. "
                     "from `runbot sim identify`; unnamed ones are robot 0's), wired as "
                     "--calibration says, so that any robot's calibration (a real one's too) "
                     "reads it right; with --robot N: robot N's electronics instead")
    sim.add_argument("--duration", type=positive, default=60.0, metavar="S",
                     help="seconds (default 60)")
    sim.add_argument("--realtime", action="store_true", help="pace to wall-clock time")
    add_live(sim)
    sim.add_argument("--fast", action="store_true",
                     help="with --live: run as fast as the simulator goes, not in real time")
    sim.add_argument("--lean", type=number(0.0, 180.0), metavar="DEG",
                     help="hold the UBC at DEG degrees, overriding the controller")
    sim.add_argument("--lean-from", type=number(0.0, 1000.0), default=0.0, metavar="M",
                     help="track position (m) from which --lean holds (default 0)")
    sim.add_argument("--plot", type=Path, metavar="PNG",
                     help="write joint angles, accelerometer and UBC over time")
    add_learn_im(sim)
    sim.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    sim.add_argument("--no-log", action="store_true", help="do not write an MCAP log")
    add_settings(sim, "config", "calibration", "im", "gait", "w", "ubc_start_deg", "log_dir")
    add_record(sim)
    sim.set_defaults(func=sim_command)
    from runbot_hw.cli import identify

    identify.register(sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND",
                                         title="subcommands"))


def sim_command(args: argparse.Namespace) -> int:
    from runbot_hw.experiment.trial import run_trial

    config = record_settings(settings(args), args)
    check_output(args.plot, "sim --plot", png=True)
    check_learn_im(args, config, "sim")
    if args.live is not None and args.no_log:
        raise ConfigError("sim --live serves what is logged: drop --no-log")
    live = start_live(args.live)
    realtime = args.realtime or (live is not None and not args.fast)
    if (args.track == "ramp") != (args.slope is not None):
        raise ConfigError("sim: --track ramp needs --slope DEG, and only a ramp takes one")
    wired = args.physics is not None and args.robot is None
    options = {"robot": args.robot or 0, "lean_deg": args.lean,
               "physics": str(args.physics) if args.physics else None,
               "lean_from_m": args.lean_from if args.lean is not None else None,
               "slope": args.slope}
    try:
        result = run_trial(config, track=args.track, seed=args.seed, duration_s=args.duration,
                           realtime=realtime, log=not args.no_log, board_options=options,
                           live=live, wired=wired)
    finally:
        if live is not None:
            live.close()
    o = result.outcome
    write_learned_im(args.im_out, result.im_learned, config,
                     f"track {args.track}, seed {args.seed}, {o.time_s:.1f} s")
    if args.plot:
        from runbot_hw.offline.plots import plot_trial

        plot_trial(result.series, args.plot,
                   f"track {args.track}, seed {args.seed}, w = {config.w:g}: {o.verdict()}")
    if args.json:
        print(json.dumps({**o.as_dict(), "fault": result.fault,
                          "log": str(result.log) if result.log else None,
                          "plot": str(args.plot) if args.plot else None,
                          **({"w_learned": result.w_learned}
                             if result.w_learned is not None else {})}))
    else:
        print(outcome_line(o, result.fault))
        if result.w_learned is not None:
            print(f"w learned inside the run: {config.w:g} → {result.w_learned:.4f}")
        if result.log:
            print(f"log: {printable(result.log)}")
        if args.plot:
            print(f"plot: {printable(args.plot)}")
    if result.fault is not None:
        log.error(f"the trial ended on a fault after {o.time_s:.1f} s, board put in safe-off: "
                  f"{result.fault}")
        return EXIT_FAULT
    return 0


def outcome_line(o: Outcome, fault: str | None) -> str:
    """How the trial ended in one line; a fault, not the robot, ended a faulted one."""
    if fault is None:
        return o.summary()
    return (f"stopped by a fault after {o.time_s:.1f} s (section {o.section}); "
            f"{o.distance_m:.2f} m at {o.mean_speed_mps:.3f} m/s mean, {o.steps} steps")
