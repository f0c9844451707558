"""``runbot jog``: move one joint (or the UBC) by hand with a dead-man, to check wiring and
polarity before the first walk.

The value is written to the board as it is, DA volts or a pulse width: the calibration's
motor sign is not applied (jog is how a lab finds it), but its limits are: a value beyond a
motor's ``limit_v`` or outside the UBC's calibrated pulse widths is refused before the board
opens. On a terminal the output is held only while a key is held: a terminal reports no key
release, so the dead-man sees input stop, :data:`KEY_GAP_S` after the last repeated key
(:data:`FIRST_KEY_S` after a first press, which covers the keyboard's repeat delay), and the
next tick writes the safe command; a hold longer than ``--hold-s`` stops too, until the key is
let go and pressed again. Without a terminal the output is held for ``--hold-s`` from the
start. Every end (``q``, Ctrl-C, a signal, a fault, the timeout without a terminal) leaves the
board in safe-off.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import sys
import termios
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, TextIO

from firmware_io.board import Board
from firmware_io.samples import JOINTS, RawCommand, RawSample, zero_command
from runbot_hw.cli.common import EXIT_FAULT, add_settings, log, number, settings
from runbot_hw.errors import ConfigError

UBC = "ubc"
KEY_GAP_S = 0.15
"""Input gap taken as the key's release: longer than a keyboard's repeat interval (30–100 ms
on X11, the Linux console and over SSH)."""
FIRST_KEY_S = 0.6
"""After the first key of a press: longer than a keyboard's repeat delay (250–500 ms)."""
SHOW_S = 0.1
"""How often the reading is printed."""


def register(sub: Any) -> None:
    jog = sub.add_parser(
        "jog", help="move one joint or the UBC by hand, with a dead-man",
        description="Write VALUE to one output while a key is held (on a terminal; q ends) "
        "and print the pot reading live; the other motors stay at 0 V and the UBC at its zero "
        "pulse. VALUE is DA volts for a joint (the calibration's sign is not applied: this is "
        "how to find it; its limit_v is) or a pulse width in µs for the UBC (within the "
        "calibrated ends). Without a terminal the output is held for --hold-s, then safe-off. "
        "Exit status 0, 1 on a fault (safe-off), 2 for a value beyond the calibration, 3 for a "
        "board error.")
    jog.add_argument("joint", choices=(*JOINTS, UBC), metavar="JOINT",
                     help=f"one of {', '.join(JOINTS)}, or {UBC}")
    jog.add_argument("value", type=number(-1e4, 1e4), metavar="VALUE",
                     help="DA volts for a joint, pulse width in µs for the UBC")
    jog.add_argument("--hold-s", type=number(0.0, 600.0, positive=True), default=2.0,
                     metavar="S", help="longest hold of the output in one go (default 2 s)")
    add_settings(jog, "config", "board", "calibration")
    jog.set_defaults(func=jog_command)


@dataclass
class DeadMan:
    """The output is on while input keeps arriving (``feed``), for at most ``hold_s`` in one
    go; after a timeout, input must stop (the key let go) before a new press counts."""

    hold_s: float
    first_s: float = FIRST_KEY_S
    gap_s: float = KEY_GAP_S
    pressed_at: float | None = None
    last_key: float = -1e9
    blocked: bool = False

    def feed(self, now: float) -> None:
        if self.pressed_at is None and not self.blocked:
            self.pressed_at = now
        self.last_key = now

    def active(self, now: float) -> bool:
        """Whether the output is held at ``now``; updates the state."""
        if self.blocked and now - self.last_key > self.gap_s:
            self.blocked = False
        if self.pressed_at is None:
            return False
        wait = self.first_s if self.last_key == self.pressed_at else self.gap_s
        if now - self.last_key > wait:
            self.pressed_at = None
            return False
        if now - self.pressed_at >= self.hold_s:
            self.pressed_at, self.blocked = None, True
            return False
        return True


