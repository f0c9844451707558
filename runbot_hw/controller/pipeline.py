"""The one place the stage order is written.

    RawSample → calibration → SensorFrame → sensor neurons → leg network → motor volts
                                                   ↘ internal model (a_IM) → body controller
    Command(motor volts, UBC angle) → calibration → RawCommand

:meth:`Pipeline.step` is pure: the same sample and state give the same record and new state,
bit for bit. That is what makes offline replay a check.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

from firmware_io.samples import RawCommand, RawSample
from runbot_hw.controller.calibration import Calibration
from runbot_hw.controller.frames import Command, SensorFrame
from runbot_hw.controller.stages.body_controller import (
    N_ZERO,
    BodyState,
    body_controller,
    ubc_angle_deg,
)
from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.controller.stages.ico import IcoOnline, IcoState, ico_tick
from runbot_hw.controller.stages.internal_model import (
    IMLearning,
    IMState,
    IMWeights,
    InputBuilder,
    internal_model,
)
from runbot_hw.controller.stages.leg_controller import LegOutputs, LegState, leg_controller
from runbot_hw.controller.stages.sensor_neurons import SensorNeurons, SensorState, sensor_neurons


class PipelineState(NamedTuple):
    """Everything a tick carries to the next."""

    sensors: SensorState = SensorState()
    leg: LegState = LegState()
    im: IMState = IMState()
    body: BodyState = BodyState()
    im_history: tuple[float, ...] = ()
    """The IM's past inputs, for a model with delayed inputs (InputBuilder.with_history)."""
    ico: IcoState = IcoState()
    w: float | None = None
    """w as learned inside the trial (``--learn-w``); None: the pipeline's."""


class TickRecord(NamedTuple):
    """Every stage boundary of one tick, for the recorder and for replay checks."""

    raw: RawSample
    frame: SensorFrame
    neurons: SensorNeurons
    leg: LegOutputs
    im_inputs: tuple[float, ...]
    a_as: float
    a_im: float
    n_ubc: float
    ubc_deg: float
    command: RawCommand


@dataclass(frozen=True)
class Pipeline:
    """The controller's fixed parameters; state travels separately."""

    calibration: Calibration
    gait: GaitProfile
    im: IMWeights
    w: float
    im_learning: IMLearning | None = None
    """Online IM learning (``--learn-im``); None: the IM's weights stay as loaded."""
    w_learning: IcoOnline | None = None
    """Learning w inside the trial (``--learn-w``); None: w stays as given."""
    n_start: float = N_ZERO
    """N_UBC at the start (and after a reset): the zero position unless the config's
    ``ubc_start_deg`` says otherwise; with w = 0 the UBC stays there."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_im_inputs", InputBuilder(self.im))

    def initial_state(self) -> PipelineState:
        return PipelineState(body=BodyState(self.n_start))

    def with_w(self, w: float) -> Pipeline:
        return replace(self, w=w)

    def step(self, raw: RawSample, state: PipelineState) -> tuple[TickRecord, PipelineState]:
        frame = self.calibration.to_sensors(raw)
        neurons, s_state = sensor_neurons(frame, state.leg.stance, state.sensors, self.gait)
        leg, l_state = leg_controller(neurons, frame.angles_deg, state.leg, self.gait)
        build = self._im_inputs  # type: ignore[attr-defined]
        history = state.im_history
        if build.max_delay:
            x, history = build.with_history(leg, frame.angles_deg, history)
        else:
            x = build(leg, frame.angles_deg)
        learning = self.im_learning
        learn_now = learning is not None and (
            learning.gate_n is None or abs(state.body.n_ubc - N_ZERO) <= learning.gate_n)
        a_im, im_state = internal_model(x, neurons.a_as, state.im, self.im, learning, learn_now)
        w = self.w if state.w is None else state.w
        b_state = body_controller(neurons.a_as, a_im, w, state.body)
        ico_state = state.ico
        if self.w_learning is not None:
            w, ico_state = ico_tick(neurons.a_as, neurons.a_as - a_im, w, state.ico,
                                    self.w_learning)
        ubc = self.calibration.ubc
        ubc_deg = ubc_angle_deg(b_state.n_ubc, ubc.min_deg, ubc.max_deg)
        command = self.calibration.to_outputs(Command(leg.motor_v, ubc_deg))
        record = TickRecord(
            raw, frame, neurons, leg, x, neurons.a_as, a_im, b_state.n_ubc, ubc_deg, command
        )
        return record, PipelineState(s_state, l_state, im_state, b_state, history, ico_state,
                                     None if self.w_learning is None else w)
