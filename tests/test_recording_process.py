"""The log written by a child process (recording.sink): the same messages as the in-process
recorder, a finished file when the parent is killed, and one-line errors."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from firmware_io.mock import MockBoard
from runbot_hw.errors import LogError
from runbot_hw.loop import ControlLoop, LockstepPacer
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import (
    EVENT_TOPIC,
    IM_TOPIC,
    TICK_TOPIC,
    TRUTH_TOPIC,
)
from runbot_hw.recording.sink import ProcessRecorder
from runbot_hw.recording.writer import Recorder


def records(pipeline, ticks=400):
    board = MockBoard(lockstep=True, noise_v=0.01, seed=2).open()
    out = []
    ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=ticks,
                on_tick=lambda i, r: out.append(r)).run()
    return out


def feed(recorder, recs):
    """Every tick with its ground truth; after the first a pause until the writer process has
    the layouts of both topics and packs the rest; some records then have another shape."""
    recorder.event("start", "test", data={"w": 0.05})
    for i, rec in enumerate(recs):
        if i == 1 and isinstance(recorder, ProcessRecorder):
            deadline = time.monotonic() + 30
            while not {TICK_TOPIC, TRUTH_TOPIC} <= recorder._layouts.keys() \
                    and time.monotonic() < deadline:
                time.sleep(0.01)
        timing = {"lateness_us": 1.0, "read_us": 2.0, "compute_us": 3.0, "write_us": 4.0,
                  "record_us": 5.0, "missed": 0}
        truth = {"x_m": np.float64(0.001 * i), "fallen": False, "section": "I"}
        if i % 50 == 20:
            timing["missed"] = 0.5  # a float where the layout has an int
            truth["section"] = "a section name too long for a layout's string"
        if i % 50 == 30:
            truth["extra"] = [1, 2]  # a key the layout does not have
            rec = rec._replace(raw=dataclasses.replace(rec.raw, analog={**rec.raw.analog,
                                                                         "aux": 1.25}))
        if i % 50 == 40:
            truth["fallen"] = 1  # not a bool
            truth["x_m"] = None
        recorder.tick(i, rec, timing)
        recorder.truth(i, rec.raw.t_ns, truth)
    recorder.im(len(recs), 0, ((0.5, -0.25),), (1.0, float("nan")))
    recorder.close()


def test_the_writer_process_writes_what_the_thread_writes(pipeline, tmp_path):
    recs = records(pipeline)
    feed(Recorder(tmp_path / "thread.mcap", {"config": {"w": 0.05}}, {"a.yaml": b"w: 1\n"}),
         recs)
    child = ProcessRecorder(tmp_path / "process.mcap", {"config": {"w": 0.05}},
                            {"a.yaml": b"w: 1\n"})
    feed(child, recs)
    assert child.written == 2 * len(recs) + 2 and child.dropped == 0
    # Pickled: the tick and truth before the pause, the event, the IM and the 5 records of
    # another shape in every 50 ticks; the rest were packed.
    assert child.unpacked == 2 + 1 + 1 + 5 * len(recs) // 50
    a, b = read_log(tmp_path / "thread.mcap"), read_log(tmp_path / "process.mcap")
    assert b.complete and b.metadata == a.metadata
    for topic in (TICK_TOPIC, TRUTH_TOPIC, IM_TOPIC):
        assert b.topic(topic) == a.topic(topic), topic
    assert [e["data"] for e in b.topic(EVENT_TOPIC)] == [e["data"] for e in a.topic(EVENT_TOPIC)]
    assert b.topic(TRUTH_TOPIC)[3]["x_m"] == 0.003  # a numpy number, written as a number


KILLED = """
import os, signal, sys
from pathlib import Path
from firmware_io.mock import MockBoard
from runbot_hw.config import SHIPPED, load_config
from runbot_hw.loop import ControlLoop, LockstepPacer
from runbot_hw.recording.sink import ProcessRecorder
from runbot_hw.session import build_pipeline

pipeline = build_pipeline(load_config(SHIPPED / "config" / "mock.yaml"))
recorder = ProcessRecorder(Path(sys.argv[1]), queue_size=100_000)
recorder.event("start", "killed")
ControlLoop(MockBoard(lockstep=True).open(), pipeline, recorder, LockstepPacer(),
            max_ticks=2000).run()
