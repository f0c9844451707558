"""What several commands share: exit statuses, argument types, the settings group, output
checks and the messages logger.

Results go to stdout with ``print``; messages (what a command is doing, warnings, errors) go
to stderr through the ``runbot`` logger, so ``-v/-q`` apply to them and, under systemd, they
reach the journal with their level.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

from runbot_hw.config.run_config import Config, load_config
from runbot_hw.config.shipped_files import DEFAULT_CALIBRATIONS, resolve_file, shipped_file
from runbot_hw.controller.stages.body_controller import W_RANGE
from runbot_hw.controller.stages.internal_model import LEARNING_METHODS
from runbot_hw.errors import ConfigError
from runbot_hw.terminal import printable

EXIT_OK = 0
EXIT_FAULT = 1
"""The run ended on a fault (board in safe-off), a check failed, or a request was refused in
the present state."""
EXIT_INPUT = 2
"""Bad input: a file, a URL, a flag, a refused request."""
EXIT_BOARD = 3
"""A board or log error: no device, no daemon, a damaged log, an output that cannot be
written."""

log = logging.getLogger("runbot")


# -- argument types --------------------------------------------------------------------------

PLAIN_NUMBER = re.compile(
    r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|(?i:nan|inf|infinity))")
"""A decimal as a person types it; NaN and infinities pass, to be refused as not finite."""


def number(lo: float | None = None, hi: float | None = None, *,
           positive: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float written plainly (digits, a point, an exponent: not
    the ``1_0`` or other scripts' digits Python's float() also takes, where a typo for 0.3
    would drive 3 V), > 0 when ``positive``, within [lo, hi]."""

    def convert(text: str) -> float:
        if not PLAIN_NUMBER.fullmatch(text.strip()):
            raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}")
        value = float(text)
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


def given_path(text: str) -> Path:
    """A path typed on the command line; an empty one (an unset shell variable) is refused,
    not taken as the current folder."""
    if not text:
        raise argparse.ArgumentTypeError("an empty name, not a path (an unset variable?)")
    return Path(text)


def integer(lo: int = 0, hi: int | None = None) -> Callable[[str], int]:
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


positive = number(hi=1e7, positive=True)
w_value = number(*W_RANGE)
seed = integer(0, 2**63 - 1)


def w_list(text: str) -> list[float]:
    """Comma-separated UBC weights, each in W_RANGE."""
    return [w_value(part) for part in text.split(",")]


# -- argument groups -------------------------------------------------------------------------

SETTINGS = ("config", "board", "calibration", "im", "gait", "w", "ubc_start_deg", "log_dir")


def add_settings(parser: argparse.ArgumentParser, *names: str, sweep_w: bool = False) -> None:
    """The controller settings a command takes (a subset of :data:`SETTINGS`), one
    definition for every command: a config file and the overrides of its keys."""
    group = parser.add_argument_group("settings (override the config file)")
    helps: dict[str, tuple[dict[str, Any], str]] = {
        "config": ({"type": Path, "metavar": "YAML"},
                   "YAML config (default: the shipped config/runbot.yaml)"),
        "board": ({"metavar": "URL"}, "board URL, e.g. mock://, 'sim://?track=1&seed=3', "
                  "usbdux://, serial:///dev/ttyACM0"),
        "calibration": ({"type": Path, "metavar": "YAML"}, "calibration file of the robot"),
        "im": ({"type": Path, "metavar": "YAML"}, "internal-model weights file"),
        "gait": ({"metavar": "NAME"}, "gait profile name in the config's gaits file"),
        "w": ({"type": w_list if sweep_w else w_value, "metavar": "W[,W...]" if sweep_w
               else "W"}, "UBC control weight w of eq. (2)"
              + (", comma-separated to sweep" if sweep_w else "")),
        "ubc_start_deg": ({"type": number(0.0, 180.0), "metavar": "DEG"},
                          "the UBC's angle at the start (default its zero position); with "
                          "--w 0 it stays there, a fixed lean"),
        "log_dir": ({"type": Path, "metavar": "DIR"}, "folder for the MCAP logs"),
    }
    for name in names:
        kwargs, text = helps[name]
        group.add_argument("--" + name.replace("_", "-"), help=text, **kwargs)


def settings(args: argparse.Namespace) -> Config:
    """The config file with the command's overrides applied. Bare names of shipped files
    work on the command line too (``--calibration mock``, ``--config mock``); a board chosen
    by ``--board`` without ``--calibration`` brings its kind's shipped calibration when the
    config's is for another kind (``--board mock://`` alone works)."""
    overrides = {name: getattr(args, name, None) for name in SETTINGS if name != "config"}
    if isinstance(overrides.get("w"), list):
        overrides["w"] = None  # a sweep: each run sets its own
    for key in ("calibration", "im"):
        value = overrides.get(key)
        if value is not None:
            overrides[key] = resolve_file(key, value)
    overrides["rate_hz"] = getattr(args, "rate_hz", None)
    if getattr(args, "learn_im", False):
        overrides["learn_im"] = True
    if getattr(args, "learn_w", False):
        overrides["learn_w"] = True
    overrides["im_rate"] = getattr(args, "im_rate", None)
    overrides["im_method"] = getattr(args, "im_method", None)
    gate = getattr(args, "im_gate", None)
    if gate is not None and gate != "off":
        overrides["im_gate_n"] = gate
    config_path = getattr(args, "config", None)
    if config_path is not None:
        config_path = resolve_file("config", config_path)
    config = load_config(config_path).replace(**overrides)
    if gate == "off":  # replace() ignores None, which here means "learn on every tick"
        config = dataclasses.replace(config, im_gate_n=None)
    if overrides.get("board") is not None and overrides.get("calibration") is None:
        config = config.replace(calibration=matching_calibration(config))
    return config


