"""The daemon's signals: which end a run, which stops the robot, and how a storm of them is
survived.

Every signal whose default action ends the process and that a process can catch
(:data:`STOP_SIGNALS`: SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR2, SIGALRM, SIGVTALRM, SIGPROF,
SIGXCPU, SIGPWR, SIGIO) ends the run: the loop stops at its next tick, the control thread puts
the board in safe-off as its last act and the log is finished. SIGUSR1 (:data:`ESTOP_SIGNAL`)
is an e-stop: the loop latches a fault and puts the board in safe-off, as ``runbot ctl
estop`` does, and the run goes on (latched) until reset or stopped.

:class:`RunSignals` catches them for the whole of ``runbot run``, from before the board is
opened until the command has finished its output: a second (or hundredth) stop signal while
the run shuts down is counted and ignored, so it can never kill the process before safe-off
is written and the log is finished (and, the run over, they stay ignored until the process
has exited). A stop signal that comes before the loop exists stops it
at its first tick; an e-stop before then latches it at its first tick.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in (
        "SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR2", "SIGALRM", "SIGVTALRM",
        "SIGPROF", "SIGXCPU", "SIGPWR", "SIGIO")
    if hasattr(signal, name))
"""The signals that end a process by default and can be caught: each ends a run cleanly.
(SIGXFSZ is left ignored, as Python sets it: a write past the file size limit then fails
with EFBIG, which the log writer treats like a full disk.)"""
ESTOP_SIGNAL = signal.SIGUSR1
"""An e-stop from outside the control socket (``kill -USR1 PID``, ``systemctl kill
--signal=SIGUSR1 runbot``), which no number of socket clients can keep out."""


class RunSignals:
    """The stop signals and SIGUSR1, caught from :meth:`install` until :meth:`restore`.

    The handlers only record the signal and call what :meth:`attach` gave (which must not
    block: the daemon hands the call to its event loop). Nothing raises out of them.
    """

    def __init__(self, final: bool = False) -> None:
        self.final = final
        """The process ends after this run (``runbot run``): see :meth:`restore`."""
        self.stops: list[int] = []
        """Every stop signal received, in order."""
        self.estops = 0
        self._previous: dict[int, Any] = {}
        self._on_stop: Callable[[int], None] | None = None
        self._on_estop: Callable[[], None] | None = None
        self._estop_pending = False
        self._stop_passed = False
        """A stop has been handed to the loop (:meth:`attach`'s ``on_stop`` has returned)."""

    @property
    def installed(self) -> bool:
        return bool(self._previous)

    def install(self) -> RunSignals:
        """Catch the signals (only on the main thread; elsewhere this does nothing)."""
        if threading.current_thread() is threading.main_thread() and not self._previous:
            for sig in (*STOP_SIGNALS, ESTOP_SIGNAL):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def restore(self) -> None:
        """The handlers from before :meth:`install`; but when ``final`` and a stop signal has
        come, the stop signals stay ignored: the process is on its way out, and one more must
        not turn a clean exit into death by signal."""
        previous, self._previous = self._previous, {}
        keep_out = self.final and bool(self.stops)
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_IGN if keep_out and sig != ESTOP_SIGNAL else handler)

    def attach(self, on_stop: Callable[[int], None], on_estop: Callable[[], None]) -> None:
        """Route the signals to a running loop; those that came before are passed on now."""
        self._on_stop, self._on_estop = on_stop, on_estop
        self._pass_stop()
        if self._estop_pending:
            self._estop_pending = False
            on_estop()

    def detach(self) -> None:
        """The run is over: further signals are only counted."""
        self._on_stop = self._on_estop = None

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        with contextlib.suppress(Exception):  # a handler must never raise into the daemon
            self.deliver(signum)

    def deliver(self, signum: int) -> None:
        """What a caught ``signum`` does; also for a daemon run off the main thread, which
        catches no signals itself."""
        if signum == ESTOP_SIGNAL:
            self.estops += 1
            if self._on_estop is not None:
                self._on_estop()
            else:
                self._estop_pending = True
            return
        self.stops.append(signum)
        self._pass_stop()

    def _pass_stop(self) -> None:
        """Tell the attached loop of the first stop signal. Handlers nest: a signal can
        interrupt this between any two lines, so the stop is passed on until one call has
        returned (twice is harmless, never is not)."""
        if self._on_stop is not None and self.stops and not self._stop_passed:
            self._on_stop(self.stops[0])
            self._stop_passed = True

    def __enter__(self) -> RunSignals:
        return self.install()

    def __exit__(self, *_exc: object) -> None:
        self.restore()