import time
deadline = time.monotonic() + 60
while (recorder._pending or recorder._early is not None) and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(0.2)  # the last batch's send; what is in the socket outlives this process
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_parent_still_leaves_a_finished_log(tmp_path):
    script = tmp_path / "killed.py"
    script.write_text(KILLED)
    path = tmp_path / "run.mcap"
    run = subprocess.run([sys.executable, str(script), str(path)], capture_output=True,
                         timeout=120)
    assert run.returncode == -signal.SIGKILL
    for _ in range(100):  # the child finishes on its own, after its parent is gone
        log = read_log(path)
        if log.complete:
            break
        import time

        time.sleep(0.1)
    assert log.complete
    assert [t["tick"] for t in log.topic(TICK_TOPIC)] == list(range(2000))


def test_a_log_that_cannot_be_created_is_one_line_naming_it(tmp_path):
    missing = tmp_path / "no" / "such" / "run.mcap"
    with pytest.raises(LogError, match="does not exist") as error:
        ProcessRecorder(missing)
    assert str(missing) in str(error.value) and "\n" not in str(error.value)


def test_a_writer_process_that_dies_is_reported_at_close(pipeline, tmp_path):
    import time

    recs = records(pipeline, 300)
    recorder = ProcessRecorder(tmp_path / "run.mcap")
    for i, rec in enumerate(recs[:100]):
        recorder.tick(i, rec, {})
    deadline = time.monotonic() + 30
    while recorder.written < 100 and time.monotonic() < deadline:  # the child's status
        recorder.truth(0, 0, {})
        time.sleep(0.05)
    assert recorder.written >= 100
    os.kill(recorder._process.pid, signal.SIGKILL)
    recorder._process.wait()
    for i, rec in enumerate(recs[100:], 100):
        recorder.tick(i, rec, {})
    with pytest.raises(LogError, match="log recover") as error:
        recorder.close()
    assert "run.mcap" in str(error.value) and "\n" not in str(error.value)


def test_a_writer_process_that_never_starts_is_reported_at_close(tmp_path):
    recorder = ProcessRecorder(tmp_path / "run.mcap")
    os.kill(recorder._process.pid, signal.SIGKILL)
    with pytest.raises(LogError, match=r"run\.mcap: the log writer process did not start"):
        recorder.close()


def test_a_stalled_writer_process_costs_drops_never_a_wait(pipeline, tmp_path):
    """The child stopped (SIGSTOP): the socket fills, then the queue; the caller's puts still
    return at once, the drops are counted and the log says so."""
    import time

    recs = records(pipeline, 50)
    recorder = ProcessRecorder(tmp_path / "run.mcap", queue_size=100)
    recorder.event("start", "stall")
    deadline = time.monotonic() + 30
    while recorder.written < 1 and time.monotonic() < deadline:
        recorder.truth(0, 0, {})
        time.sleep(0.05)
    import threading

    os.kill(recorder._process.pid, signal.SIGSTOP)
    puts = threading.Thread(target=lambda: [recorder.tick(i, recs[i % 50], {})
                                            for i in range(5000)])
    puts.start()
    puts.join(30.0)  # a put that waited would wait as long as the child stays stopped
    finished = not puts.is_alive()
    os.kill(recorder._process.pid, signal.SIGCONT)
    puts.join()
    assert finished
    assert recorder.dropped_queue > 1000
    recorder.close()
    log = read_log(tmp_path / "run.mcap")
    assert log.complete and len(log.topic(TICK_TOPIC)) + recorder.dropped_queue == 5000
    dropped = [e for e in log.topic(EVENT_TOPIC) if e["kind"] == "dropped"]
    assert dropped and str(recorder.dropped_queue) in dropped[0]["message"]


def test_a_record_that_cannot_be_pickled_is_dropped_counted_and_said(tmp_path):
    recorder = ProcessRecorder(tmp_path / "run.mcap")
    recorder.event("start", "test")
    recorder.event("odd", "data no pickle can carry", data={"f": lambda: None})
    recorder.event("stop", "test")
    recorder.close()
    assert recorder.dropped == 1 and "cannot be logged" in (recorder.problem or "")
    log = read_log(tmp_path / "run.mcap")
    assert log.complete
    events = log.topic(EVENT_TOPIC)
    assert [e["kind"] for e in events] == ["start", "dropped", "stop"]
    assert "/runbot/events record cannot be logged" in events[1]["message"]
