"""The assembly every runner of the controller shares: the daemon, sim trials, experiments,
replay and the CLI. A config names files; this builds the pipeline from them and says what a
log needs to explain itself (metadata, the YAML files as attachments).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from firmware_io.board import Board
from runbot_hw.config.run_config import Config, load_gait, load_im
from runbot_hw.config.shipped_files import DEFAULT_CALIBRATIONS
from runbot_hw.controller.calibration import Calibration, load_calibration
from runbot_hw.controller.pipeline import Pipeline
from runbot_hw.controller.stages.body_controller import N_ZERO, n_of_angle
from runbot_hw.controller.stages.ico import IcoOnline
from runbot_hw.controller.stages.internal_model import IMLearning
from runbot_hw.errors import ConfigError
from runbot_hw.provenance import provenance
from runbot_hw.recording.writer import SimulatedTime


def build_pipeline(config: Config) -> Pipeline:
    """Load calibration, gait and IM weights named by the config."""
    calibration = load_calibration(config.calibration)
    return Pipeline(
        calibration=calibration,
        gait=load_gait(config.gait_file, config.gait),
        im=load_im(config.im),
        w=config.w,
        im_learning=IMLearning(config.im_rate, config.im_gate_n, config.im_method, config.im_p0,
                               config.im_r, config.im_q) if config.learn_im else None,
        w_learning=IcoOnline(**dict(config.w_learning), rate_hz=config.rate_hz)
        if config.learn_w else None,
        n_start=start_n(config, calibration),
    )


def start_n(config: Config, calibration: Calibration) -> float:
    """N_UBC for the config's ``ubc_start_deg`` on this robot's UBC (its zero when unset)."""
    deg = config.ubc_start_deg
    if deg is None:
        return N_ZERO
    ubc = calibration.ubc
    if not ubc.min_deg <= deg <= ubc.max_deg:
        raise ConfigError(f"{config.source}: ubc_start_deg {deg:g} (the config's, or "
                          f"--ubc-start-deg) is outside the UBC's {ubc.min_deg:g}–"
                          f"{ubc.max_deg:g}° of {config.calibration}")
    return n_of_angle(deg, ubc.min_deg, ubc.max_deg)


def log_metadata(config: Config, pipeline: Pipeline, board: Board) -> dict[str, Any]:
    """What a log needs to explain itself (and to be replayed), with its provenance."""
    described = board.describe()
    return {
        "config": config.as_dict(),
        **pipeline_metadata(pipeline),
        "board": described,
        "run": {"note": config.note, "tags": dict(config.tags)},
        "provenance": provenance(config_files(config),
                                 {k: described[k] for k in ("seed", "robot") if k in described}),
    }


def config_files(config: Config) -> dict[str, Path]:
    """The files a run reads, by role."""
    files = {"calibration": config.calibration, "gait": config.gait_file, "im": config.im}
    return {"config": Path(config.source), **files} if Path(config.source).is_file() else files


def pipeline_metadata(pipeline: Pipeline) -> dict[str, Any]:
    """Calibration, gait, IM weights and w in the layouts their parsers read back (replay)."""
    data = {
        "calibration": pipeline.calibration.as_dict(),
        "gait": pipeline.gait.as_dict(),
        "im_weights": pipeline.im.as_dict(),
        "controller": {"w": pipeline.w, "n_start": pipeline.n_start},
    }
    if pipeline.im_learning is not None:  # replay learns the same, from the same start
        data["im_learning"] = pipeline.im_learning.as_dict()
    if pipeline.w_learning is not None:
        data["w_learning"] = {**pipeline.w_learning.as_dict(),
                              "rate_hz": pipeline.w_learning.rate_hz}
    return data


def source_files(config: Config) -> dict[str, bytes]:
    """The YAML files as they were, attached to the log."""
    files: dict[str, bytes] = {}
    for path in (Path(config.source), config.calibration, config.gait_file, config.im):
        if path.is_file():
            files[path.name] = path.read_bytes()
    return files


def check_calibration_fits(calibration: Calibration, scheme: str) -> None:
    """Refuse to drive a board with a calibration made for another kind of board, naming the
    calibration to pass instead."""
    if calibration.board == scheme:
        return
    hint = (f"--calibration {DEFAULT_CALIBRATIONS[scheme]} (shipped)"
            if scheme in DEFAULT_CALIBRATIONS else
            f"a calibration of this robot (`runbot calibrate --board {scheme}://... "
            "-o robot.yaml`, then --calibration robot.yaml)")
    raise ConfigError(f"{calibration.source}: calibration of robot '{calibration.robot}' is "
                      f"for a '{calibration.board}' board, not '{scheme}://'; pass {hint}")


def log_clock(board: Board) -> dict[str, Any]:
    """How a run on ``board`` stamps its log: a simulated robot in its own time (its loop
    timing kept only when paced in real time), any other board with the host's clock; a
    lockstep board keeps no deadline, so its log waits for the writer instead of dropping."""
    simulated = SimulatedTime(wall_timing=not board.clocked) if board.scheme == "sim" else None
    return {"simulated": simulated, "block": board.clocked}
