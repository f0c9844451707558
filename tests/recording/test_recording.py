import json

from mcap.reader import make_reader

from firmware_io.mock import MockBoard
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
from runbot_hw.provenance import provenance
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import EVENT_TOPIC, TICK_TOPIC
from runbot_hw.recording.writer import Recorder


def record_run(pipeline, path, ticks=300):
    board = MockBoard(lockstep=True, noise_v=0.01, seed=2).open()
    records = []
    recorder = Recorder(path, {"config": {"w": pipeline.w}}, {"runbot.yaml": b"w: 0.05\n"})
    recorder.event("start", "test")
    loop = ControlLoop(board, pipeline, recorder, LockstepPacer(), max_ticks=ticks,
                       on_tick=lambda i, r: records.append(r))
    loop.run()
    recorder.close()
    return records


def test_round_trip_keeps_every_float(pipeline, tmp_path):
    path = tmp_path / "run.mcap"
    records = record_run(pipeline, path)
    log = read_log(path)
    assert log.complete and log.metadata["config"] == {"w": pipeline.w}
    ticks = log.topic(TICK_TOPIC)
    assert [t["tick"] for t in ticks] == list(range(300))
    for msg, rec in zip(ticks, records):
        assert msg["raw"]["analog_v"] == dict(rec.raw.analog)
        assert msg["a_im"] == rec.a_im and msg["n_ubc"] == rec.n_ubc
        assert msg["leg"]["motor_v"]["rknee"] == rec.leg.motor_v[3]
        assert msg["error"] == rec.a_as - rec.a_im
        assert set(msg["timing"]) == {"lateness_us", "read_us", "compute_us", "write_us",
                                      "record_us", "missed"}
    assert all(t["timing"]["record_us"] > 0 for t in ticks[1:])  # the previous tick's
    assert log.topic(EVENT_TOPIC)[0]["kind"] == "start"
    with path.open("rb") as f:
        reader = make_reader(f)
        assert [a.name for a in reader.iter_attachments()] == ["runbot.yaml"]
        schema = next(iter(reader.get_summary().schemas.values()))
        assert json.loads(schema.data)["type"] == "object"


def test_unfinished_file_is_read_by_linear_scan(pipeline, tmp_path):
    path = tmp_path / "run.mcap"
    record_run(pipeline, path, ticks=2000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])  # as if the process died mid-run
    log = read_log(cut)
    assert not log.complete
    ticks = log.topic(TICK_TOPIC)
    assert 0 < len(ticks) < 2000
    assert [t["tick"] for t in ticks] == list(range(len(ticks)))


def test_rotation_splits_into_finished_parts(pipeline, tmp_path):
    board = MockBoard(lockstep=True).open()
    recorder = Recorder(tmp_path / "run.mcap", {"config": {"w": 1}}, rotate_bytes=100_000)
    loop = ControlLoop(board, pipeline, recorder, LockstepPacer(), max_ticks=3000)
    loop.run()
    recorder.close()
    assert len(recorder.paths) >= 3
    assert recorder.paths[1].name == "run-001.mcap"
    seen = []
    for part in recorder.paths:
        log = read_log(part)
        assert log.complete and log.metadata["config"] == {"w": 1}
        seen += [t["tick"] for t in log.topic(TICK_TOPIC)]
    assert seen == list(range(3000))  # nothing lost or repeated across the parts


FULL_DISK_RUN = """
import json, sys
from pathlib import Path
from firmware_io.mock import MockBoard
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer
from runbot_hw.recording.writer import Recorder
from runbot_hw.daemon.control_socket import status_line

pipeline = build_pipeline(load_config(SHIPPED / "config" / "mock.yaml"))
board = MockBoard(lockstep=True, noise_v=0.05, seed=1).open()
recorder = Recorder(Path(sys.argv[1]) / "run.mcap", queue_size=100_000)
loop = ControlLoop(board, pipeline, recorder, LockstepPacer(), max_ticks=30_000)
result = loop.run()
status = loop.status()
recorder.close()
print(json.dumps({"ticks": result.ticks, "queue": recorder.dropped_queue,
                  "disk": recorder.dropped_disk, "written": recorder.written,
                  "line": status_line(status), "status_log": status["log"]}))
"""


def test_full_disk_drops_with_a_count_and_an_event_and_finishes_the_log(tmp_path):
    """A real full filesystem: a 1.25 MiB tmpfs mounted in a private user and mount namespace
    (no root needed, nothing left mounted). Skipped where the kernel forbids that."""
    import shutil
    import subprocess
    import sys

    import pytest

    if shutil.which("unshare") is None:
        pytest.skip("unshare(1) is not installed")
    disk = tmp_path / "disk"
    disk.mkdir()
    probe = subprocess.run(["unshare", "-Urm", "mount", "-t", "tmpfs", "-o", "size=1280k",
                            "tmpfs", str(disk)], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a user namespace: {probe.stderr.decode()}")
    script = tmp_path / "full.py"
    script.write_text(FULL_DISK_RUN)
    out = subprocess.run(
        ["unshare", "-Urm", "sh", "-c", f'mount -t tmpfs -o size=1280k tmpfs "{disk}" && '
         f'"{sys.executable}" "{script}" "{disk}" && cp "{disk}/run.mcap" "{tmp_path}/"'],
        capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["ticks"] == 30_000  # the loop never stopped or stalled on the disk
    assert report["queue"] == 0 and report["disk"] > 0
    assert "disk full" in report["status_log"]["problem"]
    assert "LOG: disk full" in report["line"]
    log = read_log(tmp_path / "run.mcap")
    assert log.complete  # the reserve took the events and the summary
    ticks = [t["tick"] for t in log.topic(TICK_TOPIC)]
    assert ticks == list(range(len(ticks))) and len(ticks) + report["disk"] == 30_000
    kinds = {e["kind"]: e for e in log.topic(EVENT_TOPIC)}
    assert kinds["disk_full"]["level"] == 4  # foxglove.Log ERROR
    assert f"{report['disk']} records dropped" in kinds["dropped"]["message"]


def test_every_part_of_a_run_carries_one_run_id_and_each_run_its_own(pipeline, tmp_path):
    parts = []
    for name in ("a.mcap", "b.mcap"):
        recorder = Recorder(tmp_path / name, {"config": {"w": 1}, "provenance": provenance()},
                            rotate_bytes=60_000)
        loop = ControlLoop(MockBoard(lockstep=True).open(), pipeline, recorder,
                           LockstepPacer(), max_ticks=1000 if name == "a.mcap" else 10)
        loop.run()
        recorder.close()
        parts.append([read_log(p, set()).metadata["provenance"] for p in recorder.paths])
    first, second = parts
    assert len(first) >= 2 and len({r["run_id"] for r in first}) == 1
    assert len(first[0]["run_id"]) == 32 and first[0]["created_utc"].endswith("+00:00")
    assert second[0]["run_id"] != first[0]["run_id"]


def test_an_offline_recorder_waits_instead_of_dropping(mock_records, tmp_path):
    records = mock_records(400)
    for block in (False, True):
        path = tmp_path / f"{block}.mcap"
        with Recorder(path, queue_size=4, block=block) as recorder:
            for i in range(4000):  # far faster than the writer encodes
                recorder.tick(i, records[i % 400], {})
        ticks = read_log(path, {TICK_TOPIC}, {TICK_TOPIC: bytes}).topic(TICK_TOPIC)
        assert (len(ticks) == 4000) == block and recorder.dropped == (0 if block else
                                                                      4000 - len(ticks))
