"""The fixed-rate control loop: read → pipeline → write → record, one tick per period.

Pacing is injected. :class:`RealTimePacer` sleeps to absolute deadlines (``next += period``,
never re-based on "now"), ends each wait with a short spin, and skips overrun ticks instead
of catching up. :class:`LockstepPacer` does not wait at all, for boards that keep their own
time (the simulator steps one period per tick). A loop that does not drive (latched by a
fault, or stopped) on such a board reads nothing, so nothing would pace it: it waits on an
idle :class:`RealTimePacer` at the board's rate instead of spinning.

Any fault (board error, non-finite, stale or stuck sample, sensor out of range, an output
that is not finite or beyond its limits, overrun streak, stall, fall, a log that can no
longer be written, any exception on the tick) puts the board in safe-off at once; see
:class:`ControlLoop` for what follows.
"""

from __future__ import annotations

import gc
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path
from typing import Any, NamedTuple, Protocol

from firmware_io.board import Board
from firmware_io.errors import BoardError
from firmware_io.samples import command_problem
from runbot_hw.controller.pipeline import Pipeline, PipelineState, TickRecord
from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.daemon.command_table import (
    BY_NAME,
    CommandNotNow,
    CommandRefused,
    LoopBusy,
    check_argument,
)
from runbot_hw.daemon.safety import SafetyMonitor, sample_fault
from runbot_hw.recording.writer import LogSink

IM_LOG_TICKS = 250
"""How often the weights of an IM that learns online go to the log (/runbot/im)."""
SPIN_NS = 150_000
"""The last part of each wait is a busy-spin: sleep wakes up to ~100 µs late (timer slack
and the CPU's wake-up)."""
SPIN_FIFO_NS = 50_000
"""The spin of a SCHED_FIFO thread, which the kernel wakes with no timer slack: here its
sleep's p99 lateness was ≈ 40 µs, and a 50 µs spin kept the wait's p99 at 3 µs. It is kept
short because the spin holds the interpreter lock: another thread that wants the lock during
the spin waits out the switch interval (0.1 ms) and then forces a switch, which lands in the
tick that follows. With a 150 µs spin that put the USB-DUX driver's write() p99 at 60-145 µs
at 250 Hz (its bus threads); with 50 µs at 14-24 µs (docs/benchmarks.md)."""


class Pacer(Protocol):
    paced: bool
    """Whether :meth:`wait` waits for the tick's time (False: the board sets the pace)."""

    def start(self) -> None: ...

    def wait(self) -> tuple[int, int]:
        """Block until the next tick is due; return (lateness ns, ticks skipped)."""
        ...


class LockstepPacer:
    """No waiting: the board's read blocks or the board's time is simulated."""

    paced = False

    def start(self) -> None:
        pass

    def wait(self) -> tuple[int, int]:
        return 0, 0


class RealTimePacer:
    """Absolute deadlines on the monotonic clock, overruns skipped with ceil().

    ``spin_ns`` None: :data:`SPIN_FIFO_NS` when the thread that starts the pacer runs
    SCHED_FIFO, else :data:`SPIN_NS`."""

    paced = True

    def __init__(self, rate_hz: float, spin_ns: int | None = None) -> None:
        self.period_ns = round(1e9 / rate_hz)
        self._spin_ns = spin_ns
        self.spin_ns = SPIN_NS if spin_ns is None else spin_ns
        self._next = 0

    def start(self) -> None:
        """Call on the thread that will wait, after its real-time measures."""
        if self._spin_ns is None:
            self.spin_ns = SPIN_FIFO_NS if os.sched_getscheduler(0) == os.SCHED_FIFO \
                else SPIN_NS
        self._next = time.monotonic_ns()

    def wait(self) -> tuple[int, int]:
        deadline = self._next
        now = time.monotonic_ns()
        if deadline - now > self.spin_ns:
            time.sleep((deadline - now - self.spin_ns) / 1e9)
        while (now := time.monotonic_ns()) < deadline:
            pass
        lateness = now - deadline
        skipped = lateness // self.period_ns
        self._next = deadline + (skipped + 1) * self.period_ns
        return lateness - skipped * self.period_ns, skipped


