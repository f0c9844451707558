"""Offline replay: feed a log's raw samples through the stages again.

With the log's own settings (calibration, gait, IM weights and w, all stored in the log) the
outputs must come out bit for bit as logged: every stage boundary of every tick, and the
learned w and IM weights the loop logs; :func:`replay` reports the first tick and field that
differ. With other settings (``w``, IM weights) it shows what would have happened. The log is
streamed: memory does not grow with its length.
"""

from __future__ import annotations

import csv
import gc
import math
from collections.abc import Callable, Iterator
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
from runbot_hw.daemon.command_table import CommandRefused, check_rate, check_w
from runbot_hw.daemon.control_loop import IM_LOG_TICKS
from runbot_hw.errors import ConfigError, LogError
from runbot_hw.recording.reader import (
    MAX_RECORD_BYTES,
    LogContents,
    ScanState,
    can_prefetch,
    json_message,
    linear_messages,
    prefetched_messages,
    read_summary,
    require_complete,
)
from runbot_hw.recording.schemas import (
    EVENT_TOPIC,
    IM_TOPIC,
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


def start_pipeline(metadata: dict[str, Any], source: str, w: float | None = None,
                   im: IMWeights | None = None) -> Pipeline:
    """The pipeline a replay starts with: the log's, with ``w`` and ``im`` where given."""
    pipeline = pipeline_from_log(LogContents(metadata=metadata), source)
    if w is not None:
        pipeline = pipeline.with_w(w)
    if im is not None:
        pipeline = replace(pipeline, im=im)
    return pipeline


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
    "tick": True, "t_ns": True, "raw": True, "a_as": True, "a_im": True, "n_ubc": True,
})
"""The part of a tick message replay decodes: the raw sample it feeds the stages, and what a
plot draws of the logged run. Decoding only these fields skips the rest of the 2 KB message
without building it (the comparison is of the message's bytes, :func:`tick_difference`)."""


_decode_tick = msgspec.json.Decoder(LoggedTick).decode


def raw_sample(t: LoggedTick) -> RawSample:
    """The raw sample of a logged tick (JSON null back to NaN)."""
    raw = t.raw
    analog = {k: math.nan if v is None else v for k, v in raw.analog_v.items()}
    return RawSample(t_ns=t.t_ns, analog=analog, digital=raw.digital, seq=raw.seq)


TickSink = Callable[[int, TickRecord, Any, str], None]
"""Called for each replayed tick, in order: its index from 0, the replayed record, the logged
tick (:data:`LoggedTick`) and its track section (``""`` without ground truth). Each tick is
handed over and forgotten, so a caller that writes it out keeps memory flat."""

TIMING_END = b',"timing":{}}'
"""How a tick message with an empty ``timing`` ends: timing, the loop's own measurement and
the one field replay cannot reproduce, is the last key of every tick message."""


def first_difference(logged: Any, again: Any, where: str = "") -> str | None:
    """The first field of a tick message (or of any JSON-like mapping: two calibrations)
    that differs, as 'a.b: logged → replayed', leaf by leaf in the message's order; None when
    every field the log holds is the same. A top-level ``timing`` is not compared; a field the
    log lacks (an older log) is passed over.

    Leaves are compared as their JSON bytes, which tells −0.0 from 0.0 where == would not."""
    if isinstance(again, dict) and isinstance(logged, dict):
        for key, value in again.items():
            if key in logged and not (where == "" and key == "timing"):
                found = first_difference(logged[key], value, f"{where}{key}.")
                if found:
                    return found
        return None
    if isinstance(again, list) and isinstance(logged, list) and len(again) == len(logged):
        for i, (old, new) in enumerate(zip(logged, again)):
            found = first_difference(old, new, f"{where}{i}.")
            if found:
                return found
        return None
    if orjson.dumps(logged) != orjson.dumps(again):
        return f"{where[:-1] or 'value'}: {logged!r} → {again!r}"
    return None


def tick_difference(data: bytes, tick: int, record: TickRecord) -> str | None:
    """Where a logged tick message (``data``) and the replayed record differ: every stage
    boundary of the tick (everything but its timing), or None. The common case, equal, is one
    comparison of bytes: the replayed message as the recorder writes it."""
    again = orjson.dumps(tick_message(tick, record, {}), option=orjson.OPT_SERIALIZE_NUMPY)
    head = len(again) - len(TIMING_END) + len(b',"timing":')
    if data[:head] == again[:head]:
        return None
    try:
        logged = orjson.loads(data)
    except orjson.JSONDecodeError as exc:
        return f"the logged message is not JSON: {exc}"
    return first_difference(logged, orjson.loads(again))


