"""The Board base class and ``open_board(url)``, which picks a board class by URL scheme.

Board classes are imported only when their scheme is used, so a missing optional dependency
(MuJoCo, pyusb) breaks only the board that needs it. Third-party boards register under the
entry-point group ``firmware_io.boards`` as ``scheme = "module:Class"``.
"""

from __future__ import annotations

import contextlib
import importlib
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points
from types import TracebackType
from typing import Any, ClassVar, Protocol, Self
from urllib.parse import parse_qsl, urlencode, urlsplit

from firmware_io.errors import BoardCommandError, BoardConfigError, BoardStateError
from firmware_io.samples import PULSE_RANGE_US, RawCommand, RawSample, command_problem, zero_command

ENTRY_POINT_GROUP = "firmware_io.boards"

BUILTIN_BOARDS: dict[str, str] = {
    "mock": "firmware_io.mock:MockBoard",
    "sim": "firmware_io.sim.board:SimBoard",
    "usbdux": "firmware_io.usbdux.driver:UsbDuxBoard",
    "serial": "firmware_io.serial_bridge.driver:SerialBridgeBoard",
}

DEFAULT_UBC_ZERO_PULSE_US = 1500.0


class Jig(Protocol):
    """The calibration jig, where a board can move it (the simulator's): it holds the trunk
    level with the feet free, lowers the robot onto its feet, and tilts the trunk."""

    def stand(self) -> None:
        """Lower the robot until it stands on both feet."""

    def lift(self) -> None:
        """Lift it back, feet free."""

    def tilt(self, pitch_deg: float) -> None:
        """Pitch the trunk (positive: front down); 0 is level."""


class Board(ABC):
    """A DA/AD board as the controller sees it: volts in, volts and pulse widths out.

    Subclasses implement :meth:`_open`, :meth:`_close`, :meth:`_read` and :meth:`_write`; the
    base class keeps the open/closed state, makes :meth:`close` idempotent and provides
    :meth:`safe_off` and the context manager. When :meth:`_open` fails, the base class calls
    :meth:`_close` before the error goes on, so ``_close`` must release whatever part of the
    device a failed ``_open`` took (as pyserial's posix ``open`` does). :meth:`write` refuses
    a command with a non-finite or absurd value before any driver sees it.

    ``clocked`` is True for boards that keep their own time (a simulator stepping in lockstep,
    a board streaming on its own clock): the loop then does not sleep between ticks.
    ``simulated_time`` is True for boards whose time advances only with the loop's calls (a
    lockstep simulator): when the loop stops, their world stops with it, so a pause of the
    process is no stall.
    """

    scheme: ClassVar[str] = ""
    clocked: bool = False
    simulated_time: bool = False

    def __init__(
        self,
        *,
        rate_hz: float = 250.0,
        ubc_zero_pulse_us: float = DEFAULT_UBC_ZERO_PULSE_US,
    ) -> None:
        if not (isinstance(rate_hz, int | float) and 0 < rate_hz <= 100_000):
            raise BoardConfigError(f"rate_hz must be a number in (0, 100000] Hz, got {rate_hz!r}")
        lo, hi = PULSE_RANGE_US
        if not (isinstance(ubc_zero_pulse_us, int | float) and lo <= ubc_zero_pulse_us <= hi):
            raise BoardConfigError(
                f"ubc_zero_pulse_us must be in {lo:g}–{hi:g} µs, got {ubc_zero_pulse_us!r}")
        self.rate_hz = float(rate_hz)
        self.ubc_zero_pulse_us = float(ubc_zero_pulse_us)
        self._is_open = False

    @classmethod
    def from_url(
        cls, location: str, options: Mapping[str, str], overrides: Mapping[str, Any]
    ) -> Board:
        """Build the board from the URL's location and query options plus keyword overrides.

        The default accepts no location and no options; boards with options override it.
        """
        if location or options:
            raise BoardConfigError(
                f"{cls.scheme}:// takes no location or options, got {location!r} {dict(options)}"
            )
        return cls(**overrides)

    @property
    def is_open(self) -> bool:
        return self._is_open

    def open(self) -> Self:
        """Connect to the device. Opening an open board does nothing."""
        if not self._is_open:
            try:
                self._open()
            except BaseException:
                with contextlib.suppress(Exception):  # the open error is the one to report
                    self._close()
                raise
            self._is_open = True
        return self

    def close(self) -> None:
        """Disconnect. Safe to call more than once and after a failed open."""
        if self._is_open:
            self._is_open = False
            self._close()

    def read(self) -> RawSample:
        """The newest input scan."""
        self._require_open("read")
        return self._read()

    def write(self, command: RawCommand) -> None:
        """Set the outputs; :class:`BoardCommandError` (nothing written) for a command with a
        non-finite or out-of-range value."""
        self._require_open("write")
        problem = command_problem(command)
        if problem is not None:
            raise BoardCommandError(f"{type(self).__name__}: refused to write: {problem}")
        self._write(command)

    def safe_off(self) -> None:
        """All motor outputs to 0 V and the UBC to its zero position."""
        self.write(zero_command(self.ubc_zero_pulse_us))

    @property
    def calibration_kind(self) -> str:
        """Which kind of robot electronics the board's volts come from (matched against the
        calibration's ``board``): its scheme, unless it relays another board's signals."""
        return self.scheme

    def jig_control(self) -> Jig | None:
        """The calibration jig this board can move, or None: a person moves the real one."""
        return None

    def truth(self) -> dict[str, Any] | None:
        """Ground truth a simulator knows about itself, for the log only; None on hardware."""
        return None

    def describe(self) -> dict[str, Any]:
        """What this board is, for logs and ``runbot ctl status``."""
        return {"scheme": self.scheme, "class": type(self).__name__, "clocked": self.clocked}

    def _require_open(self, what: str) -> None:
        if not self._is_open:
            raise BoardStateError(f"{type(self).__name__}.{what}() called on a closed board")

    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    @abstractmethod
    def _read(self) -> RawSample: ...

    @abstractmethod
    def _write(self, command: RawCommand) -> None: ...

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


