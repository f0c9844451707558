"""The ``runbot`` command. The only module that prints.

Exit status: 0 done, 1 the run ended on a fault (board in safe-off), 2 bad input (config,
calibration, URL), 3 a board or log error.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from firmware_io.board import known_schemes
from firmware_io.errors import BoardConfigError, BoardError
from runbot_hw import __version__
from runbot_hw.calibrate import CalibrationRefused
from runbot_hw.config import load_config
from runbot_hw.errors import ConfigError, LogError, RunbotError
from runbot_hw.stages.body_controller import W_RANGE

EXIT_FAULT = 1
EXIT_INPUT = 2
EXIT_BOARD = 3


def _number(lo: float | None = None, hi: float | None = None, *,
            positive: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float, > 0 when ``positive``, within [lo, hi]."""

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if positive and not value > 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(
                f"must be in [{'-inf' if lo is None else f'{lo:g}'}, "
                f"{'inf' if hi is None else f'{hi:g}'}], got {text}")
        return value

    return convert


def _integer(lo: int = 0, hi: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer within [lo, hi]."""

    def convert(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(
                f"must be an integer in [{lo}, {'inf' if hi is None else hi}], got {text}")
        return value

    return convert


def _w_list(text: str) -> list[float]:
    """Comma-separated UBC weights, each in W_RANGE."""
    one = _number(*W_RANGE)
    return [one(part) for part in text.split(",")]


def _output(path: Path | None, what: str, *inputs: Path | None) -> None:
    """Refuse an output path that would destroy an input or that cannot be written: one of
    the inputs (also through a link), a directory, a folder that does not exist. Nothing is
    created as a side effect."""
    if path is None:
        return
    from runbot_hw.recording.reader import same_file

    for source in inputs:
        if source is not None and same_file(source, path):
            raise ConfigError(f"{path}: {what} would overwrite the input {source}")
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory; {what} needs a file name")
    if not path.parent.is_dir():
        raise ConfigError(f"{path}: folder {path.parent} does not exist (for {what})")


_positive = _number(hi=1e7, positive=True)
_w = _number(*W_RANGE)
_seed = _integer(0, 2**63 - 1)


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
    run.add_argument("--rate", type=_number(hi=1000.0, positive=True), dest="rate_hz",
                     help="control rate in Hz (up to 1000)")
    run.add_argument("--w", type=_w, help="UBC control weight w of eq. (2)")
    run.add_argument("--calibration", type=Path, help="calibration YAML file")
    run.add_argument("--im", type=Path, help="internal-model weights YAML file")
    run.add_argument("--gait", help="gait profile name in the gaits file")
    run.add_argument("--log-dir", type=Path, help="directory for the MCAP log")
    run.add_argument("--duration", type=_positive, help="seconds of control ticks, then stop")
    run.add_argument("--socket", type=Path,
                     help="control socket (default $RUNTIME_DIRECTORY/control.sock, "
                     "else /tmp/runbot-UID/control.sock)")
    run.add_argument("--no-socket", action="store_true", help="serve no control socket")
    run.add_argument("--no-rt", action="store_true",
                     help="no SCHED_FIFO/mlockall for the control thread (they are taken when "
                     "permitted, and the log says which)")
    run.add_argument("--cpu", type=_integer(0, 4095), metavar="N",
                     help="pin the control thread to CPU N (best one the kernel sends few "
                     "interrupts to; see /proc/interrupts)")
    run.add_argument("--heartbeat", type=_positive, metavar="S",
                     help="latch in safe-off when no control request (e.g. `runbot ctl "
                     "heartbeat`) arrives for S seconds: a supervisor's dead-man switch")
    run.add_argument("--exit-on-fault", action="store_true",
                     help="end the run on a fault instead of latching in safe-off until "
                     "`runbot ctl reset`")

    ctl = sub.add_parser(
        "ctl",
        help="talk to a running daemon over its control socket",
        description="status | set w VALUE | set gait NAME | start | stop | estop | reset | "
        "heartbeat. "
        "A fault latches the daemon in safe-off until reset.",
    )
    ctl.add_argument("words", nargs="+", metavar="COMMAND")
    ctl.add_argument("--socket", type=Path, help="control socket of the daemon")

    off = sub.add_parser(
        "safe-off",
        help="put a board in safe-off and exit (for ExecStopPost=)",
        description="Open the board, set all motors to 0 V and the UBC to its zero position, "
        "close it. The board keeps its last outputs when the daemon dies; this is the cure.",
    )
    off.add_argument("--board", help="board URL (default: the config's)")
    off.add_argument("--config", type=Path)
    off.add_argument("--calibration", type=Path, help="for the UBC zero pulse width")

    cal = sub.add_parser(
        "calibrate",
        help="measure pots, motor signs, foot switches and accelerometer; write the YAML",
        description="With the robot hanging level in its jig: drive each joint to its "
        "mechanical stops at the calibration voltage, find directions from how the legs hang, "
        "read the foot switches lifted and standing and the accelerometer at rest. Each step "
        "checks what it measured and refuses with a reason. A person confirms each step (and "
        "can redo it) unless --auto. Ctrl-C or a refused step leaves the board in safe-off. "
        "--check compares the robot with an existing file and reports drift.",
    )
    cal.add_argument("--board", help="board URL (default: the config's board in its jig, "
                     "e.g. sim://?jig=1)")
    cal.add_argument("--robot", default="robot", help="robot name written into the file")
    cal.add_argument("--auto", action="store_true", help="no prompts")
    cal.add_argument("--out", type=Path, help="output (default calibration/<robot>.yaml)")
    cal.add_argument("--check", type=Path, metavar="YAML",
                     help="compare against this calibration instead of writing one")
    cal.add_argument("--drive", type=_number(hi=4.0, positive=True), default=0.6, metavar="V",
                     help="calibration voltage limit (default 0.6 V)")
    cal.add_argument("--config", type=Path)

    logp = sub.add_parser("log", help="inspect or repair MCAP logs",
                          description="info F: summary. recover F [-o OUT]: rebuild an "
                          "unfinished file (the daemon was killed) by a linear scan.")
    logp.add_argument("action", choices=("info", "recover"))
    logp.add_argument("file", type=Path)
    logp.add_argument("-o", "--out", type=Path, help="recover: output (default F.recovered.mcap)")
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
    sim.add_argument("--w", type=_w, help="UBC control weight w (default from the config)")
    sim.add_argument("--seed", type=_seed, default=0,
                     help="trial seed: start pose, noise, ground")
    sim.add_argument("--robot", type=_seed, default=0,
                     help="hidden robot number (0 matches calibration/sim.yaml)")
    sim.add_argument("--duration", type=_positive, default=60.0, help="seconds (default 60)")
    sim.add_argument("--realtime", action="store_true", help="pace to wall-clock time")
    sim.add_argument("--lean", type=_number(0.0, 180.0), metavar="DEG",
                     help="hold the UBC at DEG degrees, overriding the controller")
    sim.add_argument("--lean-from", type=_number(0.0, 1000.0), default=0.0, metavar="M",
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
    train = sub.add_parser(
        "train-im",
        help="train the forward internal model from level-floor logs",
        description="Train the 12-3-1 internal model as the paper did: drop the transient, "
        "shuffle, weights from [0.01, 0.05], target = a_AS of the next tick; incremental "
        "backpropagation (weights updated after each pattern) or batch iRPROP (fast); "
        "several seeds, the best on held-out logs kept. The logs must be walks with the UBC "
        "fixed at zero (w = 0), e.g. from `runbot experiment walks`.",
    )
    train.add_argument("logs", nargs="+", type=Path, metavar="LOG")
    train.add_argument("--inputs", default="both", choices=("both", "motor", "sensors"))
    train.add_argument("--method", default="batch", choices=("batch", "incremental"))
    train.add_argument("--epochs", type=_integer(1, 10**7), default=2000,
                       help="training epochs (default 2000)")
    train.add_argument("--restarts", type=_integer(1, 1000), default=3,
                       help="seeds tried (default 3)")
    train.add_argument("--rate", type=_positive, default=0.01,
                       help="incremental learning rate (default 0.01)")
    train.add_argument("--seed", type=_seed, default=0, help="seed of the first restart")
    train.add_argument("--skip", type=_number(0.0, 1e6), default=2.0, metavar="S",
                       help="seconds of transient dropped from each log (default 2)")
    train.add_argument("--max-patterns", type=_integer(1), metavar="N",
                       help="train on a random subset of N patterns (incremental is slow)")
    train.add_argument("--center-bias", action="store_true",
                       help="after training, set the output bias so the mean residual on the "
                       "training patterns is zero (what a converged fit has; any offset makes "
                       "eq. (2) drift the UBC on the level)")
    train.add_argument("--name", help="model name (default: the output file's stem)")
    train.add_argument("--curve", type=Path, metavar="PNG", help="plot the learning curve")
    train.add_argument("--out", type=Path, required=True, metavar="YAML")

    imp = sub.add_parser(
        "im",
        help="convert internal-model weights to and from FANN .net files",
        description="export F.yaml --fann OUT.net: write the weights as a FANN_FLO_2.1 "
        "network. import IN.net --out F.yaml: read a FANN 2.x 12-h-1 network (tanh hidden, "
        "linear output; inputs taken in calibration/im order).",
    )
    imp.add_argument("action", choices=("export", "import"))
    imp.add_argument("source", type=Path)
    imp.add_argument("--fann", type=Path, help="export: the .net file to write")
    imp.add_argument("--out", type=Path, help="import: the YAML file to write")
    imp.add_argument("--name", help="import: model name (default: the file's stem)")

    rep = sub.add_parser(
        "replay",
        help="feed a log's raw samples through the stages again",
        description="Replay a log offline. With its own settings the outputs are compared with "
        "the logged ones bit for bit; --w or --im show what other settings would have done.",
    )
    rep.add_argument("log", type=Path)
    rep.add_argument("--w", type=_w, help="another UBC control weight")
    rep.add_argument("--im", type=Path, help="other internal-model weights (YAML)")
    rep.add_argument("--csv", type=Path, help="write a_AS, a_IM, error, N_UBC per tick")
    rep.add_argument("--plot", type=Path, metavar="PNG", help="Fig. 9: a_AS, a_IM, error, N_UBC")
    rep.add_argument("--out", type=Path, metavar="MCAP", help="write the replayed ticks as a log")
    rep.add_argument("--check", action="store_true",
                     help="exit 1 unless the replay reproduces the log bit for bit")

    exp = sub.add_parser(
        "experiment",
        help="the paper's experiments on the simulated RunBot",
        description="walks: level walks with the UBC at zero, logged for train-im. "
        "fig4: learning curves by input set. exp1: Fig. 8, section of fall per w. "
        "exp2: Fig. 10, UBC equilibrium over track position. report: walks, fig4, exp1 and "
        "exp2 with the defaults, written to docs/experiments.md with its figures.",
    )
    exp.add_argument("which", choices=("walks", "fig4", "exp1", "exp2", "report"))
    exp.add_argument("--track", action="append", help="track (repeatable; exp1 default 1 and 2)")
    exp.add_argument("--w", type=_w_list, help="comma-separated w values (exp1, exp2)")
    exp.add_argument("--runs", type=_integer(1, 100_000), default=20,
                     help="runs per setting (default 20)")
    exp.add_argument("--jobs", type=_integer(1, 256), default=2,
                     help="worker processes (default 2)")
    exp.add_argument("--im", type=Path, help="internal-model weights (default: the config's)")
    exp.add_argument("--logs", nargs="*", type=Path, help="fig4: training logs")
    exp.add_argument("--epochs", type=_integer(1, 10**7), default=1500,
                     help="fig4: epochs (default 1500)")
    exp.add_argument("--duration", type=_positive, default=60.0, help="walks: seconds each")
    exp.add_argument("--config", type=Path, help="YAML config (default: config/runbot.yaml)")
    exp.add_argument("--out", type=Path,
                     help="directory for PNG, CSV and JSON (default logs/experiments)")
    return parser


def _ctl(args: argparse.Namespace) -> int:
    import json

    from runbot_hw.service import default_socket_path, request

    words = args.words
    if words[0] == "set":
        if len(words) != 3 or words[1] not in ("w", "gait"):
            raise ConfigError("usage: runbot ctl set w VALUE | runbot ctl set gait NAME")
        value: object = words[2]
        if words[1] == "w":
            try:
                value = float(words[2])
            except ValueError:
                raise ConfigError(f"set w: {words[2]!r} is not a number") from None
        line = {"cmd": "set", "key": words[1], "value": value}
    elif len(words) == 1:
        line = {"cmd": words[0]}
    else:
        raise ConfigError(f"unknown control command {' '.join(words)!r}")
    path = args.socket or default_socket_path()
    try:
        reply = request(path, line)
    except OSError as exc:
        raise LogError(f"{path}: no daemon answers on this socket ({exc.strerror or exc})") \
            from None
    except ValueError:
        raise LogError(f"{path}: the daemon's reply is not JSON") from None
    if not isinstance(reply, dict) or "ok" not in reply:
        raise LogError(f"{path}: the daemon's reply is not a control reply: {reply!r:.200}")
    if not reply.get("ok"):
        kind = reply.get("kind")
        print(f"runbot: {reply.get('error')}", file=sys.stderr)
        # a refused request is bad input; valid but not now (latched) a fault; busy a daemon
        # problem, like no answer at all
        return {"input": EXIT_INPUT, "state": EXIT_FAULT}.get(kind, EXIT_BOARD)
    result = reply["result"]
    if words[0] == "status":
        from runbot_hw.service import status_line

        print(status_line(result))
    print(json.dumps(result, indent=1, default=str))
    return 0


def _safe_off(args: argparse.Namespace) -> int:
    from firmware_io.board import open_board
    from runbot_hw.calibration import load_calibration

    config = load_config(args.config).replace(board=args.board, calibration=args.calibration)
    calibration = load_calibration(config.calibration)
    with open_board(config.board, ubc_zero_pulse_us=calibration.ubc_zero_pulse_us) as board:
        board.safe_off()
    print(f"{config.board}: motors 0 V, UBC at its zero position")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from firmware_io.board import open_board
    from runbot_hw.calibrate import Procedure, drift, write_calibration
    from runbot_hw.calibration import load_calibration
    from runbot_hw.config import PROJECT_ROOT

    config = load_config(args.config)
    out = args.out or PROJECT_ROOT / "calibration" / f"{args.robot}.yaml"
    if not args.check:
        _output(out, "the calibration")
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


def _log(args: argparse.Namespace) -> int:
    import json

    from runbot_hw.recording.reader import recover, summarise

    if args.action == "info":
        info = summarise(args.file)
        print(json.dumps(info, indent=1))
        if info["problem"]:
            print(f"runbot: error: {args.file}: {info['problem']}", file=sys.stderr)
            return EXIT_BOARD
        return 0
    out = args.out or args.file.with_suffix(".recovered.mcap")
    result = recover(args.file, out)
    print(f"{result.messages} messages recovered into {out}")
    if result.status == "unfinished":
        print(f"runbot: {args.file}: {result.problem}: the last, unfinished chunk is lost",
              file=sys.stderr)
    elif result.status == "damaged":
        print(f"runbot: error: {args.file}: {result.problem}; {result.chunks_skipped} "
              "chunk(s) skipped, their messages are lost", file=sys.stderr)
        return EXIT_BOARD
    return 0


def _im(args: argparse.Namespace) -> int:
    import yaml

    from runbot_hw.config import load_im
    from runbot_hw.fann import load_fann, to_fann

    if args.action == "export":
        if not args.fann:
            raise ConfigError("im export needs --fann OUT.net")
        _output(args.fann, "im export", args.source)
        args.fann.write_text(to_fann(load_im(args.source)), encoding="ascii")
        print(f"FANN network: {args.fann}")
        return 0
    if not args.out:
        raise ConfigError("im import needs --out F.yaml")
    _output(args.out, "im import", args.source)
    weights = load_fann(args.source, args.name)
    args.out.write_text(f"# imported from {args.source} by runbot im import\n"
                        + yaml.safe_dump({**weights.as_dict(), "source": str(args.source)},
                                         sort_keys=False, width=100), encoding="utf-8")
    print(f"weights: {args.out}")
    return 0


def _train(args: argparse.Namespace) -> int:
    import time

    import yaml

    from runbot_hw.train import load_dataset, train, weights_yaml

    _output(args.out, "train-im --out", *args.logs)
    _output(args.curve, "train-im --curve", *args.logs, args.out)
    data = load_dataset(args.logs, skip_s=args.skip)
    print(f"{len(data.y)} patterns from {len(args.logs)} log(s)", file=sys.stderr)
    last = [0.0]

    def progress(restart: int, epoch: int, epochs: int, mse: float) -> None:
        now = time.monotonic()
        if now - last[0] > 0.5 or epoch == epochs - 1:
            last[0] = now
            print(f"\rseed {restart + 1}/{args.restarts} epoch {epoch + 1}/{epochs} "
                  f"MSE {mse:.5f}", end="", file=sys.stderr, flush=True)

    result = train(data, inputs=args.inputs, method=args.method, epochs=args.epochs,
                   restarts=args.restarts, seed=args.seed, max_patterns=args.max_patterns,
                   rate=args.rate, center_bias=args.center_bias,
                   progress=progress)
    print(file=sys.stderr)
    name = args.name or args.out.stem
    args.out.write_text(
        f"# Forward internal model trained by runbot train-im ({args.method}, {args.inputs})\n"
        + yaml.safe_dump(weights_yaml(result, name, args.logs, args.method, args.epochs),
                         sort_keys=False, width=100),
        encoding="utf-8",
    )
    print(f"train MSE {result.train_mse:.5f}, held-out MSE {result.test_mse:.5f} "
          f"({result.seconds:.1f} s); weights: {args.out}")
    if args.curve:
        from runbot_hw.plots import plot_curves

        plot_curves({args.inputs: result.curve}, args.curve, f"train-im {name}")
        print(f"learning curve: {args.curve}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from runbot_hw.config import load_im
    from runbot_hw.replay import replay, write_csv

    for path, what in ((args.out, "replay --out"), (args.csv, "replay --csv"),
                       (args.plot, "replay --plot")):
        _output(path, what, args.log, args.im)
    im = load_im(args.im) if args.im else None
    result, pipeline, log = replay(args.log, w=args.w, im=im,
                                   with_truth=bool(args.plot or args.csv))
    rate = float(log.metadata.get("config", {}).get("rate_hz", 250.0))
    changed = args.w is not None or args.im is not None
    if result.identical:
        print(f"{result.ticks} ticks replayed: identical to the log, bit for bit")
    elif changed:
        print(f"{result.ticks} ticks replayed with changed settings; they first differ at "
              f"tick {result.first_diff_tick} ({result.first_diff})")
    else:
        print(f"{result.ticks} ticks replayed: DIFFERENT from the log from tick "
              f"{result.first_diff_tick}: {result.first_diff}")
    final = result.records[-1]
    print(f"final N_UBC {final.n_ubc:.4f} (UBC {final.ubc_deg:.1f}°), w = {pipeline.w:g}, "
          f"IM {pipeline.im.name}")
    if args.csv:
        write_csv(result, args.csv, rate)
        print(f"csv: {args.csv}")
    if args.plot:
        from runbot_hw.plots import plot_replay

        plot_replay(result, args.plot, rate, f"{args.log.name}, w = {pipeline.w:g}")
        print(f"plot: {args.plot}")
    if args.out:
        from runbot_hw.daemon import pipeline_metadata
        from runbot_hw.recording.writer import Recorder

        with Recorder(args.out, {**log.metadata, **pipeline_metadata(pipeline),
                                 "replay_of": str(args.log)}) as rec:
            for i, r in enumerate(result.records):
                rec.tick(i, r, {})
        print(f"log: {args.out}")
    if args.check and not result.identical:
        return EXIT_FAULT
    return 0


def _experiment(args: argparse.Namespace) -> int:
    import json

    from runbot_hw import experiments as ex

    out: Path = args.out or Path("logs/experiments")
    if args.out is None:  # the default folder is made as needed; a given one must have a home
        out.mkdir(parents=True, exist_ok=True)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a folder (experiment --out)")
    if not out.parent.is_dir():
        raise ConfigError(f"{out}: folder {out.parent} does not exist (experiment --out)")
    out.mkdir(exist_ok=True)
    executor = ex.ProcessExecutor(args.jobs)
    config = str(args.config) if args.config else None
    im = str(args.im) if args.im else None
    if args.which == "report":
        from runbot_hw.report import write_report

        path = write_report(executor, runs=args.runs, config=config, progress=ex.progress_bar)
        print(f"report: {path}")
        return 0
    if args.which == "walks":
        logs = ex.training_walks(config, range(args.runs), args.duration, out / "walks",
                                 executor, ex.progress_bar)
        print("\n".join(map(str, logs)))
        return 0
    if args.which == "fig4":
        from runbot_hw.plots import plot_curves

        if not args.logs:
            raise ConfigError("experiment fig4 needs --logs LOG ... (from `experiment walks`)")
        rows, curves = ex.fig4(args.logs, epochs=args.epochs)
        for row in rows:
            print(f"{row['inputs']:8s} train MSE {row['train_mse']:.5f}  "
                  f"held-out MSE {row['test_mse']:.5f}")
        plot_curves(curves, out / "fig4.png", "Fig. 4: IM learning curves by input set")
        (out / "fig4.json").write_text(json.dumps(rows, indent=1))
        print(f"plot: {out / 'fig4.png'}")
        return 0
    if args.which == "exp1":
        tracks = args.track or ["1", "2"]
        ws = args.w or [0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2]
        table = ex.exp1(config, tracks, ws, args.runs, executor, im=im,
                        progress=ex.progress_bar)
        (out / "exp1.json").write_text(json.dumps(table, indent=1))
        ex.write_exp1_csv(table, out / "exp1.csv")
        ex.plot_exp1(table, out / "exp1.png")
        for c in table["cells"]:
            print(f"track {c['track']} w={c['w']:<6g} success {c['success']:5.0%}  "
                  + " ".join(f"{k}:{v}" for k, v in c["counts"].items() if v))
        print(f"plot: {out / 'exp1.png'}; table: {out / 'exp1.csv'}")
        return 0
    settings = [("4", 0.1), ("5", 0.05)]
    if args.track:
        settings = [(t, w) for t in args.track for w in (args.w or [0.05])]
    result = ex.exp2(config, settings, args.runs, executor, im=im, progress=ex.progress_bar)
    (out / "exp2.json").write_text(json.dumps(result))
    ex.plot_exp2(result, out / "exp2.png")
    for c in result["curves"]:
        eq, lvl = c["equilibrium_part_iv_deg"], c["level_mean_deg"]
        print(f"track {c['track']} w={c['w']:g}: {c['n']} of {args.runs} reached G; "
              f"UBC in part IV {eq if eq is None else f'{eq:.1f}°'}, "
              f"on the level {lvl if lvl is None else f'{lvl:.1f}°'}")
    print(f"plot: {out / 'exp2.png'}")
    return 0


def _sim(args: argparse.Namespace) -> int:
    import json

    from runbot_hw.trial import run_trial

    config = load_config(args.config).replace(
        w=args.w, calibration=args.calibration, im=args.im, gait=args.gait,
        log_dir=args.log_dir,
    )
    _output(args.plot, "sim --plot")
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
    from runbot_hw.service import default_socket_path

    socket_path = None if args.no_socket else (args.socket or default_socket_path())
    result = asyncio.run(run_daemon(config, args.duration, socket_path=socket_path,
                                    latch=not args.exit_on_fault, realtime=not args.no_rt,
                                    heartbeat_s=args.heartbeat, cpu=args.cpu))
    loop = result.loop
    print(f"{loop.ticks} ticks at {config.rate_hz:g} Hz, {loop.missed} missed; log: {result.log}")
    if result.log_error:
        print(f"runbot: error: {result.log_error}", file=sys.stderr)
    if loop.fault:
        print(f"runbot: fault, board put in safe-off: {loop.fault}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_BOARD if result.log_error else 0


class Stopped(KeyboardInterrupt):
    """A terminating signal turned into an exception, so that every ``with board`` and
    ``finally`` on the way out runs (safe-off, a finished log) as for Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum: int, _frame: object) -> None:
    raise Stopped(signum)


