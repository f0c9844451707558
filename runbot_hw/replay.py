"""Offline replay: feed a log's raw samples through the stages again.

With the log's own settings (calibration, gait, IM weights and w, all stored in the log) the
outputs must come out bit for bit as logged; :func:`replay` reports the first tick and field
that differ. With other settings (``w``, IM weights) it shows what would have happened.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import orjson

from firmware_io.samples import JOINTS, RawSample
from runbot_hw.calibration import parse_calibration
from runbot_hw.config import parse_gait, parse_im
from runbot_hw.errors import LogError
from runbot_hw.pipeline import Pipeline, TickRecord
from runbot_hw.recording.reader import LogContents, read_log
from runbot_hw.recording.schemas import TICK_TOPIC, TRUTH_TOPIC, tick_message
from runbot_hw.stages.internal_model import IMWeights


def pipeline_from_log(log: LogContents, source: str) -> Pipeline:
    """Rebuild the pipeline a log was recorded with, from its metadata."""
    md = log.metadata
    missing = [k for k in ("calibration", "gait", "im_weights", "controller") if k not in md]
    if missing:
        raise LogError(f"{source}: log lacks metadata {missing}; it cannot be replayed")
    gait = dict(md["gait"])
    name = str(gait.pop("name", "logged"))
    return Pipeline(
        calibration=parse_calibration(md["calibration"], f"{source} (metadata calibration)"),
        gait=parse_gait(gait, f"{source} (metadata gait)", name),
        im=parse_im(md["im_weights"], f"{source} (metadata im_weights)"),
        w=float(md["controller"]["w"]),
    )


def samples(ticks: list[dict[str, Any]]) -> Iterator[RawSample]:
    """The raw samples of logged tick messages (JSON null back to NaN)."""
    for t in ticks:
        raw = t["raw"]
        analog = {k: math.nan if v is None else float(v) for k, v in raw["analog_v"].items()}
        yield RawSample(t_ns=t["t_ns"], analog=analog, digital=raw["digital"], seq=raw["seq"])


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


def _outputs_match(logged: dict[str, Any], rec: TickRecord) -> bool:
    """The tick's outputs, compared as JSON bytes (so −0.0 is not 0.0): a_AS, a_IM, N_UBC,
    the leg network's motor volts and the command. Every other stage boundary is a function
    of these inputs and the same state, so a mismatch anywhere shows here first or later."""
    leg, cmd = logged["leg"]["motor_v"], logged["command"]
    mine = [rec.a_as, rec.a_im, rec.n_ubc, rec.ubc_deg, *rec.leg.motor_v,
            *rec.command.motor_v.values(), rec.command.ubc_pulse_us]
    theirs = [logged["a_as"], logged["a_im"], logged["n_ubc"], logged["ubc_deg"],
              *leg.values(), *cmd["motor_v"].values(), cmd["ubc_pulse_us"]]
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


def replay(
    path: Path, *, w: float | None = None, im: IMWeights | None = None,
    with_truth: bool = False,
) -> tuple[ReplayResult, Pipeline, LogContents]:
    """Replay a log; ``with_truth`` also reads the simulator's track sections (for plots)."""
    log = read_log(path, {TICK_TOPIC, TRUTH_TOPIC} if with_truth else {TICK_TOPIC})
    ticks = log.topic(TICK_TOPIC)
    if not ticks:
        raise LogError(f"{path}: no {TICK_TOPIC} messages to replay")
    pipeline = pipeline_from_log(log, str(path))
    if w is not None:
        pipeline = pipeline.with_w(w)
    if im is not None:
        pipeline = replace(pipeline, im=im)
    state = pipeline.initial_state()
    result = ReplayResult(records=[], ticks=len(ticks))
    result.sections = [t.get("section", "") for t in log.topic(TRUTH_TOPIC)]
    for logged, raw in zip(ticks, samples(ticks)):
        record, state = pipeline.step(raw, state)
        result.records.append(record)
        if result.first_diff_tick is None and not _outputs_match(logged, record):
            again = tick_message(logged["tick"], record, logged["timing"])
            diff = first_difference(logged, again) or "outputs differ"
            result.first_diff_tick, result.first_diff = logged["tick"], diff
    return result, pipeline, log


def write_csv(result: ReplayResult, path: Path, rate_hz: float) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(["tick", "t_s", "a_as", "a_im", "error", "n_ubc", "ubc_deg",
                      *(f"motor_v_{j}" for j in JOINTS), "section"])
        for i, r in enumerate(result.records):
            section = result.sections[i] if i < len(result.sections) else ""
            out.writerow([i, i / rate_hz, r.a_as, r.a_im, r.a_as - r.a_im, r.n_ubc, r.ubc_deg,
                          *r.leg.motor_v, section])