def matching_calibration(config: Config) -> Path:
    """The config's calibration if it fits the board's kind, else the shipped one for that
    kind (when there is one; else the config's, which the daemon then refuses by name)."""
    from firmware_io.board import open_board
    from runbot_hw.controller.calibration import load_calibration

    kind = open_board(config.board, rate_hz=config.rate_hz).calibration_kind
    if load_calibration(config.calibration).board == kind or kind not in DEFAULT_CALIBRATIONS:
        return config.calibration
    path = shipped_file("calibration", DEFAULT_CALIBRATIONS[kind])
    log.debug(f"board {config.board}: using the shipped calibration {path}")
    return path


def add_learn_im(parser: argparse.ArgumentParser) -> None:
    """``--learn-im`` and its settings (override the config's ``im_learning:``)."""
    learn = parser.add_argument_group("online IM learning (beyond the paper)")
    learn.add_argument("--learn-im", action="store_true",
                       help="update the IM's weights every tick from its own prediction error "
                       "(incremental backprop), only while the UBC is at its zero")
    learn.add_argument("--im-method", choices=LEARNING_METHODS,
                       help="--learn-im: backprop (incremental, as the paper's offline "
                       "training; the default) or ekf (extended Kalman filter over all the "
                       "weights: from random weights near the offline IM in 60 s; p0, r, q in "
                       "the config's im_learning)")
    learn.add_argument("--im-rate", type=number(0.0, 10.0, positive=True),
                       help="--learn-im with backprop: learning rate (config "
                       "im_learning.rate, default "
                       "0.002, slow enough to leave a slope's error to the body controller)")
    learn.add_argument("--im-gate", type=_gate, metavar="N|off",
                       help="--learn-im: learn while |N_UBC - 1| <= N (default 0.05); off: "
                       "on every tick, which learns a slope's error away")
    learn.add_argument("--im-out", type=Path, metavar="FILE.yaml",
                       help="--learn-im: write the learned weights as an IM file at the end")
    learn.add_argument("--learn-w", action="store_true",
                       help="learn w inside the run by ICO: each near-fall (a_AS low-passed "
                       "past w_learning.theta) raises w by mu times the size of the "
                       "low-passed prediction error (stages.ico.IcoOnline; settings in the "
                       "config's w_learning)")


def _gate(text: str) -> float | str:
    return "off" if text == "off" else number(0.0, 4.0)(text)


def check_learn_im(args: argparse.Namespace, config: Config, command: str) -> None:
    check_output(args.im_out, f"{command} --im-out", config.im, config.calibration,
                 Path(config.source) if config.source != "<defaults>" else None)
    if args.im_out is not None and not config.learn_im:
        raise ConfigError(f"{command} --im-out writes what --learn-im learned: add --learn-im")


def learning_summary(config: Config) -> str:
    """The online learning rule and its parameters, in a few words."""
    if config.im_method == "ekf":
        return f"EKF p0 {config.im_p0:g}, r {config.im_r:g}, q {config.im_q:g}"
    return f"backprop, rate {config.im_rate:g}"


def write_learned_im(path: Path | None, weights: Any, config: Config, what: str) -> None:
    """The learned IM as an IM file (atomically), named after the file."""
    if path is None or weights is None:
        return
    from runbot_hw.yaml_files import write_yaml

    learned = dataclasses.replace(weights, name=path.stem)
    write_yaml(path, {**learned.as_dict(), "source": "runbot --learn-im"},
               f"IM weights learned online from {config.im.name}: {what}, "
               f"{learning_summary(config)}, gate {config.im_gate_n}")
    log.info(f"learned IM: {path}")


TAG_KEY = re.compile(r"[A-Za-z0-9_.-]{1,64}")


def tag(text: str) -> tuple[str, str]:
    """An argparse type: ``KEY=VALUE`` with a short plain key and a printable value."""
    key, sep, value = text.partition("=")
    shown = repr(text if len(text) <= 60 else text[:60] + "…")
    if not sep or not TAG_KEY.fullmatch(key):
        raise argparse.ArgumentTypeError(f"{shown}: want KEY=VALUE, KEY of letters, digits "
                                         "and _.- (at most 64)")
    if len(value) > 200 or not value.isprintable():
        raise argparse.ArgumentTypeError(f"{shown}: the value must be printable, at most 200 "
                                         "characters")
    return key, value


