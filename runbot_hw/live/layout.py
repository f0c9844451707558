"""The Foxglove layout a RunBot user opens beside a live run or a log (shipped in the package
as ``runbot_hw/shipped/foxglove-layout.json``, written by ``python -m runbot_hw.live.layout``):
joint angles, a_AS against a_IM, the prediction error, N_UBC and the UBC angle, foot
contacts, loop lateness, and the events in a Log panel. Built with foxglove-sdk's layout
types."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from firmware_io.samples import JOINTS

LAYOUT_FILE = Path(__file__).parents[1] / "shipped" / "foxglove-layout.json"
"""The layout as shipped in the package (kept equal to :func:`layout_json` by a test)."""
TICK = "/runbot/tick"
PLOTS: list[tuple[str, list[tuple[str, str]], str]] = [
    ("joint angles", [(f"{TICK}.sensors.angles_deg.{j}", j) for j in JOINTS], "deg"),
    ("accelerometer neuron: measured vs predicted",
     [(f"{TICK}.a_as", "a_AS"), (f"{TICK}.a_im", "a_IM")], ""),
    ("prediction error", [(f"{TICK}.error", "a_AS − a_IM")], ""),
    ("body controller", [(f"{TICK}.n_ubc", "N_UBC")], "N (1 = zero)"),
    ("UBC angle", [(f"{TICK}.ubc_deg", "UBC")], "deg"),
    ("foot contacts", [(f"{TICK}.sensors.contact.left", "left"),
                       (f"{TICK}.sensors.contact.right", "right")], "contact"),
    ("loop lateness", [(f"{TICK}.timing.lateness_us", "lateness"),
                       (f"{TICK}.timing.compute_us", "compute")], "µs"),
]


def layout_json() -> str:
    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]], unit: str) -> fl.SplitItem:
        return fl.SplitItem(content=fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime")
                   for path, label in series],
            y_axis_label=unit or None, time_window_mode="sliding",
            following_view_width=10.0, legend_display="top")))

    left = fl.SplitContainer(direction="column", items=[plot(*p) for p in PLOTS[:4]])
    right = fl.SplitContainer(direction="column", items=[
        *(plot(*p) for p in PLOTS[4:]),
        fl.SplitItem(content=fl.LogPanel(title="/runbot/events"))])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=right)]))
    return json.dumps(json.loads(layout.to_json()), indent=1) + "\n"


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else LAYOUT_FILE
    out.write_text(layout_json(), encoding="utf-8")
    print(out)
