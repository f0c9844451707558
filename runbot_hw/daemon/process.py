"""The daemon: asyncio supervises, a dedicated thread runs the control loop.

The stop signals (runbot_hw.daemon.signals) stop the loop at the next tick; the control
thread then puts the board in safe-off as its last act, and the log is finished, whatever
ended the run. SIGUSR1 is an e-stop. A fault latches the loop in safe-off until an explicit
reset over the control socket (runbot_hw.daemon.control_socket), which also serves status and
settings.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_io.board import Board, open_board
from runbot_hw.config.run_config import Config, load_gaits
from runbot_hw.controller.pipeline import Pipeline
from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.daemon.assembly import (
    build_pipeline,
    check_calibration_fits,
    log_clock,
    log_metadata,
    source_files,
)
from runbot_hw.daemon.command_table import LoopBusy
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer, LoopResult, RealTimePacer
from runbot_hw.daemon.control_socket import ControlServer, Notifier, submit, supervise
from runbot_hw.daemon.realtime import SWITCH_INTERVAL_S, enter_realtime, release_wakeup_latency
from runbot_hw.daemon.safety import SafetyLimits, SafetyMonitor
from runbot_hw.daemon.signals import STOP_SIGNALS, RunSignals
from runbot_hw.daemon.socket_access import Access, prepare_socket_path
from runbot_hw.errors import LogError
from runbot_hw.live.view import LiveView
from runbot_hw.recording.writer import Recorder, log_path

__all__ = ["STOP_SIGNALS", "RunResult", "run_daemon"]

log = logging.getLogger(__name__)


@dataclass
class RunResult:
    log: Path
    loop: LoopResult
    log_error: str | None = None
    """Why the log could not be finished (the run itself went on), None when it was."""
    im_learned: Any = None
    """With online IM learning: the weights at the end (IMWeights), else None."""


@dataclass
class _Options:
    duration_s: float | None
    socket_path: Path | None
    latch: bool
    realtime: bool
    heartbeat_s: float | None
    cpu: int | None
    live: LiveView | None


async def run_daemon(config: Config, duration_s: float | None = None,
                     socket_path: Path | None = None, notify: Notifier | None = None,
                     latch: bool = True, realtime: bool = True,
                     heartbeat_s: float | None = None, cpu: int | None = None,
                     live: LiveView | None = None,
                     signals: RunSignals | None = None) -> RunResult:
    """Run the controller until ``duration_s`` of ticks or a stop signal.

    A fault latches the loop in safe-off (``latch``) until ``runbot ctl reset``; with
    ``latch=False`` a fault ends the run. ``realtime`` takes SCHED_FIFO and mlockall for the
    control thread where permitted, and pins it to ``cpu`` if given. ``live`` is a live view
    fed by the log's writer; the caller owns it (and closes it). ``signals`` are the caller's
    caught signals (``runbot run`` catches them for the whole command); without them the
    daemon catches them itself for the run, when on the main thread.
    """
    own_signals = signals is None
    signals = RunSignals().install() if signals is None else signals
    options = _Options(duration_s, socket_path, latch, realtime, heartbeat_s, cpu, live)
    try:
        pipeline = build_pipeline(config)
        access = Access.for_daemon(config.control_group)
        if socket_path is not None:
            prepare_socket_path(socket_path)  # refused before the board is touched
        board = open_board(config.board, rate_hz=config.rate_hz,
                           ubc_zero_pulse_us=pipeline.calibration.ubc_zero_pulse_us)
        check_calibration_fits(pipeline.calibration, board.calibration_kind)
        gaits = load_gaits(config.gait_file)
        try:
            board.open()
            return await _record(config, pipeline, board, gaits, options, access, signals,
                                 notify or Notifier())
        finally:
            board.close()
    finally:
        if own_signals:
            signals.restore()


async def _record(config: Config, pipeline: Pipeline, board: Board,
                  gaits: dict[str, GaitProfile], options: _Options, access: Access,
                  signals: RunSignals, notify: Notifier) -> RunResult:
    """The run on an open board: the log around the loop, closed whatever happens."""
    path = log_path(config.log_dir)
    recorder = Recorder(path, log_metadata(config, pipeline, board), source_files(config),
                        rotate_bytes=round(config.log_rotate_mb * 2**20),
                        rotate_s=config.log_rotate_min * 60.0,
                        taps=[options.live.tap] if options.live else None, **log_clock(board))
    log_error: str | None = None
    try:
        pacer = LockstepPacer() if board.clocked else RealTimePacer(config.rate_hz)
        duration_s = options.duration_s
        loop = ControlLoop(
            board, pipeline, recorder, pacer, stop=threading.Event(),
            max_ticks=None if duration_s is None else round(duration_s * config.rate_hz),
            latch=options.latch,
            safety=SafetyMonitor(pipeline.calibration, config.rate_hz,
                                 SafetyLimits(stall_ticks=config.stall_ticks)),
            gaits=gaits, heartbeat_s=options.heartbeat_s, gc_every=round(config.rate_hz))
        loop.live = options.live
        result = await _serve(config, loop, recorder, options, access, signals, notify)
    finally:
        try:
            recorder.close()
        except LogError as exc:
            log_error = str(exc)
    return RunResult(path, result, log_error, loop.state.im.weights)


async def _serve(config: Config, loop: ControlLoop, recorder: Recorder, options: _Options,
                 access: Access, signals: RunSignals, notify: Notifier) -> LoopResult:
    """The control socket and the signals around the running loop."""
    aio = asyncio.get_running_loop()
    estops: set[asyncio.Task[None]] = set()

    def on_estop() -> None:
        task = aio.create_task(_estop_by_signal(loop, recorder))
        estops.add(task)
        task.add_done_callback(estops.discard)

    signals.attach(lambda _sig: _threadsafe(aio, loop.stop.set),
                   lambda: _threadsafe(aio, on_estop))
    server = None
    switch_interval = sys.getswitchinterval()
    try:
        if options.socket_path is not None:
            server = ControlServer(loop, options.socket_path, access)
            await server.start()
        # short even without the real-time measures: a busy asyncio side must hand the GIL
        # to the waking control thread within 0.1 ms, not Python's default 5 ms
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        recorder.event("start", f"board {config.board} at {config.rate_hz:g} Hz, w={config.w}")
        log.info(f"board {config.board} at {config.rate_hz:g} Hz, w = {config.w:g}; "
                 f"calibration {config.calibration}; socket "
                 f"{options.socket_path if options.socket_path is not None else 'none'}; "
                 f"log {recorder.path}")
        return await _drive(config, loop, recorder, options, notify, signals)
    finally:
        signals.detach()
        for task in list(estops):  # the loop has ended in safe-off: nothing left to stop
            task.cancel()
        await asyncio.gather(*estops, return_exceptions=True)
        sys.setswitchinterval(switch_interval)
        gc.enable()
        release_wakeup_latency()
        if server is not None:
            await server.close()


def _threadsafe(aio: asyncio.AbstractEventLoop, callback: Callable[[], None]) -> None:
    """Run ``callback`` on the event loop soon (from a signal handler: never inside a lock
    the interrupted code holds); nothing once the loop has closed."""
    with contextlib.suppress(RuntimeError):
        aio.call_soon_threadsafe(callback)


async def _estop_by_signal(loop: ControlLoop, recorder: Recorder) -> None:
    message = f"{signal.Signals.SIGUSR1.name}: e-stop"
    log.warning(message)
    recorder.event("signal", message, level="warning")
    try:
        await submit(loop, "estop")
    except (TimeoutError, LoopBusy) as exc:
        log.error(f"{message} not taken by the control loop: {exc or 'no answer'}")


async def _drive(config: Config, loop: ControlLoop, recorder: Recorder, options: _Options,
                 notify: Notifier, signals: RunSignals) -> LoopResult:
    """Start the control thread, supervise it until it ends, log why it ended."""
    aio = asyncio.get_running_loop()
    gc.collect()
    gc.freeze()  # start-up objects leave the collector's sight; the loop collects gen 0
    gc.disable()
    finished: asyncio.Future[LoopResult] = aio.create_future()
    board = loop.board

    def control() -> None:
        """The control thread: its own, not an executor's, so that SCHED_FIFO and the CPU
        pinning end with it. Its last act is the final safe-off, so that nothing else ever
        drives the board beside it."""
        try:
            if options.realtime and not board.clocked:
                for note in enter_realtime(cpu=options.cpu):
                    recorder.event("realtime", note)
            result = loop.run()
        except BaseException as exc:  # handed to the awaiting coroutine
            loop.safe_off(f"end of run after {type(exc).__name__}: {exc}", "error")
            aio.call_soon_threadsafe(finished.set_exception, exc)
        else:
            loop.safe_off("end of run", level="info")
            aio.call_soon_threadsafe(finished.set_result, result)

    thread = threading.Thread(target=control, name="runbot-control", daemon=True)
    thread.start()
    notify.send(READY="1", STATUS=f"running at {config.rate_hz:g} Hz")
    done = asyncio.Event()
    supervisor = asyncio.ensure_future(supervise(loop, notify, 0.25, done))
    try:
        result = await finished
    finally:
        loop.stop.set()
        done.set()
        notify.send(STOPPING="1")
        await supervisor
        thread.join()  # stop is set: it ends within a tick, safe-off done
    why = (f"signal {signal.Signals(signals.stops[0]).name}" if signals.stops else
           "duration reached" if loop.max_ticks is not None and loop.tick >= loop.max_ticks
           else "ended")
    recorder.event("stop", f"{why}; latched fault: {result.fault}" if result.fault else why,
                   result.ticks, "error" if result.fault else "info")
    fault = result.fault or loop.fault
    recorder.result = {"ticks": result.ticks, "missed": result.missed, "fault": fault,
                       "outcome": f"{why}; fault: {fault}" if fault else why}
    return result