@dataclass
class LoopResult:
    ticks: int
    missed: int
    fault: str | None = None
    """Why the loop stopped on its own, None when asked to stop or the tick budget ran out."""


class TimingStats:
    """Rolling lateness and compute times of the last ``size`` ticks, for status reports.

    The control thread writes into a ring buffer; readers copy it (a report may mix two
    neighbouring ticks, which does not matter for percentiles)."""

    def __init__(self, size: int = 2500) -> None:
        self.lateness_us = [0.0] * size
        self.compute_us = [0.0] * size
        self.count = 0

    def add(self, lateness_us: float, compute_us: float) -> None:
        i = self.count % len(self.lateness_us)
        self.lateness_us[i] = lateness_us
        self.compute_us[i] = compute_us
        self.count += 1

    def summary(self) -> dict[str, float]:
        n = min(self.count, len(self.lateness_us))
        out: dict[str, float] = {}
        for name, values in (("lateness", self.lateness_us), ("compute", self.compute_us)):
            data = sorted(values[:n])
            if data:
                out[f"{name}_p50_us"] = round(data[n // 2], 1)
                out[f"{name}_p99_us"] = round(data[min(n - 1, int(0.99 * n))], 1)
                out[f"{name}_max_us"] = round(data[-1], 1)
        return out


Command = tuple[str, Any, "Future[Any]"]

COMMAND_QUEUE = 16
"""Commands waiting for the control thread at most; more are refused (``LoopBusy``)."""
COMMANDS_PER_TICK = 2
"""Commands applied per tick at most, so that no client can fill a tick with work."""
BOARD_DESCRIBE_S = 1.0
"""How often the control thread republishes the board's description for status reports."""
LOG_WATCH_S = 0.5
"""How often :class:`LogWatch` looks for the log's file."""


class LogWatch:
    """Checks on its own thread, every :data:`LOG_WATCH_S`, that the log's current file is
    still the one being written: a file (or folder) deleted during a run leaves the writer
    writing into an inode nobody can open again, which no write error ever reports. The
    control thread only reads :attr:`problem`."""

    def __init__(self, paths: list[Path], period_s: float = LOG_WATCH_S) -> None:
        self.paths = paths
        self.period_s = period_s
        self.problem: str | None = None
        self._inodes: dict[Path, int] = {}
        self._stop = threading.Event()
        self._look()  # the first file's inode, before the run can lose it
        self._thread = threading.Thread(target=self._run, name="log-watch", daemon=True)
        self._thread.start()

    def _look(self) -> None:
        if not self.paths or self.problem is not None:
            return
        path = self.paths[-1]
        try:
            inode = os.stat(path).st_ino
        except FileNotFoundError:
            self.problem = f"{path}: the log file is gone (deleted, or its folder)"
            return
        except OSError as exc:
            self.problem = f"{path}: the log file cannot be checked: {exc.strerror}"
            return
        if self._inodes.setdefault(path, inode) != inode:
            self.problem = f"{path}: the log file was replaced by another file"

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._look()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


class Mode(Enum):
    """What the loop does on a tick: drive (running), nothing (stopped by a command), or
    nothing until an explicit reset (latched by a fault)."""

    RUNNING = "running"
    STOPPED = "stopped"
    LATCHED = "latched"


class Snapshot(NamedTuple):
    """What the control thread publishes after every tick, for status reports from any
    thread: one tuple, swapped in by one reference assignment."""

    tick: int
    missed: int
    mode: Mode
    fault: str | None
    w: float
    gait: str
    n_ubc: float
    im_rate: float | None
    """The IM's online learning rate, None when it does not learn."""


class ControlLoop:
    """Runs the pipeline against a board until stopped, the tick budget ends, or a fault.

    With ``latch=False`` (trials, tests) a fault ends :meth:`run`. With ``latch=True`` (the
    daemon) a fault puts the board in safe-off and the loop keeps its tick rate in a latched
    state, doing nothing else, until a ``reset`` command; it never resumes by itself. A loop
    that does not drive waits on ``idle_pacer`` when ``pacer`` does not wait (default: a
    :class:`RealTimePacer` at the board's rate, without a spin).

    With a safety monitor, the loop also checks the time between two ticks (a stall, unless
    the board's time is simulated: then the world stopped with the loop) and the log (the
    recorder's ``problem``, and a :class:`LogWatch` for a deleted file).

    Any exception raised on a tick (not only board errors) is a fault: safe-off, an event
    naming it, then as above. Commands (:meth:`submit`) wait in a bounded queue and at most
    :data:`COMMANDS_PER_TICK` are applied per tick, on the control thread; each one that
    changes something is logged as an event at the tick it takes effect, so replay can apply
    it. :meth:`status` reads what the control thread published and never calls into it.
    """

    def __init__(
        self,
        board: Board,
        pipeline: Pipeline,
        recorder: LogSink | None,
        pacer: Pacer,
        *,
        stop: threading.Event | None = None,
        max_ticks: int | None = None,
        on_tick: Callable[[int, TickRecord], None] | None = None,
        latch: bool = False,
        safety: SafetyMonitor | None = None,
        gaits: Mapping[str, GaitProfile] | None = None,
        heartbeat_s: float | None = None,
        gc_every: int | None = None,
        idle_pacer: Pacer | None = None,
    ) -> None:
        self.board = board
        self.pipeline = pipeline
        self.recorder = recorder
        self.pacer = pacer
        self.stop = stop or threading.Event()
        self.max_ticks = max_ticks
        self.on_tick = on_tick
        self.latch = latch
        self.safety = safety
        self.gaits = dict(gaits or {})
        self.state: PipelineState = pipeline.initial_state()
        self.tick = 0
        self.missed = 0
        self.mode = Mode.RUNNING
        self.fault: str | None = None
        """Why the loop is latched (None unless ``mode`` is LATCHED)."""
        self._after_reset = Mode.RUNNING
        self.heartbeat_ns = time.monotonic_ns()
        self.heartbeat_s = heartbeat_s
        self.client_seen_ns = time.monotonic_ns()
        """Set by whoever hears from a client (any thread): the heartbeat's dead-man switch."""
        self.gc_every = gc_every
        self.idle_pacer = idle_pacer or RealTimePacer(board.rate_hz, spin_ns=0)
        self._idling = False
        self._last_wake_ns = time.monotonic_ns()
        self._log_watch: LogWatch | None = None
        self.timing = TimingStats()
        self._commands: queue.Queue[Command] = queue.Queue(maxsize=COMMAND_QUEUE)
        self.live: Any = None
        """A live view (runbot_hw.live.view) whose status ``status`` reports, if any."""
        self._publish()
        self.board_description: dict[str, Any] = board.describe()
        self._described_ns = time.monotonic_ns()
        self._overrun_reported_ns = -(1 << 62)

    # -- commands and status (any thread) -------------------------------------------------

    def submit(self, name: str, arg: Any = None) -> Future[Any]:
        """Queue a command for the control thread; the future gets its reply (``LoopBusy``
        at once when the queue is full)."""
        self.client_seen_ns = time.monotonic_ns()
        future: Future[Any] = Future()
        try:
            self._commands.put_nowait((name, arg, future))
        except queue.Full:
            future.set_exception(LoopBusy(
                f"the control loop has {COMMAND_QUEUE} commands waiting; try again"))
        return future

    def _publish(self) -> None:
        learning = self.pipeline.im_learning
        self.snapshot = Snapshot(self.tick, self.missed, self.mode, self.fault,
                                 self.pipeline.w, self.pipeline.gait.name,
                                 self.state.body.n_ubc, learning.rate if learning else None)

    def status(self) -> dict[str, Any]:
        """State, fault, tick, settings, timing, board and log, from what the control thread
        published; safe from any thread, its cost independent of the run's length."""
        snap = self.snapshot
        status = {
            "state": snap.mode.value, "fault": snap.fault, "tick": snap.tick, "missed": snap.missed,
            "w": snap.w, "gait": snap.gait, "n_ubc": snap.n_ubc, "im_rate": snap.im_rate,
            "timing": self.timing.summary(), "board": self.board_description,
        }
        if self.recorder:
            r = self.recorder
            status["log"] = {"file": str(r.paths[-1]), "written": r.written,
                             "dropped": r.dropped, "problem": r.problem}
        if self.live is not None:
            status["live"] = self.live.status()
        return status

    def _apply(self, name: str, arg: Any) -> Any:
        """Apply one command of the table in runbot_hw.daemon.command_table (its argument checked
        there), through the ``_cmd_<name>`` method of the same name."""
        command = BY_NAME.get(name)
        if command is None:
            raise CommandRefused(f"unknown command {name!r}")
        return getattr(self, f"_cmd_{name}")(check_argument(command, arg))

    def _cmd_heartbeat(self, _arg: None) -> dict[str, Any]:
        return {"tick": self.tick}

    def _cmd_note(self, text: str) -> dict[str, Any]:
        self._event("note", text, data={"note": text})
        return {"tick": self.tick}

    def _cmd_status(self, _arg: None) -> dict[str, Any]:
        return self.status()

    def _cmd_set_w(self, w: float) -> dict[str, Any]:
        self.pipeline = self.pipeline.with_w(w)
        self.state = self.state._replace(w=None)  # --learn-w goes on from the w just set
        self._event("set_w", f"w = {w!r}", data={"w": w})
        return {"w": w}

    def _cmd_set_im_rate(self, rate: float) -> dict[str, Any]:
        learning = self.pipeline.im_learning
        if learning is None:
            raise CommandNotNow("the IM is not learning in this run (run --learn-im)")
        self.pipeline = replace(self.pipeline, im_learning=replace(learning, rate=rate))
        self._event("set_im_rate", f"IM learning rate = {rate!r}", data={"im_rate": rate})
        return {"im_rate": rate}

    def _cmd_set_gait(self, name: str) -> dict[str, Any]:
        if name not in self.gaits:
            raise CommandRefused(
                f"unknown gait {name!r}; gaits: {', '.join(map(str, self.gaits))}")
        gait = self.gaits[name]
        self.pipeline = replace(self.pipeline, gait=gait)
        self._event("set_gait", f"gait {name}", data={"gait": gait.as_dict()})
        return {"gait": name}

    def _cmd_estop(self, _arg: None) -> dict[str, Any]:
        self._latch("estop requested")
        return {"state": self.mode.value}

    def _cmd_stop(self, _arg: None) -> dict[str, Any]:
        if self.mode is Mode.LATCHED:
            self._after_reset = Mode.STOPPED  # stays latched; stopped once reset
        else:
            self.mode = Mode.STOPPED
        self._event("stop_requested", "stop requested")
        self.safe_off("stop requested")
        return {"state": self.mode.value}

    def _cmd_start(self, _arg: None) -> dict[str, Any]:
        if self.mode is Mode.LATCHED:
            raise CommandNotNow(f"latched by a fault ({self.fault}); reset first")
        self.mode = Mode.RUNNING
        self._event("start_requested", "start requested")
        return {"state": self.mode.value}

    def _cmd_reset(self, _arg: None) -> dict[str, Any]:
        return self._reset()

    def _drain_commands(self) -> None:
        commands = self._commands
        for _ in range(COMMANDS_PER_TICK):
            try:
                name, arg, future = commands.get_nowait()
            except queue.Empty:
                return
            if not future.set_running_or_notify_cancel():
                continue  # the client gave up waiting
            try:
                result = self._apply(name, arg)
            except Exception as exc:  # the reply carries it; the loop carries on
                future.set_exception(exc)
            else:
                self._publish()  # a status asked after the reply shows the change
                future.set_result(result)

    # -- faults ---------------------------------------------------------------------------

    def _event(self, kind: str, message: str, level: str = "info",
               data: dict[str, Any] | None = None) -> None:
        if self.recorder:
            self.recorder.event(kind, message, self.tick, level, data)

    def safe_off(self, why: str, level: str = "warning") -> None:
        """Motors off, UBC to zero, and an event saying why (or why it failed). Only on the
        control thread, or once it has stopped: board drivers are not thread-safe."""
        try:
            self.board.safe_off()
            self._event("safe_off", why, level)
        except Exception as exc:  # a driver bug must not hide that safe-off failed
            self._event("safe_off_failed", f"{why}: {type(exc).__name__}: {exc}", "error")

    def _latch(self, cause: str, data: dict[str, Any] | None = None) -> None:
        if self.mode is not Mode.LATCHED:
            self._after_reset, self.mode, self.fault = self.mode, Mode.LATCHED, cause
            self._event("fault", cause, "error", data)
            self.safe_off(f"after fault: {cause}")

    def _reset(self) -> dict[str, Any]:
        cleared, self.fault = self.fault, None
        if self.mode is Mode.LATCHED:
            self.mode = self._after_reset
        self.state = self.pipeline.initial_state()
        if self.safety:
            self.safety.reset()
        self._event("reset", f"cleared: {cleared}" if cleared else "nothing latched")
        return {"state": self.mode.value, "cleared": cleared}

    # -- the loop ---------------------------------------------------------------------------

    def run(self) -> LoopResult:
        board, recorder, safety = self.board, self.recorder, self.safety
        clock = time.perf_counter_ns
        record_us = 0.0  # the previous tick's recording time: a tick cannot log its own
        self.pacer.start()
        self._idling = False
        self._last_wake_ns = time.monotonic_ns()
        # the dead-man counts from the first tick: a slow start (mlockall of a large process
        # takes seconds) is no silence of the client's
        self.client_seen_ns = max(self.client_seen_ns, self._last_wake_ns)
        if safety is not None and recorder is not None:
            self._log_watch = LogWatch(recorder.paths)
        try:
            while not self.stop.is_set() and (self.max_ticks is None or
                                              self.tick < self.max_ticks):
                lateness, skipped, gap = self._wait()
                cause = self._between_ticks(skipped, gap)
                if cause is None and self.mode is not Mode.RUNNING:
                    self.tick += 1
                    self._publish()
                    continue
                if cause is None:
                    try:
                        out = self._tick(board, recorder, safety, clock, lateness, skipped,
                                         record_us)
                    except Exception as exc:  # a bug or a driver's surprise: a fault
                        out = f"internal error on tick {self.tick}: {type(exc).__name__}: {exc}"
                    cause, record_us = (out, record_us) if isinstance(out, str) else (None, out)
                if cause is not None:
                    self._latch(cause)
                    if not self.latch:
                        self._publish()
                        return LoopResult(self.tick, self.missed, cause)
                self.tick += 1
                self._publish()
        finally:
            if self._log_watch is not None:
                self._log_watch.close()
                self._log_watch = None
        return LoopResult(self.tick, self.missed, self.fault)

    def _wait(self) -> tuple[int, int, int]:
        """Wait for the tick: (lateness ns, ticks skipped, ns since the previous tick began).
        A loop that does not drive on a board that sets the pace waits on the idle pacer."""
        idle = self.mode is not Mode.RUNNING and not self.pacer.paced
        if idle and not self._idling:
            self.idle_pacer.start()
        self._idling = idle
        lateness, skipped = (self.idle_pacer if idle else self.pacer).wait()
        self.heartbeat_ns = now_ns = time.monotonic_ns()
        gap, self._last_wake_ns = now_ns - self._last_wake_ns, now_ns
        return lateness, skipped, gap

    def _between_ticks(self, skipped: int, gap: int) -> str | None:
        """Commands, the board's description, overrun reports and the stall check; the
        stall's fault, latched here with its length, or None."""
        if not self._commands.empty():
            self._drain_commands()
        now_ns = self.heartbeat_ns
        if now_ns - self._described_ns > BOARD_DESCRIBE_S * 1e9:
            self._described_ns = now_ns
            self._describe()
        if skipped:
            self.missed += skipped
            if now_ns - self._overrun_reported_ns >= 1e9:
                self._overrun_reported_ns = now_ns
                self._event("overrun", f"{skipped} tick(s) skipped, {self.missed} in all",
                            "warning")
        safety = self.safety
        if safety is None or self.board.simulated_time:
            return None
        cause = safety.check_stall(gap, board_paced=self.mode is Mode.RUNNING and
                                   not self.pacer.paced)
        if cause is None:
            return None
        data = {"stall_s": round((gap - safety.period_ns) / 1e9, 6),
                "budget_ticks": safety.limits.stall_ticks}
        if self.mode is not Mode.RUNNING:  # nothing is driven: only say it
            self._event("stall", cause, "warning", data)
            return None
        self._latch(cause, data)
        return cause

    def _before_tick(self, safety: SafetyMonitor | None, recorder: LogSink | None,
                     skipped: int) -> str | None:
        """What stops a tick before the board is read: an overrun streak, a lost heartbeat,
        a log that can no longer be written (with a safety monitor)."""
        cause = safety.check_timing(skipped) if safety else None
        if cause is None and self.heartbeat_s is not None and \
                self.heartbeat_ns - self.client_seen_ns > self.heartbeat_s * 1e9:
            cause = f"lost heartbeat: no control request for {self.heartbeat_s:g} s"
        if cause is None and safety is not None and recorder is not None:
            watch = self._log_watch
            problem = recorder.problem or (watch.problem if watch is not None else None)
            if problem is not None:
                cause = f"the log cannot be written: {problem}"
        return cause

    def _describe(self) -> None:
        try:
            self.board_description = self.board.describe()
        except Exception as exc:  # a status detail; never a reason to stop
            self.board_description = {"error": f"{type(exc).__name__}: {exc}"}

    def _tick(self, board: Board, recorder: LogSink | None, safety: SafetyMonitor | None,
              clock: Callable[[], int], lateness: int, skipped: int,
              record_us: float) -> str | float:
        """One running tick: the fault that stops it, or the time it took to record (µs)."""
        cause = self._before_tick(safety, recorder, skipped)
        if cause is not None:
            return cause
        t0 = clock()
        try:
            raw = board.read()
        except BoardError as exc:
            return f"board read failed: {exc}"
        t1 = clock()
        cause = safety.check_sample(raw) if safety else sample_fault(raw)
        if cause is not None:
            return cause
        record, new_state = self.pipeline.step(raw, self.state)
        cause = safety.check_frame(record.frame) if safety else None
        if cause is None:
            cause = (safety.check_command(record.command) if safety
                     else command_fault(record.command))
        if cause is not None:
            return cause
        t2 = clock()
        try:
            board.write(record.command)
        except BoardError as exc:
            return f"board write failed: {exc}"
        w_before = self.state.w
        self.state = new_state
        t3 = clock()
        self.timing.add(lateness / 1e3, (t2 - t1) / 1e3)
        if recorder:
            recorder.tick(self.tick, record, {
                "lateness_us": lateness / 1e3, "read_us": (t1 - t0) / 1e3,
                "compute_us": (t2 - t1) / 1e3, "write_us": (t3 - t2) / 1e3,
                "record_us": record_us, "missed": skipped,
            })
            truth = board.truth()
            if truth is not None:
                recorder.truth(self.tick, raw.t_ns, truth)
            learned = new_state.im.weights
            if learned is not None and self.tick % IM_LOG_TICKS == 0:
                recorder.im(self.tick, raw.t_ns, learned.hidden, learned.output)
            if new_state.w != w_before and new_state.w is not None:  # --learn-w stepped
                recorder.event("w", f"w learned: {new_state.w:.6g}", self.tick, "info",
                               {"w": new_state.w})
            record_us = (clock() - t3) / 1e3
        if self.on_tick:
            self.on_tick(self.tick, record)
        if self.gc_every and self.tick % self.gc_every == 0:
            gc.collect(0)  # young objects only, right after a tick: in the slack time
        return record_us


def command_fault(command: Any) -> str | None:
    """A command no board may get (the check without a safety monitor)."""
    problem = command_problem(command)
    return None if problem is None else f"refused output: {problem}"
