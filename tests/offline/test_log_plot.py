"""``runbot log plot``: a log drawn as the layout's panels, from a real simulated walk; a
window, an unfinished log, and a file with none of the panels' topics."""

from __future__ import annotations

import pytest

from runbot_hw.cli import main
from runbot_hw.offline.log_plot import collect
from runbot_hw.recording.panels import PANELS

PNG = b"\x89PNG\r\n\x1a\n"


def test_every_panel_has_its_lines_from_a_simulated_walk(simulated_walk):
    traces, state = collect(simulated_walk)
    assert state.problem is None
    for panel in PANELS:
        for s in panel.series:
            assert len(traces.v[s.path]) == len(traces.t[s.path]) == 500, s.path
    angles = traces.v["/runbot/tick.sensors.angles_deg.lhip"]
    assert max(angles) - min(angles) > 10  # the hip swings
    t = traces.t["/runbot/tick.a_as"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.996)


def test_a_long_log_is_thinned_to_the_point_budget(simulated_walk, monkeypatch):
    import runbot_hw.offline.log_plot as log_plot

    monkeypatch.setattr(log_plot, "MAX_POINTS", 100)  # 500 ticks: every 5th
    traces, _ = collect(simulated_walk)
    t = traces.t["/runbot/tick.a_as"]
    assert len(t) == 100 and t[1] - t[0] == pytest.approx(5 / 250)
    events = collect(simulated_walk)[0].events
    assert [k for _t, k, _m in events] == ["outcome"]  # events are not thinned; routine ones
    # (start, stop, safe-off) are not marked


def test_the_window_and_the_png(simulated_walk, tmp_path, capsys):
    out = tmp_path / "walk.png"
    assert main(["log", "plot", str(simulated_walk), "-o", str(out), "--from", "0.5",
                 "--to", "1.5"]) == 0
    assert out.read_bytes().startswith(PNG) and "plot:" in capsys.readouterr().out
    import json

    import PIL.Image

    record = json.loads(PIL.Image.open(out).text["Provenance"])
    assert record["files"]["log"]["path"] == str(simulated_walk)
    assert record["command"].startswith("runbot log plot")
    traces, _ = collect(simulated_walk, 0.5, 1.5)
    t = traces.t["/runbot/tick.a_as"]
    assert len(t) == 250 and t[0] == pytest.approx(0.5)  # times count from the log's start


def test_an_unfinished_log_is_drawn_as_far_as_it_goes(simulated_walk, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    data = simulated_walk.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "cut.png"
    assert main(["log", "plot", str(cut), "-o", str(out)]) == 3
    assert out.read_bytes().startswith(PNG)
    assert "cut.mcap" in capsys.readouterr().err
    traces, _ = collect(cut)
    assert 100 < len(traces.t["/runbot/tick.a_as"]) < 500


def test_a_log_without_the_panels_topics_is_one_line(tmp_path, capsys):
    from hostile import one_error_line, run_cli
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with other.open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/other", "json", schema)
        writer.add_message(channel, 1, b"{}", 1)
        writer.finish()
    code, err = run_cli(capsys, "log", "plot", str(other), "-o", str(tmp_path / "o.png"))
    assert code == 3 and "none of the panels' topics" in one_error_line(err)
    assert not (tmp_path / "o.png").exists()
