"""The lean map: the prediction error with the UBC held at each lean, per slope."""

import json

import pytest

from runbot_hw.cli import main


def test_the_lean_map_finds_where_each_line_falls_through_zero():
    from runbot_research import lean_map

    def rows(slope, points):
        return [{"slope_deg": slope, "lean_deg": lean, "steady_error": e} for lean, e in points]

    data = rows(0.0, [(None, 0.02), (25.0, 0.05), (85.0, -0.04)]) \
        + rows(2.6, [(None, 0.04), (115.0, 0.01), (157.0, 0.02)]) \
        + rows(1.3, [(None, 0.03), (85.0, None), (115.0, -0.03)])
    # the zero (54.5°) at +0.02, 85° at −0.04: two thirds of the way from +0.02 to 0 is 64.67°
    assert lean_map.settles(data, 0.0) == pytest.approx(54.5 + 30.5 * 0.02 / 0.06)
    assert lean_map.settles(data, 2.6) is None  # never below zero: the UBC runs to its end
    assert lean_map.settles(data, 1.3) == pytest.approx(54.5 + 60.5 / 2)  # 85° had no stretch
    assert lean_map.line(data, 1.3) == [(54.5, 0.03), (115.0, -0.03)]


def test_the_lean_map_command_writes_its_map(tmp_path, capsys):
    """One run per cell on the level: leaned forward the robot walks faster and its error
    falls, so the level's line falls through zero between a back and a forward lean."""
    assert main(["experiment", "lean-map", "--runs", "1", "--slopes", "0", "--leans", "25,85",
                 "--jobs", "1", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    result = json.loads((tmp_path / "lean-map.json").read_text())
    zero, back, forward = result["rows"]
    assert (zero["lean_deg"], back["lean_deg"], forward["lean_deg"]) == (None, 25.0, 85.0)
    assert back["steady_speed_mps"] < zero["steady_speed_mps"] < forward["steady_speed_mps"]
    assert back["steady_error"] > 0.0 > forward["steady_error"]
    settled = result["settles_deg"]["0"]
    assert settled is not None and 25.0 < settled < 85.0
    assert f"0° ramp: the UBC would settle at {settled:.1f}°" in out
    assert (tmp_path / "lean-map.png").stat().st_size > 10_000


def test_the_lean_map_runs_each_cell_from_its_first_seed():
    from runbot_research import lean_map

    seen = []

    class Recording:
        def map(self, fn, items):
            for spec in items:
                seen.append((spec.slope_deg, spec.lean_deg, spec.seed, spec.w))
                yield {"reached_end": True, "fell": False, "fall_m_up_ramp": None,
                       "steady": None}

    result = lean_map.lean_map(None, [0.0, 2.6], [85.0], 2, Recording(), first_seed=7)
    assert seen == [(slope, lean, seed, 0.0) for lean in (None, 85.0) for slope in (0.0, 2.6)
                    for seed in (7, 8)]
    assert [r["reached"] for r in result["rows"]] == [2, 2, 2, 2]
    assert result["settles_deg"] == {"0": None, "2.6": None}  # no steady stretch, no line