class EventCheck:
    """The records a replay reproduces besides the ticks, held against the logged ones: a
    learned w (event ``w``) and the learned IM weights (``/runbot/im``). The loop writes them
    right after their tick's message, so each must be matched before the next tick's."""

    def __init__(self) -> None:
        self.expected: list[tuple[str, int, bytes]] = []
        self.first: tuple[int, str] | None = None

    def _differ(self, tick: int, what: str) -> None:
        if self.first is None:
            self.first = (tick, what)

    def replayed(self, what: str, tick: int, body: bytes) -> None:
        self.expected.append((what, tick, body))

    def logged(self, what: str, tick: int, body: bytes) -> None:
        found = next((i for i, e in enumerate(self.expected) if e[:2] == (what, tick)), None)
        if found is not None:
            _, _, again = self.expected.pop(found)
            if again != body:
                self._differ(tick, f"{what}: {body.decode(errors='replace')[:200]} → "
                                   f"{again.decode(errors='replace')[:200]}")
        else:
            self._differ(tick, f"{what}: logged, not replayed")

    def next_tick(self) -> None:
        """A new tick message: whatever is still expected was never logged."""
        for what, tick, _ in self.expected:
            self._differ(tick, f"{what}: replayed, not in the log")
        self.expected.clear()


@dataclass
class ReplayResult:
    records: list[TickRecord]
    """Every replayed record (only with ``keep=True``; else empty)."""
    ticks: int
    first_diff_tick: int | None = None
    first_diff: str | None = None
    sections: list[str] = field(default_factory=list)
    last: TickRecord | None = None

    @property
    def identical(self) -> bool:
        return self.first_diff_tick is None

    def differ(self, tick: int, what: str) -> None:
        if self.first_diff_tick is None:
            self.first_diff_tick, self.first_diff = tick, what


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
    with_truth: bool = False, prefetch: bool | None = None, sink: TickSink | None = None,
    keep: bool = True, limit: int = MAX_RECORD_BYTES,
) -> tuple[ReplayResult, Pipeline, LogContents]:
    """Replay a log; ``with_truth`` also reads the simulator's track sections (for plots).

    The log is read as a stream, in file order: each tick goes to ``sink`` as it is
    replayed. ``keep`` also keeps every record, logged tick and section in the result (for
    a caller that wants them all; memory then grows with the log). The result names the
    first tick and field where anything the replay reproduces (every stage boundary of each
    tick, a learned w, learned IM weights) differs from the log.

    ``prefetch`` parses a finished log in a forked reader process while this one computes;
    by default it does so when this process runs a single thread (forking is unsafe else).
    """
    with _collector_paused():
        replayer = _Replayer(path, w, im, sink, keep)
        topics = {TICK_TOPIC, EVENT_TOPIC, IM_TOPIC} | ({TRUTH_TOPIC} if with_truth else set())
        metadata, stream, state = _stream(
            path, topics, can_prefetch() if prefetch is None else prefetch, limit)
        replayer.metadata = metadata
        for topic, data in stream:
            replayer.message(topic, data)
        if state is not None:
            require_complete(state, path)
        return replayer.finish()


def _stream(path: Path, topics: set[str], prefetch: bool, limit: int
            ) -> tuple[dict[str, Any], Iterator[tuple[str, bytes]], ScanState | None]:
    """The log's metadata (filled as the stream goes, before its first message), a stream
    of its (topic, data) in file order, and the scan's state to check at its end (None: the
    reader process checks and raises)."""
    summary = read_summary(path, limit) if prefetch else None
    if summary is not None:
        return summary[0], prefetched_messages(path, topics, limit=limit), None
    metadata: dict[str, Any] = {}
    state = ScanState(limit=limit)
    return metadata, linear_messages(path, topics, metadata, state), state


RUNTIME_EVENTS = ("set_w", "set_gait", "set_im_rate", "reset")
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
        elif kind == "set_im_rate" and pipeline.im_learning is not None:
            rate = check_rate(data["im_rate"])
            pipeline = replace(pipeline, im_learning=replace(pipeline.im_learning, rate=rate))
        elif kind == "reset":
            state = pipeline.initial_state()
    except (KeyError, TypeError, ValueError, ConfigError, CommandRefused) as exc:
        raise LogError(f"{source}: event {kind!r} at tick {event.get('tick')} cannot be "
                       f"replayed: {exc}") from None
    return pipeline, state


