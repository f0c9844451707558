"""The Foxglove layout a RunBot user opens beside a live run or a log (shipped in the package
as ``runbot_hw/shipped/foxglove-layout.json``, written by ``python -m runbot_hw.live.layout``):
the panels of runbot_hw.recording.panels (joint angles against their motor commands, the UBC,
a_AS against a_IM, the error and N_UBC, foot contacts, loop lateness) and the events in a Log
panel. Built with foxglove-sdk's layout types."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from runbot_hw.recording.panels import EVENTS, PANELS, Panel

LAYOUT_FILE = Path(__file__).parents[1] / "shipped" / "foxglove-layout.json"
"""The layout as shipped in the package (kept equal to :func:`layout_json` by a test)."""
LEFT_COLUMN = 4
"""Panels in the wider left column; the rest, then the events, on the right."""


def _plot(panel: Panel):  # type: ignore[no-untyped-def]
    import foxglove.layouts as fl

    right = fl.PlotRightAxis(label=panel.right_unit) if panel.right_unit else None
    return fl.SplitItem(content=fl.PlotPanel(title=panel.title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=s.path, label=s.label, timestamp_method="receiveTime",
                             use_right_y_axis=True if s.right else None)
               for s in panel.series],
        y_axis_label=panel.unit or None, right_y_axis=right, time_window_mode="sliding",
        following_view_width=10.0, legend_display="top")))


def layout_json() -> str:
    import foxglove.layouts as fl

    left = fl.SplitContainer(direction="column", items=[_plot(p) for p in PANELS[:LEFT_COLUMN]])
    right = fl.SplitContainer(direction="column", items=[
        *(_plot(p) for p in PANELS[LEFT_COLUMN:]),
        fl.SplitItem(content=fl.LogPanel(title=EVENTS))])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=right)]))
    return json.dumps(json.loads(layout.to_json()), indent=1) + "\n"


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else LAYOUT_FILE
    out.write_text(layout_json(), encoding="utf-8")
    print(out)
