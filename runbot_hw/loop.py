"""The fixed-rate control loop: read → pipeline → write → record, one tick per period.

Pacing is injected. :class:`RealTimePacer` sleeps to absolute deadlines (``next += period``,
never re-based on "now"), ends each wait with a short spin, and skips overrun ticks instead
of catching up. :class:`LockstepPacer` does not wait at all, for boards that keep their own
time (the simulator steps one period per tick).

Any fault (board error, non-finite sample) puts the board in safe-off at once and ends the
loop with the cause; the caller decides what comes next.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from firmware_io.board import Board
from firmware_io.errors import BoardError
from firmware_io.samples import RawSample
from runbot_hw.pipeline import Pipeline, PipelineState, TickRecord
from runbot_hw.recording.writer import Recorder

SPIN_NS = 150_000
"""The last part of each wait is a busy-spin: sleep wakes up to ~100 µs late."""


class Pacer(Protocol):
    def start(self) -> None: ...

    def wait(self) -> tuple[int, int]:
        """Block until the next tick is due; return (lateness ns, ticks skipped)."""
        ...


class LockstepPacer:
    """No waiting: the board's read blocks or the board's time is simulated."""

    def start(self) -> None:
        pass

    def wait(self) -> tuple[int, int]:
        return 0, 0


class RealTimePacer:
    """Absolute deadlines on the monotonic clock, overruns skipped with ceil()."""

    def __init__(self, rate_hz: float, spin_ns: int = SPIN_NS) -> None:
        self.period_ns = round(1e9 / rate_hz)
        self.spin_ns = spin_ns
        self._next = 0

    def start(self) -> None:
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


def sample_fault(raw: RawSample) -> str | None:
    """A non-finite input: a broken wire or a driver bug, never something to act on."""
    for name, value in raw.analog.items():
        if not math.isfinite(value):
            return f"analog channel {name!r} reads {value!r}"
    return None


class ControlLoop:
    """Runs the pipeline against a board until stopped, the tick budget ends, or a fault."""

    def __init__(
        self,
        board: Board,
        pipeline: Pipeline,
        recorder: Recorder | None,
        pacer: Pacer,
        *,
        stop: threading.Event | None = None,
        max_ticks: int | None = None,
        on_tick: Callable[[int, TickRecord], None] | None = None,
    ) -> None:
        self.board = board
        self.pipeline = pipeline
        self.recorder = recorder
        self.pacer = pacer
        self.stop = stop or threading.Event()
        self.max_ticks = max_ticks
        self.on_tick = on_tick
        self.state: PipelineState = pipeline.initial_state()
        self.tick = 0
        self.missed = 0

    def _fault(self, cause: str) -> LoopResult:
        if self.recorder:
            self.recorder.event("fault", cause, self.tick, "error")
        try:
            self.board.safe_off()
            if self.recorder:
                self.recorder.event("safe_off", f"after fault: {cause}", self.tick, "warning")
        except BoardError as exc:
            if self.recorder:
                self.recorder.event("safe_off_failed", str(exc), self.tick, "error")
        return LoopResult(self.tick, self.missed, cause)

    def run(self) -> LoopResult:
        board, pipeline, recorder = self.board, self.pipeline, self.recorder
        clock = time.perf_counter_ns
        last_overrun_report = -math.inf
        self.pacer.start()
        while not self.stop.is_set() and (self.max_ticks is None or self.tick < self.max_ticks):
            lateness, skipped = self.pacer.wait()
            if skipped:
                self.missed += skipped
                now = time.monotonic()
                if recorder and now - last_overrun_report >= 1.0:
                    last_overrun_report = now
                    recorder.event(
                        "overrun", f"{skipped} tick(s) skipped, {self.missed} in all",
                        self.tick, "warning",
                    )
            t0 = clock()
            try:
                raw = board.read()
            except BoardError as exc:
                return self._fault(f"board read failed: {exc}")
            t1 = clock()
            cause = sample_fault(raw)
            if cause:
                return self._fault(cause)
            record, self.state = pipeline.step(raw, self.state)
            t2 = clock()
            try:
                board.write(record.command)
            except BoardError as exc:
                return self._fault(f"board write failed: {exc}")
            t3 = clock()
            if recorder:
                recorder.tick(self.tick, record, {
                    "lateness_us": lateness / 1e3, "read_us": (t1 - t0) / 1e3,
                    "compute_us": (t2 - t1) / 1e3, "write_us": (t3 - t2) / 1e3,
                    "missed": skipped,
                })
                truth = board.truth()
                if truth is not None:
                    recorder.truth(self.tick, raw.t_ns, truth)
            if self.on_tick:
                self.on_tick(self.tick, record)
            self.tick += 1
        return LoopResult(self.tick, self.missed)
