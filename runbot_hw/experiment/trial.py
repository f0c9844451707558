"""One simulated trial: the controller against ``sim://`` until it falls, reaches the end of
the track, or the duration ends. Used by ``runbot sim``, the experiments and the benchmarks.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

from firmware_io.board import open_board
from firmware_io.sim.board import Outcome, SimBoard
from runbot_hw.config.run_config import Config
from runbot_hw.controller.pipeline import Pipeline, TickRecord
from runbot_hw.daemon.assembly import (
    build_pipeline,
    check_calibration_fits,
    log_clock,
    log_metadata,
    source_files,
)
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer, RealTimePacer
from runbot_hw.live.view import LiveView
from runbot_hw.recording.writer import Recorder, log_path


@dataclass
class Series:
    """What a person wants to see of a trial, one value per tick."""

    t_s: list[float] = field(default_factory=list)
    angles_deg: list[tuple[float, ...]] = field(default_factory=list)
    a_as: list[float] = field(default_factory=list)
    a_im: list[float] = field(default_factory=list)
    n_ubc: list[float] = field(default_factory=list)
    ubc_deg: list[float] = field(default_factory=list)
    track_pos_m: list[float] = field(default_factory=list)
    section: list[str] = field(default_factory=list)
    stance: list[tuple[bool, bool]] = field(default_factory=list)
    pitch_deg: list[float] = field(default_factory=list)
    """The simulator's truth, for analysis only: the trunk's pitch (negative: leaning back)."""

    def add(self, t_s: float, rec: TickRecord, board: SimBoard) -> None:
        """One tick's values: the controller's record and where the simulated robot is."""
        self.t_s.append(t_s)
        self.angles_deg.append(rec.frame.angles_deg)
        self.a_as.append(rec.a_as)
        self.a_im.append(rec.a_im)
        self.n_ubc.append(rec.n_ubc)
        self.ubc_deg.append(rec.ubc_deg)
        self.stance.append(rec.leg.stance)
        pos = board.position_m()
        self.track_pos_m.append(pos)
        self.pitch_deg.append(board.pitch_deg())
        self.section.append(board.track.section_at(pos))


@dataclass
class TrialResult:
    outcome: Outcome
    log: Path | None
    series: Series
    board: dict[str, Any]
    im_learned: Any = None
    """With online IM learning: the weights at the end (IMWeights), else None."""
    w_learned: float | None = None
    """With ``--learn-w``: w at the end, else None."""
    fault: str | None = None
    """The fault that ended the trial (board put in safe-off), None when none did."""


def sim_url(track: str, seed: int, **options: Any) -> str:
    query = {"track": track, "seed": seed, **{k: v for k, v in options.items() if v is not None}}
    return "sim://?" + urlencode(query)


def run_trial(
    config: Config,
    *,
    track: str = "level",
    seed: int = 0,
    duration_s: float = 60.0,
    realtime: bool = False,
    log: bool = True,
    pipeline: Pipeline | None = None,
    board_options: dict[str, Any] | None = None,
    stop: threading.Event | None = None,
    live: LiveView | None = None,
    wired: bool = False,
) -> TrialResult:
    """Run one trial; ``config.w`` is the body controller's weight. ``wired``: the simulator's
    electronics are the ones the calibration describes (``HiddenRobot.from_calibration``), so
    a calibration of any robot, a real one's too, fits it."""
    pipeline = pipeline or build_pipeline(config)
    url = sim_url(track, seed, realtime=int(realtime), **(board_options or {}))
    board = open_board(url, rate_hz=config.rate_hz,
                       ubc_zero_pulse_us=pipeline.calibration.ubc_zero_pulse_us,
                       **_wiring(pipeline, wired))
    assert isinstance(board, SimBoard)
    series = Series()
    stop = stop or threading.Event()
    dt = 1.0 / config.rate_hz

    def on_tick(tick: int, rec: TickRecord) -> None:
        series.add(tick * dt, rec, board)
        if board.done:
            stop.set()

    recorder: Recorder | None = None
    with board:
        if log:
            recorder = _recorder(config, pipeline, board, track, seed, duration_s, url, live)
        try:
            pacer = RealTimePacer(config.rate_hz) if realtime else LockstepPacer()
            loop = ControlLoop(board, pipeline, recorder, pacer, stop=stop,
                               max_ticks=round(duration_s * config.rate_hz), on_tick=on_tick)
            result = loop.run()
            learned = loop.state.im.weights
            w_learned = loop.state.w
            outcome = board.outcome()
            board.safe_off()
            if recorder:
                recorder.event("outcome", outcome.summary(), result.ticks,
                               "warning" if outcome.fell else "info", outcome.as_dict())
                recorder.result = {**outcome.as_dict(), "ticks": result.ticks,
                                   "fault": result.fault,
                                   "outcome": "fault" if result.fault else outcome.verdict()}
        finally:
            if recorder:
                recorder.close()
        described = board.describe()
    return TrialResult(outcome, recorder.path if recorder else None, series, described, learned,
                       w_learned, result.fault)


def _wiring(pipeline: Pipeline, wired: bool) -> dict[str, Any]:
    """The board's electronics: the calibration's when ``wired`` (any calibration fits), else
    the robot's own, which the calibration must be made for."""
    if not wired:
        check_calibration_fits(pipeline.calibration, "sim")
        return {}
    from firmware_io.sim.hidden import HiddenRobot

    return {"hidden": HiddenRobot.from_calibration(pipeline.calibration.as_dict())}


def _recorder(config: Config, pipeline: Pipeline, board: SimBoard, track: str, seed: int,
              duration_s: float, url: str, live: LiveView | None) -> Recorder:
    """The trial's log, its metadata saying which trial it is; the live view taps it."""
    path = log_path(config.log_dir, f"sim-track{track}-seed{seed}")
    metadata = {**log_metadata(config, pipeline, board), "trial": {
        "track": track, "seed": seed, "w": pipeline.w, "duration_s": duration_s}}
    recorder = Recorder(path, metadata, source_files(config), taps=[live.tap] if live else [],
                        **log_clock(board))
    recorder.event("start", f"{url} w={pipeline.w}")
    return recorder
