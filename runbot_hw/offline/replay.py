"""Offline replay: feed a log's raw samples through the stages again.

With the log's own settings (calibration, gait, IM weights and w, all stored in the log) the
outputs must come out bit for bit as logged; :func:`replay` reports the first tick and field
that differ. With other settings (``w``, IM weights) it shows what would have happened.
"""

from __future__ import annotations

import csv
import gc
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import msgspec
import orjson

from firmware_io.samples import JOINTS, RawSample
from runbot_hw.config.run_config import parse_gait, parse_im, parse_im_learning, parse_w_learning
from runbot_hw.controller.calibration import parse_calibration
from runbot_hw.controller.pipeline import Pipeline, TickRecord
from runbot_hw.controller.stages.body_controller import N_MAX, N_MIN, N_ZERO
from runbot_hw.controller.stages.ico import IcoOnline
from runbot_hw.controller.stages.internal_model import IMLearning, IMWeights
from runbot_hw.daemon.command_table import CommandRefused, check_w
from runbot_hw.errors import ConfigError, LogError
from runbot_hw.recording.reader import (
    LogContents,
    can_prefetch,
    prefetched_messages,
    read_log,
    read_summary,
)
from runbot_hw.recording.schemas import (
    EVENT_TOPIC,
    TICK_TOPIC,
    TRUTH_TOPIC,
    tick_message,
    tick_struct,
)
from runbot_hw.yaml_files import Fields