_registry: dict[str, str | type[Board]] = {}
_entry_points_loaded = False


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        _registry.setdefault(ep.name, ep.value)


def register_board(scheme: str, target: str | type[Board]) -> None:
    """Register a board class (or ``"module:Class"``) under a URL scheme."""
    _registry[scheme] = target


def known_schemes() -> list[str]:
    """Every scheme open_board understands, built-in and from entry points."""
    _load_entry_points()
    return sorted({*BUILTIN_BOARDS, *_registry})


def board_class(scheme: str) -> type[Board]:
    """The board class for a scheme, importing its module on first use."""
    _load_entry_points()
    target = _registry.get(scheme) or BUILTIN_BOARDS.get(scheme)
    if target is None:
        raise BoardConfigError(
            f"unknown board scheme {scheme!r}; known schemes: {', '.join(known_schemes())}"
        )
    if isinstance(target, str):
        module_name, _, class_name = target.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise BoardConfigError(
                f"board scheme {scheme!r} needs {module_name}, which cannot be imported: {exc}"
            ) from exc
        target = getattr(module, class_name)
        assert isinstance(target, type)
    if not issubclass(target, Board):
        raise BoardConfigError(f"board scheme {scheme!r} maps to {target!r}, not a Board")
    return target


def parse_url(url: str) -> tuple[str, str, dict[str, str]]:
    """Split a board URL into (scheme, location, query options); a repeated option is an
    error (which one should win is a guess)."""
    try:
        parts = urlsplit(url)
    except ValueError as exc:  # an unclosed [ of an IPv6 host, a bad port
        raise BoardConfigError(f"board URL {url!r}: {exc}") from None
    if not parts.scheme:
        raise BoardConfigError(
            f"board URL {url!r} has no scheme; expected e.g. mock:// or sim://?track=1; "
            f"known schemes: {', '.join(known_schemes())}"
        )
    location = parts.netloc + parts.path
    options: dict[str, str] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        if key in options:
            raise BoardConfigError(f"board URL {url!r} gives option {key!r} more than once")
        options[key] = value
    return parts.scheme, location, options


def open_board(url: str, **overrides: Any) -> Board:
    """Create (not yet open) the board that ``url`` names.

    URL query options and keyword ``overrides`` become constructor arguments; overrides win.
    Each board class converts and checks its options in ``from_url``.
    """
    scheme, location, options = parse_url(url)
    cls = board_class(scheme)
    return cls.from_url(location, options, overrides)


def option(
    options: Mapping[str, str], key: str, convert: Callable[[str], Any], default: Any,
    lo: float | None = None, hi: float | None = None,
) -> Any:
    """Read one URL option, naming the key and the value when it does not convert, is not
    finite or lies outside ``[lo, hi]``."""
    if key not in options:
        return default
    raw = options[key]
    try:
        value = convert(raw)
    except (TypeError, ValueError, OverflowError) as exc:
        raise BoardConfigError(f"board URL option {key}={raw!r} is invalid: {exc}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise BoardConfigError(f"board URL option {key}={raw!r} is invalid: not a finite number")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        bounds = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
        raise BoardConfigError(f"board URL option {key}={raw!r} is invalid: expected a value "
                               f"in {bounds}")
    return value


def check_options(
    scheme: str, location: str, options: Mapping[str, str], allowed: set[str]
) -> None:
    """Refuse a URL location or query options the board does not understand, listing them."""
    unknown = set(options) - allowed
    if location or unknown:
        raise BoardConfigError(
            f"{scheme}:// does not understand {location or ''}{sorted(unknown) or ''}; "
            f"options: {', '.join(sorted(allowed))}"
        )


def flag(text: str) -> bool:
    """A URL option's boolean: 1/0, true/false, yes/no, on/off."""
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected 1/0, true/false, yes/no or on/off")


def open_source(scheme: str, options: Mapping[str, str], exclude: set[str],
                rate_hz: float) -> Board:
    """The board an emulator relays: ``scheme`` with the URL options the emulator does not
    use itself (``serial://emulate?source=sim&track=1`` → ``sim://?track=1``)."""
    query = urlencode({k: v for k, v in options.items() if k not in exclude})
    return open_board(f"{scheme}://" + (f"?{query}" if query else ""), rate_hz=rate_hz)
