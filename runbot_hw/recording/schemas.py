"""Topic names, JSON schemas and the encoders from pipeline records to JSON-ready dicts.

Messages are JSON with a jsonschema schema, so Foxglove can plot any field. Floats are written
in their shortest round-trip form (orjson) and so survive bit for bit; NaN and infinities
become ``null`` (orjson writes them so: the encoders below pass floats through as they are).
"""

from __future__ import annotations

import json
from typing import Any

from firmware_io.samples import JOINTS
from runbot_hw.controller.pipeline import TickRecord
from runbot_hw.json_limits import MAX_DEPTH, NestedTooDeep, check_depth, depth_problem

TICK_TOPIC = "/runbot/tick"
EVENT_TOPIC = "/runbot/events"
TRUTH_TOPIC = "/sim/truth"
IM_TOPIC = "/runbot/im"

_NUM = {"type": ["number", "null"]}
_JOINT_MAP = {"type": "object", "properties": dict.fromkeys(JOINTS, _NUM)}
_BOOL = {"type": "boolean"}
_STR = {"type": "string"}
_CONTACT = {"type": "object", "properties": {"left": _BOOL, "right": _BOOL},
            "required": ["left", "right"]}
_NUM_SIDES = {"type": "object", "properties": {"left": _NUM, "right": _NUM}}

TICK_FIELDS: dict[str, Any] = {
    "tick": "int", "t_ns": "int",
    "raw": {"analog_v": "volts", "digital": "int", "seq": "int"},
    "sensors": {"angles_deg": "joints", "contact": "flags", "accel_v": "num"},
    "neurons": {"es": "joints", "fs": "joints", "aea": "sides", "a_as": "num"},
    "leg": {"u_em": "joints", "u_fm": "joints", "u_ei": "joints", "u_fi": "joints",
            "stance": "flags", "motor_v": "joints"},
    "im_inputs": "nums",
    "a_as": "num", "a_im": "num", "error": "num", "n_ubc": "num", "ubc_deg": "num",
    "command": {"motor_v": "joints", "ubc_pulse_us": "num"},
    "timing": {"lateness_us": "num", "read_us": "num", "compute_us": "num", "write_us": "num",
               "record_us": "num", "missed": "int"},
}
"""The tick message, defined once: its JSON Schema (:data:`TICK_SCHEMA`) and the decoders of
replay and train-im (:func:`tick_struct`) derive from it, and a test holds
:func:`tick_message`'s output to it. Leaf kinds: ``int``; ``num`` (a float, null for NaN);
``joints`` (one num per joint); ``volts`` (a num per analog channel); ``flags`` (left/right
booleans); ``sides`` (left/right nums); ``nums`` (a list of nums)."""

_DESCRIPTIONS = {
    "t_ns": "board sample time, ns",
    "timing": "loop timing of this tick, µs; record_us = recording the previous tick (a tick "
              "cannot time its own recording); missed = ticks skipped before it",
}
_KIND_SCHEMA: dict[str, dict[str, Any]] = {
    "int": {"type": "integer"}, "num": _NUM, "joints": _JOINT_MAP,
    "volts": {"type": "object", "additionalProperties": _NUM}, "flags": _CONTACT,
    "sides": _NUM_SIDES, "nums": {"type": "array", "items": _NUM},
}
_Num = float | None
_KIND_TYPE: dict[str, Any] = {
    "int": int, "num": _Num, "joints": dict[str, _Num], "volts": dict[str, _Num],
    "flags": dict[str, bool], "sides": dict[str, _Num], "nums": list[_Num],
}


def _schema_of(fields: dict[str, Any]) -> dict[str, Any]:
    props: dict[str, Any] = {}
    for key, kind in fields.items():
        props[key] = _schema_of(kind) if isinstance(kind, dict) else _KIND_SCHEMA[kind]
        if key in _DESCRIPTIONS:
            props[key] = {**props[key], "description": _DESCRIPTIONS[key]}
    return {"type": "object", "properties": props}


TICK_SCHEMA: dict[str, Any] = {
    "title": "runbot.Tick",
    "description": "One control tick: every stage boundary of the pipeline, plus loop timing.",
    **_schema_of(TICK_FIELDS),
}


def tick_struct(name: str, wanted: dict[str, Any],
                fields: dict[str, Any] | None = None) -> type:
    """A msgspec Struct that decodes only the ``wanted`` part of a tick message (``True``
    for a whole field, a dict for part of a group), typed from :data:`TICK_FIELDS`; the rest
    of the message is skipped without being built."""
    import msgspec

    fields = TICK_FIELDS if fields is None else fields
    members: list[tuple[str, Any]] = []
    for key, want in wanted.items():
        kind = fields[key]  # a KeyError names a field the tick does not have
        if isinstance(kind, dict):
            sub = kind if want is True else want
            members.append((key, tick_struct(f"{name}_{key}",
                                             {k: True for k in sub} if want is True else sub,
                                             kind)))
        else:
            members.append((key, _KIND_TYPE[kind]))
    return msgspec.defstruct(name, members)


LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
"""foxglove.Log's levels (0 is unknown)."""

