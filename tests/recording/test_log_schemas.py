"""Logs that describe themselves: every message of the golden log and of fresh mock and sim
logs validates against its own channel's schema, metadata are flat string maps, and no Python
repr reaches a log or a written YAML file."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from mcap.reader import make_reader
from project import PROJECT_ROOT

from runbot_hw.cli import main
from runbot_hw.config.run_config import load_config
from runbot_hw.experiment.trial import run_trial

jsonschema = pytest.importorskip("jsonschema")
GOLDEN = PROJECT_ROOT / "tests" / "data" / "golden-sim-track1.mcap"
REPR = re.compile(r"\{'|': |\bNone\b|\bTrue\b|\bFalse\b")


@pytest.fixture(scope="module")
def fresh_logs(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("schemas")
    assert main(["run", "--config", "mock", "--duration", "1", "--no-socket",
                 "--log-dir", str(folder)]) == 0
    sim = run_trial(load_config().replace(log_dir=folder), track="1", seed=2, duration_s=2.0)
    assert sim.log is not None
    return [*folder.glob("run-*.mcap"), sim.log]


def validate_file(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        validators: dict[int, object] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.id not in validators:
                assert schema is not None and schema.encoding == "jsonschema", channel.topic
                spec = json.loads(schema.data)
                jsonschema.validators.validator_for(spec).check_schema(spec)
                validators[channel.id] = jsonschema.validators.validator_for(spec)(spec)
            validators[channel.id].validate(json.loads(message.data))  # type: ignore[attr-defined]
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_every_message_of_the_golden_log_fits_its_schema():
    counts = validate_file(GOLDEN)
    assert counts["/runbot/tick"] == 300 and counts["/sim/truth"] == 300


def test_every_message_of_fresh_logs_fits_its_complete_schema(fresh_logs):
    for path in fresh_logs:
        counts = validate_file(path)
        assert counts["/runbot/tick"] > 200 and counts["/runbot/events"] >= 2
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        assert "foxglove.Log" in schemas  # Foxglove's Log panel shows the events
        truth = schemas["runbot.SimTruth"]
        assert {"x_m", "section", "contact", "fallen"} <= set(truth["properties"])
        contact = schemas["runbot.Tick"]["properties"]["sensors"]["properties"]["contact"]
        assert contact["properties"]["left"] == {"type": "boolean"}


def test_metadata_are_flat_string_maps_and_no_python_repr(fresh_logs, tmp_path):
    for path in fresh_logs:
        with path.open("rb") as f:
            reader = make_reader(f)
            for meta in reader.iter_metadata():
                assert "json" not in meta.metadata, meta.name
                assert all(isinstance(v, str) for v in meta.metadata.values())
                for key, value in meta.metadata.items():
                    json.loads(value)  # each entry is a JSON value a viewer can show
                    assert not REPR.search(value.replace('": ', '":')), (meta.name, key)
            for _, _channel, message in reader.iter_messages(topics=["/runbot/events"]):
                event = json.loads(message.data)
                assert not REPR.search(event["message"]), event
    out = tmp_path / "c.yaml"
    assert main(["calibrate", "--board", "sim://?jig=1", "--auto", "-o", str(out)]) == 0
    assert not REPR.search(out.read_text().replace(": ", ":")), out.read_text()


def test_flat_metadata_round_trips_exactly():
    from runbot_hw.recording.schemas import flat_metadata, unflatten_metadata

    value = {"a": {"b": 0.1 + 0.2, "c": [1, 2.5, None]}, "d": "x", "e": {}, "f": None}
    flat = flat_metadata(value)
    assert flat["a.b"] == "0.30000000000000004" and flat["a.c"] == "[1, 2.5, null]"
    assert unflatten_metadata(flat) == value
    assert unflatten_metadata(flat_metadata([1, 2])) == [1, 2]
    assert unflatten_metadata({"json": '{"old": 1}'}) == {"old": 1}  # logs before the change


def test_the_tick_encoder_writes_exactly_the_one_definition(pipeline):
    """tick_message is hand-written for speed; it must produce TICK_FIELDS, no more, no less,
    with each leaf of its declared kind (the schema and the decoders derive from it)."""
    from firmware_io.mock import MockBoard
    from runbot_hw.recording.schemas import TICK_FIELDS, tick_message

    board = MockBoard(lockstep=True).open()
    record, _ = pipeline.step(board.read(), pipeline.initial_state())
    message = tick_message(0, record, {"lateness_us": 1.0, "read_us": 1.0, "compute_us": 1.0,
                                       "write_us": 1.0, "record_us": 0.0, "missed": 0})
    kinds = {"int": lambda v: isinstance(v, int) and not isinstance(v, bool),
             "num": lambda v: isinstance(v, float | int) and not isinstance(v, bool),
             "joints": lambda v: set(v) == {"lhip", "lknee", "rhip", "rknee"},
             "volts": lambda v: isinstance(v, dict) and v,
             "flags": lambda v: set(v) == {"left", "right"}
             and all(isinstance(x, bool) for x in v.values()),
             "sides": lambda v: set(v) == {"left", "right"},
             "nums": lambda v: isinstance(v, list) and len(v) == 12}

    def check(value, fields, path=""):
        assert set(value) == set(fields), path
        for key, kind in fields.items():
            if isinstance(kind, dict):
                check(value[key], kind, f"{path}.{key}")
            else:
                assert kinds[kind](value[key]), f"{path}.{key}: {value[key]!r} is not {kind}"

    check(message, TICK_FIELDS)
