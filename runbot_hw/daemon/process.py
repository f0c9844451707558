"""The daemon: asyncio supervises, a dedicated thread runs the control loop.

Every signal whose default action ends the process and that a process can catch
(:data:`STOP_SIGNALS`: SIGINT, SIGTERM, SIGHUP, SIGQUIT, and SIGUSR1/2, SIGALRM, SIGVTALRM,
SIGPROF, SIGXCPU, SIGPWR, SIGIO) stops the loop at the next tick; the control thread then puts
the board in safe-off as its last act, and the log is finished, whatever ended the run. A fault
latches the loop in safe-off until an explicit reset over the control socket
(runbot_hw.daemon.control_socket), which also serves status and settings.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_io.board import open_board
from runbot_hw.config.run_config import Config, load_gaits
from runbot_hw.daemon.assembly import (
    build_pipeline,
    check_calibration_fits,
    log_metadata,
    source_files,
)
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer, LoopResult, RealTimePacer
from runbot_hw.daemon.control_socket import ControlServer, Notifier, prepare_socket_path, supervise
from runbot_hw.daemon.realtime import SWITCH_INTERVAL_S, enter_realtime, release_wakeup_latency
from runbot_hw.daemon.safety import SafetyLimits, SafetyMonitor
from runbot_hw.errors import LogError
from runbot_hw.live.view import LiveView
from runbot_hw.recording.writer import Recorder, log_path

log = logging.getLogger(__name__)

STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in (
        "SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2", "SIGALRM",
        "SIGVTALRM", "SIGPROF", "SIGXCPU", "SIGPWR", "SIGIO")
    if hasattr(signal, name))
"""The signals that end a process by default and can be caught: each ends a run cleanly.
(SIGXFSZ is left ignored, as Python sets it: a write past the file size limit then fails
with EFBIG, which the log writer treats like a full disk.)"""

@dataclass
class RunResult:
    log: Path
    loop: LoopResult
    log_error: str | None = None
    """Why the log could not be finished (the run itself went on), None when it was."""
    im_learned: Any = None
    """With online IM learning: the weights at the end (IMWeights), else None."""


async def run_daemon(config: Config, duration_s: float | None = None,
                     socket_path: Path | None = None, notify: Notifier | None = None,
                     latch: bool = True, realtime: bool = True,
                     heartbeat_s: float | None = None, cpu: int | None = None,
                     live: LiveView | None = None) -> RunResult:
    """Run the controller until ``duration_s`` of ticks or a signal.

    A fault latches the loop in safe-off (``latch``) until ``runbot ctl reset``; with
    ``latch=False`` a fault ends the run. SIGINT/SIGTERM: safe-off, finish the log, return.
    ``realtime`` takes SCHED_FIFO and mlockall for the control thread where permitted, and
    pins it to ``cpu`` if given. ``live`` is a live view fed by the log's writer; the caller
    owns it (and closes it).
    """
    pipeline = build_pipeline(config)
    log_error: str | None = None
    if socket_path is not None:
        prepare_socket_path(socket_path)  # refused before the board is touched
    board = open_board(
        config.board, rate_hz=config.rate_hz,
        ubc_zero_pulse_us=pipeline.calibration.ubc_zero_pulse_us,
    )
    check_calibration_fits(pipeline.calibration, board.calibration_kind)
    gaits = load_gaits(config.gait_file)
    path = log_path(config.log_dir)
    stop = threading.Event()
    signalled: list[int] = []
    done = asyncio.Event()
    notify = notify or Notifier()
    aio = asyncio.get_running_loop()

    def on_signal(sig: int) -> None:
        signalled.append(sig)
        stop.set()

    # Signals can only be handled on the main thread (tests run the daemon on another).
    handle_signals = threading.current_thread() is threading.main_thread()
    for sig in STOP_SIGNALS if handle_signals else ():
        aio.add_signal_handler(sig, on_signal, sig)
    server = None
    switch_interval = sys.getswitchinterval()
    try:
        board.open()
        recorder = Recorder(path, log_metadata(config, pipeline, board), source_files(config),
                            rotate_bytes=round(config.log_rotate_mb * 2**20),
                            rotate_s=config.log_rotate_min * 60.0,
                            taps=[live.tap] if live else None)
        try:
            pacer = LockstepPacer() if board.clocked else RealTimePacer(config.rate_hz)
            max_ticks = None if duration_s is None else round(duration_s * config.rate_hz)
            loop = ControlLoop(
                board, pipeline, recorder, pacer, stop=stop, max_ticks=max_ticks, latch=latch,
                safety=SafetyMonitor(pipeline.calibration, config.rate_hz,
                                     SafetyLimits(stall_ticks=config.stall_ticks)),
                gaits=gaits,
                heartbeat_s=heartbeat_s, gc_every=round(config.rate_hz),
            )
            loop.live = live
            if socket_path is not None:
                server = ControlServer(loop, socket_path)
                await server.start()
            # short even without the real-time measures: a busy asyncio side must hand the GIL
            # to the waking control thread within 0.1 ms, not Python's default 5 ms
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            recorder.event("start", f"board {config.board} at {config.rate_hz:g} Hz, w={config.w}")
            log.info(f"board {config.board} at {config.rate_hz:g} Hz, w = {config.w:g}; "
                     f"calibration {config.calibration}; socket "
                     f"{socket_path if socket_path is not None else 'none'}; log {path}")
            gc.collect()
            gc.freeze()  # start-up objects leave the collector's sight; the loop collects gen 0
            gc.disable()
            finished: asyncio.Future[LoopResult] = aio.create_future()

            def control() -> None:
                """The control thread: its own, not an executor's, so that SCHED_FIFO and the
                CPU pinning end with it. Its last act is the final safe-off, so that nothing
                else ever drives the board beside it."""
                try:
                    if realtime and not board.clocked:
                        for note in enter_realtime(cpu=cpu):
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
            supervisor = asyncio.ensure_future(supervise(loop, notify, 0.25, done))
            try:
                result = await finished
            finally:
                stop.set()
                done.set()
                notify.send(STOPPING="1")
                await supervisor
                thread.join()  # stop is set: it ends within a tick, safe-off done
            why = (f"signal {signal.Signals(signalled[0]).name}" if signalled else
                   "duration reached" if loop.max_ticks is not None
                   and loop.tick >= loop.max_ticks else "ended")
            recorder.event("stop", f"{why}; latched fault: {result.fault}" if result.fault
                           else why, result.ticks, "error" if result.fault else "info")
        finally:
            sys.setswitchinterval(switch_interval)
            gc.enable()
            release_wakeup_latency()
            if server is not None:
                await server.close()
            try:
                recorder.close()
            except LogError as exc:
                log_error = str(exc)
    finally:
        for sig in STOP_SIGNALS if handle_signals else ():
            aio.remove_signal_handler(sig)
        board.close()
    return RunResult(path, result, log_error, loop.state.im.weights)
