"""Fixed binary layouts (recording.packing): a record of the layout's shape comes back equal,
with its types; any other shape packs to None, never to something changed."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
import pytest

from firmware_io.mock import MockBoard
from runbot_hw.loop import ControlLoop, LockstepPacer
from runbot_hw.recording.packing import STR_BYTES, Layout, spec_of


class Pair(NamedTuple):
    a: float
    b: tuple[bool, bool]


@dataclasses.dataclass(frozen=True, slots=True)
class Sample:
    t_ns: int
    values: dict[str, float]
    label: str = "I"


def put(record, i, value):
    """``record`` with item ``i`` replaced."""
    return (*record[:i], value, *record[i + 1:])


SAMPLE = ("/topic", 12, -3, Pair(0.5, (True, False)), Sample(7, {"x": 1.5, "y": -0.0}),
          [1.25, None, "GG"], {"k": {"deep": 2}}, ())


def test_a_record_comes_back_equal_with_its_types():
    layout = Layout(spec_of(SAMPLE), tag=9)
    data = layout.pack(SAMPLE)
    assert data is not None and len(data) == layout.size and data[0] == 9
    back = layout.unpack(b"xx" + data, 2)
    assert back == SAMPLE
    assert type(back[3]) is Pair and type(back[4]) is Sample and type(back[5]) is list
    assert type(back[1]) is int and type(back[3].b[0]) is bool
    other = put(SAMPLE, 3, Pair(-math.inf, (False, True)))
    assert layout.unpack(layout.pack(other)) == other


def test_floats_survive_bit_for_bit_nan_included():
    layout = Layout(spec_of((1.0,)))
    for x in (0.1, -0.0, 5e-324, 1.7976931348623157e308, math.inf):
        (y,) = layout.unpack(layout.pack((x,)))
        assert y == x and math.copysign(1, y) == math.copysign(1, x)
    (y,) = layout.unpack(layout.pack((math.nan,)))
    assert math.isnan(y)


@pytest.mark.parametrize("change", [
    lambda r: put(r, 1, 12.5),  # a float where an int was
    lambda r: put(r, 1, True),  # a bool where an int was
    lambda r: put(r, 3, Pair(0.5, (1, False))),  # an int where a bool was
    lambda r: put(r, 3, Pair(0.5, (True,))),  # a shorter tuple
    lambda r: put(r, 3, (0.5, (True, False))),  # a plain tuple for a named one
    lambda r: put(r, 4, Sample(7, {"x": 1.5})),  # a key fewer
    lambda r: put(r, 4, Sample(7, {"x": 1.5, "z": 0.0})),  # another key
    lambda r: put(r, 4, Sample(7, {"x": 1.5, "y": 0.0, "z": 0.0})),  # a key more
    lambda r: put(r, 4, Sample(7, {"x": 1.5, "y": 0.0}, "é" * STR_BYTES)),  # too long
    lambda r: put(r, 5, [1.25, 0.0, "GG"]),  # a number where None was
    lambda r: put(r, 5, (1.25, None, "GG")),  # a tuple where a list was
    lambda r: put(r, 5, [1.25, None, 3]),  # an int where a string was
    lambda r: put(r, 6, {"k": {"deep": "2"}}),
    lambda r: put(r, 7, (1,)),  # a longer tuple
    lambda r: (*r, 1),
    lambda r: put(r, 1, 2**63),  # an int that does not fit 64 bits
])
def test_another_shape_packs_to_none(change):
    assert Layout(spec_of(SAMPLE)).pack(change(SAMPLE)) is None


def test_numbers_in_a_float_slot_come_back_as_floats():
    layout = Layout(spec_of((0.0, 0.0)))
    assert layout.unpack(layout.pack((3, np.float64(0.25)))) == (3.0, 0.25)


@dataclasses.dataclass
class KeywordOnly:
    a: float
    b: float = dataclasses.field(default=0.0, kw_only=True)


@pytest.mark.parametrize("value", [
    object(), np.int64(3), b"bytes", {1: 2.0}, ("x" * (STR_BYTES + 1),), {"a": [object()]},
    KeywordOnly(1.0)])
def test_what_has_no_layout_is_said(value):
    assert spec_of(value) is None


def test_every_record_of_a_run_packs_and_comes_back_equal(pipeline):
    board = MockBoard(lockstep=True, noise_v=0.01, seed=3).open()
    out = []
    ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=200,
                on_tick=lambda i, r: out.append(r)).run()
    layout = Layout(spec_of(out[0]))
    for record in out:
        assert layout.unpack(layout.pack(record)) == record


# -- views: a function of the record compiled to a function of the bytes -------------------

RECORD = (1.5, -2.0, 7, "abc", Pair(0.25, (True, False)))


@pytest.mark.parametrize("fn", [
    lambda r: {"d": r[0] - r[1], "n": -r[0], "s": 2 * r[1] + 1, "q": r[2] / 4},
    lambda r: [r[3], dict(zip(("x", "y"), r[4].b)), list(r[4]), (r[2],)],
    lambda r: {"const": [None, True, 3, "k", 0.5], "pair": tuple(r[4])},
])
def test_a_view_is_the_function_of_the_unpacked_record(fn):
    layout = Layout(spec_of(RECORD), tag=4)
    view = layout.view(fn, layout.pack(RECORD))
    assert view is not None
    for record in (RECORD, (math.nan, math.inf, -3, "", Pair(-0.0, (False, False)))):
        data = b"??" + layout.pack(record)
        assert repr(view(data, 2)) == repr(fn(layout.unpack(data, 2)))


@pytest.mark.parametrize("fn", [
    lambda r: r[0] if r[0] > 0 else 0.0,                  # a comparison
    lambda r: {"x": r[0]} if r[4].b[0] else {},           # truth
    lambda r: f"{r[0]:.2f}",                              # formatting
    lambda r: {r[3]: 1},                                  # a value as a key
    lambda r: math.isnan(r[0]),                           # a conversion
    lambda r: r[3].upper(),                               # a method of a value
    lambda r: abs(r[1]),
    lambda r: [math.nan, r[0]],                           # a constant no literal says
    lambda r: "float" if type(r[0]) is float else "?",    # caught by the sample check
    lambda r: r[4],                                       # a named tuple: no literal
])
def test_a_function_that_reads_a_value_gets_no_view(fn):
    layout = Layout(spec_of(RECORD))
    assert layout.view(fn, layout.pack(RECORD)) is None


def test_the_writer_process_compiles_the_tick_message_and_reads_every_record(pipeline):
    """The child's FrameReader: a packed tick and ground-truth record become the very message
    the writer thread would write (tick_message), through a generated view."""
    from runbot_hw.recording.schemas import TICK_TOPIC, TRUTH_TOPIC
    from runbot_hw.recording.sink import FrameReader, _pickled
    from runbot_hw.recording.writer import topic_message

    board = MockBoard(lockstep=True, noise_v=0.01, seed=3).open()
    items = []
    ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=120,
                on_tick=lambda i, r: items.extend([
                    (TICK_TOPIC, i, r.raw.t_ns, i, r, {"lateness_us": 1.0 * i, "late": i > 9}),
                    (TRUTH_TOPIC, i, r.raw.t_ns, i, {"x_m": 0.01 * i, "section": "I"}, None)])
                ).run()
    items[4] = (*items[4][:4], items[4][4]._replace(a_im=math.nan), items[4][5])
    layouts = {topic: Layout(spec_of(items[k]), tag=k + 1)
               for k, topic in enumerate((TICK_TOPIC, TRUTH_TOPIC))}
    frame = b"".join(_pickled(("layout", layout.tag, layout.spec, topic))
                     for topic, layout in layouts.items())
    frame += b"".join(layouts[item[0]].pack(item) for item in items)
    reader = FrameReader()
    messages = reader.messages(frame)
    assert reader.compiled == 2
    assert repr(messages) == repr([topic_message(item[0])(item) for item in items])
