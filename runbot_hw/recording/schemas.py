"""Topic names, JSON schemas and the encoders from pipeline records to JSON-ready dicts.

Messages are JSON with a jsonschema schema, so Foxglove can plot any field. Floats are written
in their shortest round-trip form (orjson) and so survive bit for bit; NaN and infinities
become ``null`` (orjson writes them so: the encoders below pass floats through as they are).
"""

from __future__ import annotations

from typing import Any

from firmware_io.samples import JOINTS
from runbot_hw.pipeline import TickRecord

TICK_TOPIC = "/runbot/tick"
EVENT_TOPIC = "/runbot/events"
TRUTH_TOPIC = "/sim/truth"

_NUM = {"type": ["number", "null"]}
_JOINT_MAP = {"type": "object", "properties": dict.fromkeys(JOINTS, _NUM)}
_SIDES = {"type": "object", "properties": {"left": {}, "right": {}}}

TICK_SCHEMA: dict[str, Any] = {
    "title": "runbot.Tick",
    "description": "One control tick: every stage boundary of the pipeline, plus loop timing.",
    "type": "object",
    "properties": {
        "tick": {"type": "integer"},
        "t_ns": {"type": "integer", "description": "board sample time, ns"},
        "raw": {
            "type": "object",
            "properties": {
                "analog_v": {"type": "object", "additionalProperties": _NUM},
                "digital": {"type": "integer"},
                "seq": {"type": "integer"},
            },
        },
        "sensors": {
            "type": "object",
            "properties": {"angles_deg": _JOINT_MAP, "contact": _SIDES, "accel_v": _NUM},
        },
        "neurons": {
            "type": "object",
            "properties": {"es": _JOINT_MAP, "fs": _JOINT_MAP, "aea": _SIDES, "a_as": _NUM},
        },
        "leg": {
            "type": "object",
            "properties": {
                "u_em": _JOINT_MAP, "u_fm": _JOINT_MAP, "u_ei": _JOINT_MAP, "u_fi": _JOINT_MAP,
                "stance": _SIDES, "motor_v": _JOINT_MAP,
            },
        },
        "im_inputs": {"type": "array", "items": _NUM},
        "a_as": _NUM,
        "a_im": _NUM,
        "error": _NUM,
        "n_ubc": _NUM,
        "ubc_deg": _NUM,
        "command": {
            "type": "object",
            "properties": {"motor_v": _JOINT_MAP, "ubc_pulse_us": _NUM},
        },
        "timing": {
            "type": "object",
            "description": "loop timing of this tick, µs; record_us = recording the previous "
            "tick (a tick cannot time its own recording); missed = ticks skipped before it",
            "properties": {
                "lateness_us": _NUM, "read_us": _NUM, "compute_us": _NUM, "write_us": _NUM,
                "record_us": _NUM, "missed": {"type": "integer"},
            },
        },
    },
}

EVENT_SCHEMA: dict[str, Any] = {
    "title": "runbot.Event",
    "description": "Something that happened: start, stop, fault, safe-off, dropped records, "
    "and run-time changes at the tick they took effect (set_w, set_gait, stop_requested, "
    "start_requested, reset).",
    "type": "object",
    "properties": {
        "kind": {"type": "string"},
        "message": {"type": "string"},
        "tick": {"type": ["integer", "null"]},
        "level": {"type": "string", "enum": ["info", "warning", "error"]},
        "data": {"type": "object", "description": "what replay needs of a run-time change: "
                 "{w} for set_w, {gait: profile} for set_gait"},
    },
}

TRUTH_SCHEMA: dict[str, Any] = {
    "title": "runbot.SimTruth",
    "description": "The simulator's ground truth; never read by the controller.",
    "type": "object",
}


def _joints(values: tuple[float, ...]) -> dict[str, float]:
    return dict(zip(JOINTS, values))


def _sides(values: tuple[Any, Any]) -> dict[str, Any]:
    return {"left": values[0], "right": values[1]}


def tick_message(tick: int, rec: TickRecord, timing: dict[str, float | int]) -> dict[str, Any]:
    """The dict of one pipeline record that orjson writes as its tick message.

    Values stay Python floats (orjson writes NaN and infinities as null), so this is a few
    C-level copies rather than a walk over every number."""
    frame, neurons, leg, command = rec.frame, rec.neurons, rec.leg, rec.command
    return {
        "tick": tick,
        "t_ns": rec.raw.t_ns,
        "raw": {"analog_v": dict(rec.raw.analog), "digital": rec.raw.digital,
                "seq": rec.raw.seq},
        "sensors": {
            "angles_deg": _joints(frame.angles_deg),
            "contact": _sides(frame.contact),
            "accel_v": frame.accel_v,
        },
        "neurons": {
            "es": _joints(neurons.es),
            "fs": _joints(neurons.fs),
            "aea": _sides(neurons.aea),
            "a_as": neurons.a_as,
        },
        "leg": {
            "u_em": _joints(leg.u_em),
            "u_fm": _joints(leg.u_fm),
            "u_ei": _joints(leg.u_ei),
            "u_fi": _joints(leg.u_fi),
            "stance": _sides(leg.stance),
            "motor_v": _joints(leg.motor_v),
        },
        "im_inputs": list(rec.im_inputs),
        "a_as": rec.a_as,
        "a_im": rec.a_im,
        "error": rec.a_as - rec.a_im,
        "n_ubc": rec.n_ubc,
        "ubc_deg": rec.ubc_deg,
        "command": {"motor_v": dict(command.motor_v), "ubc_pulse_us": command.ubc_pulse_us},
        "timing": timing,
    }
