"""``runbot calibrate``: measure the robot in its jig, step by step, and write (or check) its
calibration; a person answers at the terminal, or ``--auto`` runs unattended on a jig the
board can move."""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import shutil
import sys
import termios
import textwrap
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from runbot_hw.cli.common import EXIT_FAULT, add_out, add_settings, check_output, log, number
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import resolve_file
from runbot_hw.errors import ConfigError
from runbot_hw.offline.calibrate import GO, QUIT, REDO, SAVE, Question, Step

NOT_A_TERMINAL = (
    "calibrate: standard input is not a terminal, so nobody can answer its steps: run it in a "
    "terminal, or unattended with --auto on a board whose jig it moves (e.g. --board "
    "'sim://?jig=1')")
KEYS = {"\r": GO, "\n": GO, "r": REDO, "R": REDO, "q": QUIT, "Q": QUIT, "y": SAVE, "Y": SAVE,
        "\x04": QUIT}
"""Keys a person presses (Ctrl-D, or a terminal that went away, quits)."""
LABELS = {GO: "Enter", REDO: "r", QUIT: "q", SAVE: "y"}
REDRAW_S = 0.1
ERASE = "\r\x1b[K"


def register(sub: Any) -> None:
    cal = sub.add_parser(
        "calibrate",
        help="measure pots, motor signs, foot switches, accelerometer and UBC; write the YAML",
        description="With the robot hanging level in its jig, step by step: each step says "
        "what to do and shows the live reading; the motors drive each joint to its mechanical "
        "stops at the calibration voltage, directions come from how the legs hang; the foot "
        "switches are read lifted and standing, the accelerometer at rest (and tilted, where "
        "the jig tilts), the UBC's pulse widths typed. Each step shows its values against the "
        "robot model with a warning for each implausible one; r redoes it, Enter goes on, q "
        "quits without writing anything. The file is written after the summary is confirmed "
        "(an old one is kept as .bak). It needs a terminal; --auto runs the same steps "
        "unattended on a board whose jig it moves (sim://?jig=1) and refuses to write a "
        "calibration with warnings. Ctrl-C or a refused step leaves the board in safe-off. "
        "--check compares the robot with an existing file and reports drift (exit 1).")
    add_settings(cal, "config")
    cal.add_argument("--board", metavar="URL",
                     help="board URL (default: the config's board in its jig, e.g. "
                     "sim://?jig=1)")
    cal.add_argument("--robot", default="robot", type=robot_name,
                     help="robot name written into the file (and its default name)")
    cal.add_argument("--auto", action="store_true",
                     help="no person: Enter at every step, the nominal UBC pulse widths; needs "
                     "a board whose jig it moves")
    add_out(cal, "output (default ./<robot>.yaml; an old file is kept as .bak)",
            metavar="YAML")
    cal.add_argument("--check", type=Path, metavar="YAML",
                     help="compare against this calibration (a file, or a shipped one by its "
                     "bare name, e.g. sim) instead of writing one")
    cal.add_argument("--drive", type=number(hi=4.0, positive=True), default=0.6, metavar="V",
                     help="calibration voltage limit (default 0.6 V)")
    cal.set_defaults(func=calibrate_command)


def robot_name(text: str) -> str:
    """An argparse type: a robot's name, which also names the default output file."""
    if not text.strip() or len(text) > 64 or not text.isprintable() or any(
            c in text for c in "/\\"):
        raise argparse.ArgumentTypeError(
            f"expected a name of 1–64 printable characters without / or \\, got {text!r}")
    return text


