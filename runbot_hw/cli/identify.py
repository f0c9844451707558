"""``runbot sim identify``: the simulator's physical parameters fitted to a robot's logs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import add_out, check_output, integer, log, number
from runbot_hw.errors import ConfigError


def register(sim_sub: Any) -> None:
    p = sim_sub.add_parser(
        "identify", help="fit the simulator's physics to a robot's logs",
        description="Fit the simulated robot's physical parameters (motors, trunk centre of "
        "mass, boom, foot friction, UBC lever, accelerometer bandwidth) and what the "
        "calibration leaves unknown of its wiring (each motor's strength, each pot's true "
        "scale) so that the simulator, "
        "running each log's own controller (calibration, gait, IM, w, UBC lean, from the log's "
        "metadata) on the same floor, walks as the log does: the same phase-averaged gait "
        "cycle of every pot and of a_AS, cadence, foot-switch duty, step length, a_AS mean and "
        "spread. Logs of any board; record them with --protocol. Prints each parameter with "
        "its 95 % interval and whether the logs determine it, the cost with robot 0's "
        "physics and fitted; writes the physics file (sim://?physics=FILE, runbot sim "
        "--physics) and a JSON report.")
    p.add_argument("logs", nargs="*", type=Path, metavar="LOG", help="MCAP logs of the robot")
    add_out(p, "the physics file to write (name: value)", metavar="YAML")
    p.add_argument("--protocol", action="store_true",
                   help="print the recording protocol (which walks, how long, the commands) "
                   "and exit")
    p.add_argument("--board", metavar="URL",
                   help="--protocol: the board the commands name (sim://?robot=N: the "
                   "simulator's commands)")
    p.add_argument("--report", type=Path, metavar="JSON",
                   help="where to write the report (default: the physics file's name with "
                   ".report.json)")
    p.add_argument("--plot", type=Path, metavar="PNG",
                   help="draw each log's gait cycle: logged, robot 0's physics, fitted")
    p.add_argument("--iterations", type=integer(1, 100), default=ident_defaults().iterations,
                   help="least-squares iterations at most (default %(default)s; each simulates "
                   "1 + one per parameter candidates)")
    p.add_argument("--seeds", type=integer(1, 20), default=ident_defaults().seeds,
                   help="simulated runs per log and candidate (default %(default)s)")
    p.add_argument("--sim-s", type=number(4.0, 600.0), default=ident_defaults().sim_s,
                   metavar="S", help="seconds simulated per log (default %(default)s, or the "
                   "log's length)")
    p.add_argument("--jobs", type=integer(1, 256), default=2,
                   help="worker processes (default 2)")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help="simulate on this Ray cluster instead (ray://HOST:PORT, auto, local)")
    p.set_defaults(func=identify_command)


def ident_defaults() -> Any:
    from runbot_hw.experiment.identify import Settings

    return Settings()


def identify_command(args: argparse.Namespace) -> int:
    from runbot_hw.experiment import identify as ident
    from runbot_hw.output_files import replacing

    if args.protocol:
        print(ident.protocol_text(args.board))
        return 0
    if not args.logs or args.out is None:
        raise ConfigError("sim identify: give the robot's logs and -o robot-physics.yaml "
                          "(--protocol says how to record them)")
    report = args.report or args.out.with_name(args.out.stem + ".report.json")
    outputs = [(args.out, "sim identify -o"), (report, "sim identify --report"),
               (args.plot, "sim identify --plot")]
    for n, (path, what) in enumerate(outputs):
        check_output(path, what, *args.logs, *(p for p, _ in outputs[:n]), png=n == 2)
    settings = ident.Settings(iterations=args.iterations, seeds=args.seeds, sim_s=args.sim_s)
    runs, logs = load_walks(args.logs, settings.sim_s)
    ident.one_calibration(runs, logs)
    result = ident.identify(runs, settings, _executor(args), _progress())
    ident.write_physics(result, args.out, logs)
    with replacing(report) as partial:
        partial.write_text(json.dumps(ident.report(result, logs, settings), indent=1)
                           + "\n", encoding="utf-8")
    if args.plot:
        ident.plot_identify(result, args.plot)
    print(summary(result))
    print(f"physics: {args.out}; report: {report}" + (f"; plot: {args.plot}" if args.plot
                                                     else ""))
    return 0


def load_walks(paths: list[Path], sim_s: float) -> tuple[list[Any], list[Path]]:
    """The logs' runs, and their paths; a log too short a walk (the robot fell at once) is
    left out with a warning naming it, the others are fitted. None left: the first one's
    error (exit 3)."""
    from runbot_hw.experiment import identify as ident

    runs, used, skipped = [], [], []
    for path in paths:
        try:
            runs.append(ident.load_run(path, sim_s)[0])
            used.append(path)
        except ident.NotAWalk as exc:
            skipped.append(exc)
            log.warning(f"{exc}; left out, the other logs are fitted (record it again for "
                        "the full protocol)")
    if not runs:
        raise skipped[0]
    return runs, used


def _executor(args: argparse.Namespace) -> Any:
    from runbot_hw.cli.experiment import executor

    return executor(args)


def _progress() -> Any:
    from runbot_hw.progress import progress_bar

    return progress_bar


def summary(result: Any) -> str:
    """The parameters as a table, and the costs."""
    rows = [f"{'parameter':18} {'robot 0':>9} {'fitted':>9}  {'95 % interval':>21}  "
            f"{'sensitivity':>11}  determined"]
    for name, p in result.parameters.items():
        lo, hi = p["ci95"]
        rows.append(f"{name:18} {p['robot0']:9.4g} {p['value']:9.4g}  [{lo:9.4g}, {hi:9.4g}]"
                    f"  {p['sensitivity']:11.3g}  {'yes' if p['determined'] else 'no'}")
    rows.append(f"cost: {result.cost_robot0:.1f} with robot 0's physics, "
                f"{result.cost_fitted:.1f} fitted ({result.evaluations} candidates, "
                f"{result.seconds:.0f} s)")
    log.debug(f"best cost per iteration: {result.history}")
    return "\n".join(rows)