def note(text: str) -> str:
    """An argparse type: a note of printable text."""
    from runbot_hw.daemon.command_table import CommandRefused, check_note

    try:
        return check_note(text)
    except CommandRefused as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_record(parser: argparse.ArgumentParser) -> None:
    """``--note`` and ``--tag``: what the operator says of a run, kept in its log."""
    parser.add_argument("--note", type=note, metavar="TEXT",
                        help="a note on this run, kept in the log (`runbot log list` shows it)")
    parser.add_argument("--tag", type=tag, action="append", default=[], metavar="KEY=VALUE",
                        help="a tag of this run, kept in the log (repeatable; `runbot log list "
                        "--tag KEY=VALUE` finds the runs that have it)")


def record_settings(config: Config, args: argparse.Namespace) -> Config:
    """The config with the run's note and tags (the last of a repeated key wins)."""
    tags = dict(getattr(args, "tag", []) or [])
    return dataclasses.replace(config, note=getattr(args, "note", None),
                               tags=tuple(sorted(tags.items())))


def add_live(parser: argparse.ArgumentParser) -> None:
    """``--live [HOST:]PORT``: serve the run to Foxglove (runbot_hw.live.view)."""
    parser.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="[HOST:]PORT",
                        help="serve the run's topics live to Foxglove over its WebSocket "
                        "protocol (default 127.0.0.1:8765; only loopback unless a host is "
                        "given); open Foxglove, 'Open connection', ws://HOST:PORT")


def start_live(text: str | None, control: Path | None = None, console: bool = False) -> Any:
    """The live view for ``--live``, or None; ``control`` (the daemon's control socket) shows
    the run's parameters in Foxglove, and with ``console`` lets Foxglove change the run."""
    if text is None:
        return None
    from runbot_hw.live.view import LiveView, parse_address

    view = LiveView(parse_address(text), control=control, console=console)
    log.info(f"live view: {view.url} (Foxglove: Open connection)")
    return view


def add_out(parser: argparse.ArgumentParser, what: str, *, required: bool = False,
            metavar: str = "FILE") -> None:
    """``-o/--out``: every command's output file has this name."""
    parser.add_argument("-o", "--out", type=Path, required=required, metavar=metavar,
                        help=what)


def check_output(path: Path | None, what: str, *inputs: Path | None, png: bool = False) -> None:
    """Refuse an output path that would destroy an input or cannot be written: one of the
    inputs (also through a link), a directory, a folder that does not exist; with ``png``, a
    name that does not end in .png (the plots are PNGs). Nothing is created as a side
    effect."""
    if path is None:
        return
    from runbot_hw.output_files import output_problem, same_file

    for source in inputs:
        if source is not None and same_file(source, path):
            raise ConfigError(f"{path}: {what} would overwrite the input {source}")
    if png and path.suffix.lower() != ".png":
        raise ConfigError(f"{path}: {what} writes a PNG: give a name ending in .png")
    problem = output_problem(path)
    if problem:
        raise ConfigError(f"{path}: {problem} (for {what})")


# -- messages --------------------------------------------------------------------------------

class _Formatter(logging.Formatter):
    """``runbot: error: …`` on a terminal or in a file; with a syslog priority prefix
    (``<3>``) when stderr is the journal, which then keeps the level."""

    PRIORITY: ClassVar[dict[int, int]] = {
        logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3,
        logging.CRITICAL: 2}

    def __init__(self, journal: bool) -> None:
        super().__init__()
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno == logging.INFO else f"{record.levelname.lower()}: "
        message = "\n".join(printable(line) for line in record.getMessage().split("\n"))
        text = f"runbot: {level}{message}"  # a path from a config cannot reach the screen raw
        if self.journal:
            return f"<{self.PRIORITY.get(record.levelno, 6)}>{text}"
        return text


class _StderrHandler(logging.Handler):
    """Writes to whatever ``sys.stderr`` is when the message comes (not when set up)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
            sys.stderr.flush()
        except (OSError, ValueError):  # stderr closed: nowhere left to say it
            pass


def stderr_is_journal() -> bool:
    """systemd sets $JOURNAL_STREAM to the device:inode of the stream it connected."""
    stream = os.environ.get("JOURNAL_STREAM", "")
    try:
        st = os.fstat(sys.stderr.fileno())
    except (OSError, ValueError):
        return False
    return stream == f"{st.st_dev}:{st.st_ino}"


def setup_logging(verbosity: int) -> None:
    """-q: warnings and errors; default: also what a command does; -v: also debug."""
    level = {-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG)
    if verbosity < -1:
        level = logging.ERROR
    handler = _StderrHandler()
    handler.setFormatter(_Formatter(stderr_is_journal()))
    root = logging.getLogger("runbot")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False
    logging.getLogger("runbot_hw").handlers[:] = [handler]
    logging.getLogger("runbot_hw").setLevel(level)
    logging.getLogger("runbot_hw").propagate = False