def _stop_on_signals() -> None:
    """For the commands other than ``run`` (whose daemon handles signals itself)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    for name in ("SIGTERM", "SIGHUP", "SIGQUIT"):
        signal.signal(getattr(signal, name), _raise_stopped)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command != "run":
        _stop_on_signals()
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "sim":
            return _sim(args)
        if args.command == "ctl":
            return _ctl(args)
        if args.command == "safe-off":
            return _safe_off(args)
        if args.command == "log":
            return _log(args)
        if args.command == "calibrate":
            return _calibrate(args)
        if args.command == "im":
            return _im(args)
        if args.command == "train-im":
            return _train(args)
        if args.command == "replay":
            return _replay(args)
        if args.command == "experiment":
            return _experiment(args)
    except (ConfigError, BoardConfigError) as exc:
        print(f"runbot: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except CalibrationRefused as exc:
        print(f"runbot: calibration refused: {exc}", file=sys.stderr)
        return EXIT_FAULT
    except (BoardError, LogError, RunbotError) as exc:
        print(f"runbot: error: {exc}", file=sys.stderr)
        return EXIT_BOARD
    except OSError as exc:  # an output that cannot be written, a device gone mid-run
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"runbot: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BOARD
    except Stopped as exc:
        print(f"runbot: stopped by signal {exc.signum}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        return 130
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())