class TerminalKeys:
    """Key presses from a terminal in cbreak mode (no echo, no line buffering; Ctrl-C still
    interrupts), restored on exit."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.quit = False
        self._saved: list[Any] | None = None

    def __enter__(self) -> TerminalKeys:
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)

    def pressed(self) -> bool:
        """Whether a key came since the last call (never blocks); ``q`` sets :attr:`quit`."""
        if not select.select([self.fd], [], [], 0)[0]:
            return False
        data = os.read(self.fd, 1024)
        if not data or b"q" in data or b"Q" in data:
            self.quit = True
            return False
        return True


def check_value(joint: str, value: float, calibration: Any) -> RawCommand:
    """The command to hold, or the one-line refusal of a value beyond the calibration."""
    zero = zero_command(calibration.ubc_zero_pulse_us)
    if joint == UBC:
        lo, hi = sorted((calibration.ubc.pulse_us_at_min, calibration.ubc.pulse_us_at_max))
        if not lo <= value <= hi:
            raise ConfigError(f"jog ubc {value:g}: outside the calibrated UBC pulse widths "
                              f"{lo:g}–{hi:g} µs of {calibration.source}")
        return RawCommand(zero.motor_v, value)
    limit = calibration.motors[JOINTS.index(joint)].limit_v
    if abs(value) > limit:
        raise ConfigError(f"jog {joint} {value:g} V: beyond the calibrated limit ±{limit:g} V "
                          f"of motors.{joint}.limit_v in {calibration.source}")
    return RawCommand({**zero.motor_v, joint: value}, zero.ubc_pulse_us)


def reading(joint: str, sample: RawSample, calibration: Any, command: RawCommand) -> str:
    """One line: the joint's pot in volts and degrees (the accelerometer for the UBC) and what
    is written."""
    if joint == UBC:
        return (f"ubc  out {command.ubc_pulse_us:7.1f} µs   accel "
                f"{sample.analog['accel']:+.3f} V")
    i = JOINTS.index(joint)
    cal = calibration.joints[i]
    volts = sample.analog[joint]
    return (f"{joint}  pot {volts:+.3f} V  {cal.offset_deg + cal.gain_deg_per_v * volts:6.1f}°"
            f"   out {command.motor_v[joint]:+.3f} V")


@dataclass
class JogResult:
    ticks: int
    held_ticks: int
    fault: str | None = None


def jog(board: Board, joint: str, hold: RawCommand, calibration: Any, hold_s: float,
        keys: TerminalKeys | None, out: TextIO, pacer: Any) -> JogResult:
    """The paced loop: read, write the held or the safe command, show; safe-off at the end,
    whatever ends it."""
    from runbot_hw.daemon.safety import sample_fault

    safe = zero_command(board.ubc_zero_pulse_us)
    dead = DeadMan(hold_s)
    result, shown, end = JogResult(0, 0), -1.0, "\n" if keys is None else "\r"
    pacer.start()
    start = time.monotonic()
    try:
        while keys is None or not keys.quit:
            _late, skipped = pacer.wait()
            now = time.monotonic()
            if keys is None:  # no dead-man to hold: held from the start for hold_s
                held = now - start < hold_s
                if not held:
                    break
            else:
                if keys.pressed():
                    dead.feed(now)
                held = dead.active(now)
            sample = board.read()
            result.fault = sample_fault(sample)
            if result.fault is not None:
                break
            command = hold if held else safe
            board.write(command)
            result.ticks += 1 + skipped
            result.held_ticks += held
            if now - shown >= SHOW_S:
                shown = now
                out.write(reading(joint, sample, calibration, command) + end)
                out.flush()
    finally:
        board.safe_off()
    return result


@contextlib.contextmanager
def terminal_keys() -> Iterator[TerminalKeys | None]:
    """The terminal's keys when stdin is one, else None (held for --hold-s from the start)."""
    if not sys.stdin.isatty():
        yield None
        return
    with TerminalKeys(sys.stdin.fileno()) as keys:
        yield keys


def jog_command(args: argparse.Namespace) -> int:
    from firmware_io.board import open_board
    from runbot_hw.controller.calibration import load_calibration
    from runbot_hw.daemon.assembly import check_calibration_fits
    from runbot_hw.daemon.control_loop import LockstepPacer, RealTimePacer

    config = settings(args)
    calibration = load_calibration(config.calibration)
    hold = check_value(args.joint, args.value, calibration)  # before anything moves
    board = open_board(config.board, rate_hz=config.rate_hz,
                       ubc_zero_pulse_us=calibration.ubc_zero_pulse_us)
    check_calibration_fits(calibration, board.calibration_kind)
    pacer = LockstepPacer() if board.clocked and not board.simulated_time \
        else RealTimePacer(config.rate_hz, spin_ns=0)
    with board, terminal_keys() as keys:
        log.info(f"jog {args.joint} at {args.value:g} {'µs' if args.joint == UBC else 'V'} on "
                 f"{config.board}: " + ("hold a key to move, q to end" if keys is not None
                                        else f"held for {args.hold_s:g} s"))
        result = jog(board, args.joint, hold, calibration, args.hold_s, keys, sys.stdout,
                     pacer)
    if keys is not None:
        print()
    print(f"held {result.held_ticks} of {result.ticks} ticks at {config.rate_hz:g} Hz; "
          "safe-off written")
    if result.fault is not None:
        log.error(f"fault, board put in safe-off: {result.fault}")
        return EXIT_FAULT
    return 0