class Terminal:
    """A person at the robot: each step's text on the terminal, single keys (r, q and y need
    no Enter), the live reading redrawn in place while a step waits or measures."""

    person = True

    def __init__(self, rate_hz: float, fd: int | None = None, out: TextIO | None = None) -> None:
        self.fd = sys.stdin.fileno() if fd is None else fd
        self.out = out or sys.stdout
        self.period_s = 1.0 / rate_hz
        self.redraw = self.out.isatty()
        self._open_line = False
        self._drawn = 0.0
        self._saved: list[Any] | None = None

    def __enter__(self) -> Terminal:
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)  # keys arrive one at a time and are not echoed
        return self

    def __exit__(self, *_exc: object) -> None:
        self._clear()
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)

    def _write(self, text: str) -> None:
        self.out.write(text)
        self.out.flush()

    def _draw(self, text: str) -> None:
        """Redraw the live line, cut to the terminal's width (a wrapped line could not be
        redrawn in place), at most every REDRAW_S."""
        now = time.monotonic()
        if self.redraw and now - self._drawn >= REDRAW_S:
            self._drawn = now
            self._write(f"{ERASE}  {text}"[:len(ERASE) + self._columns() - 1])
            self._open_line = True

    def _columns(self) -> int:
        return shutil.get_terminal_size((100, 24)).columns

    def _clear(self) -> None:
        """Erase a live line that is over (a measurement's)."""
        if self._open_line:
            self._write(ERASE)
            self._open_line = False

    def _keep(self, text: str, label: str) -> None:
        """End the live line on its last reading and the key pressed."""
        shown = f"{text}   [{label}]" if text else f"[{label}]"
        self._write(f"{ERASE if self.redraw else ''}  {shown}\n")
        self._open_line = False

    def announce(self, step: Step, number: int, total: int) -> None:
        text = "\n".join(f"  {line}" for line in textwrap.wrap(step.instruction, 88))
        self.say(f"\nStep {number}/{total}: {step.title}\n{text}")

    def say(self, text: str) -> None:
        """A line of text; a long warning wraps under its mark."""
        self._clear()
        width = max(40, self._columns() - 1)
        for line in text.split("\n"):
            indent = " " * (len(line) - len(line.lstrip(" !")))
            self._write((textwrap.fill(line, width, subsequent_indent=indent)
                         if len(line) > width else line) + "\n")

    def live(self, text: str) -> None:
        self._draw(text)

    def _key(self, timeout_s: float) -> str | None:
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return None
        try:
            data = os.read(self.fd, 1)
        except OSError:  # the terminal went away
            data = b""
        return data.decode("latin-1") if data else "\x04"

    def _wait(self, poll: Callable[[], str], suffix: str = "") -> tuple[str, str]:
        """Run the board and redraw the live reading (and ``suffix``) until a key; the key
        and the last line shown."""
        due = time.monotonic()
        while True:
            shown = poll() + suffix
            self._draw(shown)
            due += self.period_s
            key = self._key(max(0.0, due - time.monotonic()))
            if key is not None:
                return key, shown

    def ask(self, question: Question, poll: Callable[[], str]) -> str:
        self._clear()
        if question.kind == "value":
            return self._line(question, poll)
        self._write(f"  {question.text}\n")
        while True:
            key, shown = self._wait(poll)
            answer = KEYS.get(key)
            if answer is not None and answer in question.keys:
                self._keep(shown, LABELS[answer])
                return answer

    def _line(self, question: Question, poll: Callable[[], str]) -> str:
        """A typed value, edited in place (Backspace, Ctrl-U); Ctrl-D quits."""
        typed = ""
        while True:
            key, shown = self._wait(poll, f"   {question.text}: {typed}")
            if key in ("\r", "\n"):
                self._keep(shown, "Enter")
                return typed
            if key == "\x04":
                self._keep(shown, "Ctrl-D")
                return QUIT
            if key in ("\x7f", "\b"):
                typed = typed[:-1]
            elif key == "\x15":
                typed = ""
            elif " " <= key <= "~" and len(typed) < 40:
                typed += key
            self._drawn = 0.0  # show the edit at once


def _stdin_is_terminal() -> bool:
    try:
        return sys.stdin.isatty()
    except (AttributeError, ValueError):  # closed, or replaced by something without a tty
        return False


def calibrate_command(args: argparse.Namespace) -> int:
    from firmware_io.board import open_board
    from runbot_hw.controller.calibration import load_calibration
    from runbot_hw.offline.calibrate import CalibrationQuit, Procedure, Scripted

    config = load_config(resolve_file("config", args.config) if args.config else None)
    out = args.out or Path(f"{args.robot}.yaml")
    if not args.check:
        check_output(out, "the calibration",
                     resolve_file("config", args.config) if args.config else None)
    elif args.out is not None:
        raise ConfigError("--check compares with a calibration and writes none: drop -o")
    else:
        args.check = resolve_file("calibration", args.check)
        load_calibration(args.check)  # a bad file is refused before the robot moves
    if not args.auto and not _stdin_is_terminal():
        raise ConfigError(NOT_A_TERMINAL)
    url = args.board or (config.board + ("&" if "?" in config.board else "?") + "jig=1"
                         if config.board.startswith("sim://") else config.board)
    board = open_board(url, rate_hz=config.rate_hz)
    responder = Scripted(out=print) if args.auto else Terminal(config.rate_hz)
    with board, contextlib.ExitStack() as stack:
        if isinstance(responder, Terminal):
            stack.enter_context(responder)
        procedure = Procedure(board, responder, rate_hz=config.rate_hz, drive_v=args.drive)
        try:
            data = procedure.run(args.robot, board.calibration_kind)
            if args.check:
                return _report_drift(data, args.check)
            procedure.confirm(str(out))
        except CalibrationQuit as exc:
            kept = f", {out} unchanged" if out.exists() and not args.check else ""
            log.warning(f"{exc}: nothing written{kept}")
            return EXIT_FAULT
    return _write(data, out)


def _report_drift(data: dict[str, Any], reference: Path) -> int:
    from runbot_hw.controller.calibration import load_calibration
    from runbot_hw.offline.calibrate import drift

    problems = drift(data, load_calibration(reference))
    for line in problems:
        print(f"drift: {line}")
    print(f"{reference}: " + ("matches the robot" if not problems
                              else f"{len(problems)} problem(s)"))
    return EXIT_FAULT if problems else 0


def _write(data: dict[str, Any], out: Path) -> int:
    from runbot_hw.offline.calibrate import write_calibration

    backup = write_calibration(data, out)
    print(f"calibration: {out}" + (f" (previous kept as {backup})" if backup else ""))
    return 0