class _Replayer:
    """One replay, message by message in file order."""

    def __init__(self, path: Path, w: float | None, im: IMWeights | None,
                 sink: TickSink | None, keep: bool) -> None:
        self.path, self.source, self.w, self.im = path, str(path), w, im
        self.sink, self.keep = sink, keep
        self.metadata: dict[str, Any] = {}
        self.pipeline: Pipeline | None = None
        self.state: Any = None
        self.result = ReplayResult(records=[], ticks=0)
        self.ticks: list[Any] = []
        self.pending: list[dict[str, Any]] = []
        self.waiting: tuple[int, TickRecord, Any] | None = None
        self.events = EventCheck()
        self.truths = 0

    def message(self, topic: str, data: bytes) -> None:
        if topic == TICK_TOPIC:
            self.tick(data)
        elif topic == EVENT_TOPIC:
            self.event(data)
        elif topic == IM_TOPIC:
            body = self._json(data, "/runbot/im message")
            tick = body.get("tick") if isinstance(body, dict) else None
            self.events.logged("learned IM weights", tick if isinstance(tick, int) else -1,
                               data)
        elif topic == TRUTH_TOPIC:
            self.truth(data)

    def _json(self, data: bytes, what: str) -> Any:
        try:
            return json_message(data)
        except ValueError as exc:
            raise LogError(f"{self.path}: {what} is not JSON: {exc}") from None

    def event(self, data: bytes) -> None:
        event = self._json(data, "an event")
        if not isinstance(event, dict):
            raise LogError(f"{self.path}: an event is not a JSON object: {data[:80]!r}")
        tick = event.get("tick")
        if not isinstance(tick, int) or isinstance(tick, bool):
            return
        if event.get("kind") in RUNTIME_EVENTS:
            self.pending.append(event)
        elif event.get("kind") == "w":
            self.events.logged("learned w", tick, _w_body(event.get("data")))

    def truth(self, data: bytes) -> None:
        body = self._json(data, "a /sim/truth message")
        section = body.get("section", "") if isinstance(body, dict) else ""
        self.truths += 1
        if self.waiting is not None:
            self._hand_over(*self.waiting, str(section))
            self.waiting = None

    def _start(self) -> None:
        pipeline = start_pipeline(self.metadata, self.source, self.w, self.im)
        self.pipeline, self.state = pipeline, pipeline.initial_state()

    def tick(self, data: bytes) -> None:
        if self.pipeline is None:
            self._start()
        try:
            logged = _decode_tick(data)
        except msgspec.MsgspecError as exc:
            raise LogError(f"{self.path}: tick message {self.result.ticks} is not a runbot "
                           f"tick: {exc}") from None
        self.events.next_tick()
        if self.waiting is not None:  # its ground truth never came
            self._hand_over(*self.waiting, "")
        assert self.pipeline is not None
        while self.pending and self.pending[0]["tick"] <= logged.tick:
            self.pipeline, self.state = _apply_event(self.pending.pop(0), self.pipeline,
                                                     self.state, self.source,
                                                     keep_w=self.w is not None)
        before = self.state
        record, self.state = self.pipeline.step(raw_sample(logged), before)
        self._expect(logged.tick, before, self.state)
        if self.result.first_diff_tick is None:
            diff = tick_difference(data, logged.tick, record)
            if diff:
                self.result.differ(logged.tick, diff)
        index = self.result.ticks
        self.result.ticks += 1
        self.result.last = record
        self.waiting = (index, record, logged)

    def _expect(self, tick: int, before: Any, after: Any) -> None:
        """What the loop would have logged after this tick: a learned w, learned weights."""
        if after.w != before.w and after.w is not None:
            self.events.replayed("learned w", tick, _w_body({"w": after.w}))
        learned = after.im.weights
        if learned is not None and tick % IM_LOG_TICKS == 0:
            self.events.replayed("learned IM weights", tick, orjson.dumps(
                {"tick": tick, "hidden": learned.hidden, "output": learned.output},
                option=orjson.OPT_SERIALIZE_NUMPY))

    def _hand_over(self, index: int, record: TickRecord, logged: Any, section: str) -> None:
        if self.sink is not None:
            self.sink(index, record, logged, section)
        if self.keep:
            self.result.records.append(record)
            self.ticks.append(logged)
            self.result.sections.append(section)

    def finish(self) -> tuple[ReplayResult, Pipeline, LogContents]:
        if self.waiting is not None:
            self._hand_over(*self.waiting, "")
            self.waiting = None
        self.events.next_tick()
        if self.pipeline is None:
            raise LogError(f"{self.path}: no {TICK_TOPIC} messages to replay")
        if self.events.first is not None:
            tick, what = self.events.first
            if self.result.first_diff_tick is None or tick < self.result.first_diff_tick:
                self.result.first_diff_tick, self.result.first_diff = tick, what
        log = LogContents(metadata=self.metadata)
        if self.keep:
            log.messages[TICK_TOPIC] = self.ticks
        if not self.truths:
            self.result.sections = []
        return self.result, self.pipeline, log


def _w_body(data: Any) -> bytes:
    """A learned w's event data as compared: its JSON bytes (exact, −0.0 included)."""
    w = data.get("w") if isinstance(data, dict) else None
    return orjson.dumps(w)


class CsvTicks:
    """``replay --csv``: one row per replayed tick in a tick window, written as it comes."""

    COLUMNS = ("tick", "t_s", "a_as", "a_im", "error", "n_ubc", "ubc_deg",
               *(f"motor_v_{j}" for j in JOINTS), "section")

    def __init__(self, path: Path, rate_hz: float, window: tuple[int, int | None]) -> None:
        self._file = path.open("x", newline="", encoding="utf-8")
        self._out = csv.writer(self._file)
        self._out.writerow(self.COLUMNS)
        self.rate_hz, (self.lo, self.hi) = rate_hz, window

    def __call__(self, i: int, r: TickRecord, _logged: Any, section: str) -> None:
        if i >= self.lo and (self.hi is None or i < self.hi):
            self._out.writerow([i, i / self.rate_hz, r.a_as, r.a_im, r.a_as - r.a_im,
                                r.n_ubc, r.ubc_deg, *r.leg.motor_v, section])

    def close(self) -> None:
        self._file.close()