def pipeline_from_log(log: LogContents, source: str) -> Pipeline:
    """Rebuild the pipeline a log was recorded with, from its metadata."""
    md = log.metadata
    missing = [k for k in ("calibration", "gait", "im_weights", "controller") if k not in md]
    if missing:
        raise LogError(f"{source}: log lacks metadata {missing}; it cannot be replayed")
    try:
        gait = dict(md["gait"])
        name = str(gait.pop("name", "logged"))
        return Pipeline(
            calibration=parse_calibration(md["calibration"],
                                          f"{source} (metadata calibration)"),
            gait=parse_gait(gait, f"{source} (metadata gait)", name),
            im=parse_im(md["im_weights"], f"{source} (metadata im_weights)"),
            w=check_w(md["controller"]["w"]),
            im_learning=_im_learning(md.get("im_learning"), source),
            w_learning=_w_learning(md.get("w_learning"), source),
            n_start=_n_start(md["controller"].get("n_start", N_ZERO)),
        )
    except (ConfigError, CommandRefused, KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{source}: the log's settings cannot be read back: {exc}") from None


def _n_start(value: Any) -> float:
    """The logged N_UBC at the start (logs before it was logged started at the zero)."""
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not N_MIN <= value <= N_MAX:
        raise ValueError(f"controller.n_start {value!r} is not a number in "
                         f"[{N_MIN:g}, {N_MAX:g}]")
    return float(value)


def _im_learning(data: Any, source: str) -> IMLearning | None:
    """The online-learning settings a log was recorded with, if it learned."""
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: metadata im_learning: expected a mapping, got {data!r}")
    enabled, learning = parse_im_learning(Fields(data, source, "metadata im_learning."))
    return learning if enabled else None


def _w_learning(data: Any, source: str) -> IcoOnline | None:
    """The in-trial w-learning settings a log was recorded with, if it learned w."""
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: metadata w_learning: expected a mapping, got {data!r}")
    data = dict(data)
    rate = data.pop("rate_hz", None)
    if not isinstance(rate, int | float) or isinstance(rate, bool):
        raise ConfigError(f"{source}: metadata w_learning.rate_hz: expected a number, "
                          f"got {rate!r}")
    enabled, settings = parse_w_learning(Fields(data, source, "metadata w_learning."))
    return replace(settings, rate_hz=float(rate)) if enabled else None


LoggedTick: Any = tick_struct("LoggedTick", {
    "tick": True, "t_ns": True, "raw": True, "leg": {"motor_v": True}, "a_as": True,
    "a_im": True, "n_ubc": True, "ubc_deg": True, "command": True,
})
"""The part of a tick message replay needs: the raw sample and the outputs it checks.
Decoding only these fields skips the rest of the 2 KB message without building it, which
makes reading a log about four times faster than decoding whole messages."""


_decode_tick = msgspec.json.Decoder(LoggedTick).decode


def raw_sample(t: LoggedTick) -> RawSample:
    """The raw sample of a logged tick (JSON null back to NaN)."""
    raw = t.raw
    analog = {k: math.nan if v is None else v for k, v in raw.analog_v.items()}
    return RawSample(t_ns=t.t_ns, analog=analog, digital=raw.digital, seq=raw.seq)


COMPARED = ("a_as", "a_im", "error", "n_ubc", "ubc_deg")


FIELDS = (*COMPARED, "command", "leg", "neurons", "sensors", "im_inputs")


def first_difference(logged: dict[str, Any], again: dict[str, Any]) -> str | None:
    """The first output field that differs, as 'field: logged → replayed'.

    Fields are compared as their JSON bytes, which tells −0.0 from 0.0 where == would not."""
    if orjson.dumps([logged[k] for k in FIELDS]) == orjson.dumps([again[k] for k in FIELDS]):
        return None
    for key in FIELDS:
        if orjson.dumps(logged[key]) != orjson.dumps(again[key]):
            return f"{key}: {logged[key]!r} → {again[key]!r}"
    return None


def _outputs_match(logged: LoggedTick, rec: TickRecord) -> bool:
    """The tick's outputs, compared as JSON bytes (so −0.0 is not 0.0): a_AS, a_IM, N_UBC,
    the leg network's motor volts and the command. Every other stage boundary is a function
    of these inputs and the same state, so a mismatch anywhere shows here first or later."""
    cmd = logged.command
    mine = [rec.a_as, rec.a_im, rec.n_ubc, rec.ubc_deg, *rec.leg.motor_v,
            *rec.command.motor_v.values(), rec.command.ubc_pulse_us]
    theirs = [logged.a_as, logged.a_im, logged.n_ubc, logged.ubc_deg,
              *logged.leg.motor_v.values(), *cmd.motor_v.values(), cmd.ubc_pulse_us]
    return orjson.dumps(mine) == orjson.dumps(theirs)


@dataclass
class ReplayResult:
    records: list[TickRecord]
    ticks: int
    first_diff_tick: int | None = None
    first_diff: str | None = None
    sections: list[str] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return self.first_diff_tick is None


@contextmanager
def _collector_paused() -> Iterator[None]:
    """Keep the garbage collector off the records a replay piles up.

    They are long-lived and hold no cycles; walking them cost a third of a replay while it
    ran, and as much again on the first collection after it. So: collect what is there, run
    with the collector off, and freeze everything at the end (``gc.freeze``, as the daemon
    does after start-up): later collections skip it, refcounting still frees it. The price:
    a reference cycle that comes to include one of these objects is never collected."""
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if enabled:
            gc.enable()


def replay(
    path: Path, *, w: float | None = None, im: IMWeights | None = None,
    with_truth: bool = False, prefetch: bool | None = None,
) -> tuple[ReplayResult, Pipeline, LogContents]:
    """Replay a log; ``with_truth`` also reads the simulator's track sections (for plots).

    ``prefetch`` parses a finished log in a forked reader process while this one computes;
    by default it does so when this process runs a single thread (forking is unsafe else).
    """
    with _collector_paused():
        return _replay(path, w, im, with_truth, can_prefetch() if prefetch is None else prefetch)


def _messages(path: Path, topics: set[str],
              prefetch: bool) -> tuple[LogContents, int, Iterator[tuple[str, bytes]]]:
    """The log's metadata, its tick count and a stream of its (topic, data) in file order."""
    summary = read_summary(path) if prefetch else None
    if summary is not None:
        metadata, counts = summary
        return (LogContents(metadata=metadata), counts.get(TICK_TOPIC, 0),
                prefetched_messages(path, topics))
    log = read_log(path, topics, dict.fromkeys(topics, bytes), strict=True)
    # events first: each run-time change must be known before the tick it took effect on
    order = sorted(topics, key=lambda t: t != EVENT_TOPIC)
    stream = ((topic, data) for topic in order for data in log.messages.get(topic, []))
    return log, len(log.topic(TICK_TOPIC)), stream


RUNTIME_EVENTS = ("set_w", "set_gait", "reset")
"""Events of the control socket that change what the pipeline computes, applied by replay at
the tick they took effect on (the loop applies commands before that tick's read)."""


def _apply_event(event: dict[str, Any], pipeline: Pipeline, state: Any, source: str,
                 keep_w: bool) -> tuple[Pipeline, Any]:
    kind, data = event.get("kind"), event.get("data") or {}
    try:
        if kind == "set_w" and not keep_w:
            pipeline = pipeline.with_w(float(data["w"]))
            state = state._replace(w=None)  # as the loop does
        elif kind == "set_gait":
            gait = dict(data["gait"])
            name = str(gait.pop("name", "logged"))
            pipeline = replace(pipeline, gait=parse_gait(gait, f"{source} (event set_gait)",
                                                         name))
        elif kind == "reset":
            state = pipeline.initial_state()
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{source}: event {kind!r} at tick {event.get('tick')} cannot be "
                       f"replayed: {exc}") from None
    return pipeline, state