EVENT_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "Something that happened: start, stop, fault, safe-off, dropped records, "
    "and run-time changes at the tick they took effect (set_w, set_gait, stop_requested, "
    "start_requested, reset). Foxglove's Log schema (its Log panel shows these) plus kind, "
    "tick and data.",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                       "nsec": {"type": "integer"}},
                      "required": ["sec", "nsec"]},
        "level": {"type": "integer", "enum": [0, *LOG_LEVELS.values()],
                  "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
        "message": _STR,
        "name": _STR,
        "file": _STR,
        "line": {"type": "integer"},
        "kind": _STR,
        "tick": {"type": ["integer", "null"]},
        "data": {"type": "object", "description": "what replay needs of a run-time change: "
                 "{w} for set_w, {gait: profile} for set_gait; the outcome of a trial"},
    },
    "required": ["timestamp", "level", "message", "name", "kind"],
}


def event_body(kind: str, message: str, tick: int | None, level: str, t_ns: int,
               data: dict[str, Any] | None = None) -> dict[str, Any]:
    """One /runbot/events message (foxglove.Log plus kind, tick and data)."""
    body: dict[str, Any] = {
        "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
        "level": LOG_LEVELS.get(level, 0), "message": message, "name": "runbot",
        "file": "", "line": 0, "kind": kind, "tick": tick,
    }
    if data is not None:
        body["data"] = data
    return body


_JOINTS_DEG = {"type": "object", "properties": {j: {"type": "number"} for j in JOINTS}}

TRUTH_SCHEMA: dict[str, Any] = {
    "title": "runbot.SimTruth",
    "description": "The simulator's ground truth; never read by the controller.",
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "simulated time, s"},
        "x_m": {"type": "number", "description": "trunk position along the boom's path, m"},
        "z_m": {"type": "number", "description": "hip height, m"},
        "pitch_deg": {"type": "number", "description": "trunk pitch, positive front down"},
        "speed_mps": {"type": "number"},
        "track_pos_m": {"type": "number", "description": "distance along the track, m"},
        "part": {"type": "string", "description": "part of Table 1's track (I–IV)"},
        "section": {"type": "string", "description": "section (I, II, A–F, G)"},
        "slope_deg": {"type": "number"},
        "joints_deg": _JOINTS_DEG,
        "ubc_deg": {"type": "number"},
        "contact": _CONTACT,
        "fallen": {"type": "boolean"},
        "steps": {"type": "integer"},
    },
    "required": ["t_s", "x_m", "track_pos_m", "section", "contact", "fallen"],
}


_NUMBERS = {"type": "array", "items": {"type": "number"}}

IM_SCHEMA: dict[str, Any] = {
    "title": "runbot.IMWeights",
    "description": "The internal model's weights while it learns online (--learn-im), "
                   "every 250 ticks (loop.IM_LOG_TICKS): hidden[k] is one weight per input "
                   "then the bias, output one per hidden neuron then the bias (the IM "
                   "file's layout).",
    "type": "object",
    "properties": {
        "tick": {"type": "integer"},
        "hidden": {"type": "array", "items": _NUMBERS},
        "output": _NUMBERS,
    },
    "required": ["tick", "hidden", "output"],
}

TOPIC_SCHEMAS: dict[str, dict[str, Any]] = {
    TICK_TOPIC: TICK_SCHEMA, EVENT_TOPIC: EVENT_SCHEMA, TRUTH_TOPIC: TRUTH_SCHEMA,
    IM_TOPIC: IM_SCHEMA,
}
"""Every topic a runbot log (and the live view) carries, with its schema."""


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


def flat_metadata(value: Any) -> dict[str, str]:
    """A metadata record as a flat string map a viewer can show: one entry per leaf, keyed by
    its dotted path, each value JSON (so it reads back exactly); lists stay whole. A value
    that is not a mapping is the one entry ``value``."""
    if not isinstance(value, dict):
        return {"value": json.dumps(value)}
    out: dict[str, str] = {}

    def walk(node: dict[str, Any], prefix: str) -> None:
        for key, item in node.items():
            if isinstance(item, dict) and item and all("." not in str(k) for k in item):
                walk(item, f"{prefix}{key}.")
            else:
                out[f"{prefix}{key}"] = json.dumps(item)

    walk(value, "")
    return out


def unflatten_metadata(entries: dict[str, str]) -> Any:
    """The inverse of :func:`flat_metadata`; also reads the older layout, the whole value as
    JSON under ``json``. Nesting past :data:`~runbot_hw.json_limits.MAX_DEPTH`, by the keys'
    dotted paths and the values together, is a NestedTooDeep naming the key."""
    if set(entries) in ({"json"}, {"value"}):
        key, text = next(iter(entries.items()))
        check_depth(text, f"key '{key}'")
        return json.loads(text)
    out: dict[str, Any] = {}
    for key, text in entries.items():
        node = out
        *parents, leaf = key.split(".")
        if len(parents) >= MAX_DEPTH or depth_problem(text, MAX_DEPTH - len(parents)):
            raise NestedTooDeep(f"key '{key[:80]}': nested deeper than {MAX_DEPTH} levels "
                                "(its dotted path and its value together)")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = json.loads(text)
    return out
