"""The run-time commands of the daemon, one table for the control loop, the control socket and
``runbot ctl``.

A command is typed as words (``runbot ctl set w 0.05``), travels as a JSON line
(``{"cmd": "set", "key": "w", "value": 0.05}``) and reaches the loop as a name and an argument
(``set_w``, ``0.05``). Each conversion lives here, once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from runbot_hw.controller.stages.body_controller import W_RANGE
from runbot_hw.controller.stages.internal_model import IMLearning


class CommandRefused(ValueError):
    """A command the loop will not apply (unknown, bad argument); nothing changed."""


class CommandNotNow(RuntimeError):
    """A command that is valid but not in the loop's present state (start while latched)."""


class LoopBusy(RuntimeError):
    """The command queue is full: the loop is not keeping up with its clients."""


@dataclass(frozen=True)
class Command:
    words: str
    """As typed after ``runbot ctl``."""
    name: str
    """As the loop knows it."""
    help: str
    value: str | None = None
    """What the command takes: ``"number"`` (w), ``"rate"`` (a learning rate), ``"name"`` (a
    gait), ``"text"`` (the rest of the words: a note), or nothing."""

    @property
    def key(self) -> str | None:
        """The ``key`` of a ``set`` request."""
        return self.words.split()[1] if self.words.startswith("set ") else None


COMMANDS: tuple[Command, ...] = (
    Command("status", "status", "state, fault, tick, w, gait, timing, board and log"),
    Command("set w", "set_w", "change the UBC weight w of eq. (2) (a number in [-1, 1])",
            "number"),
    Command("set gait", "set_gait", "switch to another profile of the gaits file", "name"),
    Command("set im_rate", "set_im_rate", "the IM's online learning rate (only while it "
            "learns: run --learn-im)", "rate"),
    Command("start", "start", "drive again after `stop` (not while latched: reset first)"),
    Command("stop", "stop", "stop driving: safe-off, the loop keeps its rate"),
    Command("estop", "estop", "latch a fault at once: safe-off until reset"),
    Command("reset", "reset", "clear a latched fault; the controller starts from rest"),
    Command("heartbeat", "heartbeat", "nothing but proof of life (see run --heartbeat)"),
    Command("note", "note", "write a note into the log at this tick (an event Foxglove's log "
            "panel shows)", "text"),
)
NOTE_MAX_CHARS = 2000
"""The longest note: a few sentences; a log is not a notebook."""
BY_WORDS = {c.words: c for c in COMMANDS}
BY_NAME = {c.name: c for c in COMMANDS}
REQUESTS = {"set"} | {c.words for c in COMMANDS if c.key is None}
"""The ``cmd`` values of a JSON request."""


def check_w(value: Any) -> float:
    """w as a float, or :class:`CommandRefused` naming what is wrong with it."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandRefused(f"w must be a number, got {value!r}")
    try:
        w = float(value)
    except OverflowError:
        raise CommandRefused(f"w is too large: {value!r}") from None
    lo, hi = W_RANGE
    if not (math.isfinite(w) and lo <= w <= hi):
        raise CommandRefused(f"w must be a finite number in [{lo:g}, {hi:g}], got {value!r}")
    return w


def check_rate(value: Any) -> float:
    """The IM's learning rate as a float, or :class:`CommandRefused`."""
    lo, hi = IMLearning.RATE_RANGE
    refused = CommandRefused(f"the IM's learning rate must be a number in [{lo:g}, {hi:g}], "
                             f"got {str(value)[:40]!r}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise refused
    try:
        rate = float(value)
    except OverflowError:  # an integer too large for a float
        raise refused from None
    if not (math.isfinite(rate) and lo <= rate <= hi):
        raise refused
    return rate


def check_argument(command: Command, value: Any) -> Any:
    """The argument the loop gets, checked; :class:`CommandRefused` when it is not one."""
    if command.value == "number":
        return check_w(value)
    if command.value == "rate":
        return check_rate(value)
    if command.value == "name":
        if not isinstance(value, str) or not value:
            raise CommandRefused(f"{command.words} needs a profile name, got {value!r}")
        return value
    if command.value == "text":
        return check_note(value)
    return None


def check_note(value: Any) -> str:
    """A note's text: a non-empty string of printable characters (line breaks allowed)."""
    if not isinstance(value, str) or not value.strip():
        raise CommandRefused(f"a note needs some text, got {value!r}")
    if len(value) > NOTE_MAX_CHARS:
        raise CommandRefused(f"a note is at most {NOTE_MAX_CHARS} characters, got {len(value)}")
    if any(not (c.isprintable() or c in "\n\t") for c in value):
        raise CommandRefused("a note may not hold control characters")
    return value


def from_words(words: list[str]) -> dict[str, Any]:
    """``runbot ctl`` words to a JSON request; :class:`CommandRefused` with the usage."""
    for command in COMMANDS:
        head = command.words.split()
        if words[:len(head)] != head:
            continue
        rest = words[len(head):]
        if command.value == "text":
            if not rest:
                raise CommandRefused(f"usage: runbot ctl {command.words} TEXT")
            return {"cmd": command.words, "text": " ".join(rest)}
        if command.value is None:
            if rest:
                break
            return {"cmd": command.words}
        if len(rest) != 1:
            raise CommandRefused(f"usage: runbot ctl {command.words} "
                                 f"{'NAME' if command.value == 'name' else 'VALUE'}")
        value: Any = rest[0]
        if command.value in ("number", "rate"):
            try:
                value = float(value)
            except ValueError:
                raise CommandRefused(f"{command.words}: {value!r} is not a number") from None
        return {"cmd": "set", "key": command.key, "value": value}
    raise CommandRefused(f"unknown control command {' '.join(words)!r}; commands: "
                         + ", ".join(c.words for c in COMMANDS))


def from_request(request: Any) -> tuple[str, Any]:
    """A decoded JSON request to (loop name, checked argument); :class:`CommandRefused`."""
    if not isinstance(request, dict) or not isinstance(request.get("cmd"), str):
        raise CommandRefused('expected an object like {"cmd": "status"}')
    cmd = request["cmd"]
    if cmd not in REQUESTS:
        raise CommandRefused(f"unknown command {cmd!r}; commands: {', '.join(sorted(REQUESTS))}")
    if cmd != "set":
        plain = BY_WORDS[cmd]
        if plain.value == "text":
            return plain.name, check_argument(plain, request.get("text"))
        return plain.name, None
    key = request.get("key")
    command = BY_WORDS.get(f"set {key}") if isinstance(key, str) else None
    if command is None:
        keys = ", ".join(c.key for c in COMMANDS if c.key)
        raise CommandRefused(f"set: unknown key {key!r}; keys: {keys}")
    try:
        return command.name, check_argument(command, request.get("value"))
    except CommandRefused as exc:
        raise CommandRefused(f"{command.words}: {exc}") from None
