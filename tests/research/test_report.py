"""The report's text from its results: every table row, the paper's numbers beside ours."""

from runbot_research.report import Results, render


def results() -> Results:
    cell = {"track": "1", "w": 0.05, "counts": {"D": 2, "G": 18}, "success": 0.9,
            "success_95": (0.7, 0.97)}
    curve = {"track": "4", "w": 0.1, "n": 17, "equilibrium_part_iv_deg": 118.25,
             "equilibrium_runs_std_deg": 4.5, "level_mean_deg": None}
    return Results(
        runs=20, fig4=[("both", 0.00123, 0.00234)], exp1={"runs": 20, "cells": [cell]},
        exp2={"curves": [curve]},
        fig9={"reached_end": True, "section": "G", "part_i_s": 4.4, "n_ubc_late_part_i": 0.97,
              "error_positive_on_slope": 0.81},
        lean_map={"settles_deg": {"1.3": 83.21, "0": None},
                  "paper_settled_deg": {"1.3": 63.0}},
        seconds={"Exp. 1": 33.4})


def test_the_report_holds_each_result_beside_the_papers():
    text = render(results())
    assert text.startswith("# The paper's experiments on the simulated RunBot\n")
    assert "Exp. 1 33 s" in text
    assert "| both | 0.00123 | 0.00234 | ≈ 0.0011 after 1500 epochs |" in text
    assert "| #1 | 0.05 | 90% | 70%–97% | D: 2, G: 18 |" in text
    assert "| #4 | 0.1 | 17/20 | 118.2° | 4.5° | – | ≈ 122° (n = 18) |" in text
    assert "| time on the level part I | 4.6 s | 4.4 s |" in text
    assert "| 1.3° | 83.2° | 63° |" in text and "| 0° | – | – |" in text
    assert "paper-differences.md" in text