def _replay(path: Path, w: float | None, im: IMWeights | None, with_truth: bool,
            prefetch: bool) -> tuple[ReplayResult, Pipeline, LogContents]:
    log, n_ticks, stream = _messages(
        path, {TICK_TOPIC, TRUTH_TOPIC, EVENT_TOPIC} if with_truth else {TICK_TOPIC, EVENT_TOPIC},
        prefetch)
    if not n_ticks:
        raise LogError(f"{path}: no {TICK_TOPIC} messages to replay")
    pipeline = pipeline_from_log(log, str(path))
    if w is not None:
        pipeline = pipeline.with_w(w)
    if im is not None:
        pipeline = replace(pipeline, im=im)
    state = pipeline.initial_state()
    result = ReplayResult(records=[], ticks=0)
    ticks: list[LoggedTick] = []
    truth: list[dict[str, Any]] = []
    step, records, decode = pipeline.step, result.records, _decode_tick
    pending: list[dict[str, Any]] = []
    source = str(path)
    for topic, data in stream:
        if topic == EVENT_TOPIC:
            event = orjson.loads(data)
            if event.get("kind") in RUNTIME_EVENTS and isinstance(event.get("tick"), int):
                pending.append(event)
            continue
        if topic != TICK_TOPIC:
            truth.append(orjson.loads(data))
            continue
        try:
            logged = decode(data)
        except msgspec.MsgspecError as exc:
            raise LogError(f"{path}: tick message {len(ticks)} is not a runbot tick: "
                           f"{exc}") from None
        ticks.append(logged)
        if pending and pending[0]["tick"] <= logged.tick:
            while pending and pending[0]["tick"] <= logged.tick:
                pipeline, state = _apply_event(pending.pop(0), pipeline, state, source,
                                               keep_w=w is not None)
            step = pipeline.step
        record, state = step(raw_sample(logged), state)
        records.append(record)
        if result.first_diff_tick is None and not _outputs_match(logged, record):
            whole = orjson.loads(data)
            again = tick_message(logged.tick, record, whole["timing"])
            diff = first_difference(whole, again) or "outputs differ"
            result.first_diff_tick, result.first_diff = logged.tick, diff
    log.messages[TICK_TOPIC] = ticks  # type: ignore[assignment]
    log.messages[TRUTH_TOPIC] = truth
    result.ticks = len(ticks)
    result.sections = [t.get("section", "") for t in truth]
    return result, pipeline, log


def write_csv(result: ReplayResult, path: Path, rate_hz: float,
              window: tuple[int, int] | None = None) -> None:
    """One row per replayed tick (those in ``window``, a tick range, when given)."""
    lo, hi = window or (0, len(result.records))
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(["tick", "t_s", "a_as", "a_im", "error", "n_ubc", "ubc_deg",
                      *(f"motor_v_{j}" for j in JOINTS), "section"])
        for i in range(lo, hi):
            r = result.records[i]
            section = result.sections[i] if i < len(result.sections) else ""
            out.writerow([i, i / rate_hz, r.a_as, r.a_im, r.a_as - r.a_im, r.n_ubc, r.ubc_deg,
                          *r.leg.motor_v, section])
