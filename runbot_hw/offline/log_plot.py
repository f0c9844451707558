"""``runbot log plot``: a log drawn as the panels of the shipped Foxglove layout, one row each
(runbot_hw.recording.panels), with the events marked, for a user without Foxglove.

The log is streamed once; a long log is thinned to at most :data:`MAX_POINTS` points a line
(every n-th message, n from the summary's counts), so memory stays bounded and a figure of an
hour's run is still drawn in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from runbot_hw.errors import LogError
from runbot_hw.offline.plots import pyplot, save_figure
from runbot_hw.recording.panels import EVENTS, PANELS, Panel, panel_topics
from runbot_hw.recording.reader import (
    MAX_RECORD_BYTES,
    ScanState,
    json_message,
    log_metadata,
    messages,
    read_summary,
)
from runbot_hw.terminal import printable

MAX_POINTS = 20_000
MAX_EVENTS = 100
"""Events marked at the most; the rest are counted in the figure's title."""
MAX_VALUE = 1e9
"""A value past this (in any unit the panels use) is no reading: dropped and counted."""
ROUTINE = frozenset({"start", "stop", "safe_off", "log_part", "realtime", "permission"})
"""Events every run has, not marked (a fault's safe-off is marked by the fault)."""
EVENT_COLOURS = {"fault": "tab:red", "stall": "tab:orange", "note": "tab:green"}


@dataclass
class Traces:
    """What the figure draws: per message path its times (s after the log's first message of
    the panels' topics, as ``--from``/``--to`` count) and values, and the events (time,
    kind, message)."""

    t: dict[str, list[float]] = field(default_factory=dict)
    v: dict[str, list[float]] = field(default_factory=dict)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    events_not_marked: int = 0
    out_of_range: int = 0
    """Values past :data:`MAX_VALUE`, not drawn."""

    def event(self, t: float, data: Any) -> None:
        kind = str(data.get("kind", "")) if isinstance(data, dict) else ""
        if kind in ROUTINE or not kind:
            return
        if len(self.events) >= MAX_EVENTS:
            self.events_not_marked += 1
            return
        self.events.append((t, kind, str(data.get("message", ""))))


def _value(data: Any, fields: list[str]) -> float | None:
    for key in fields:
        if not isinstance(data, dict):
            return None
        data = data.get(key)
    if isinstance(data, bool | int | float):
        number = float(data)
        return number if math.isfinite(number) else None
    return None


def _strides(path: Path, limit: int) -> dict[str, int]:
    summary = read_summary(path, limit)
    counts = summary[1] if summary else {}
    return {topic: max(1, math.ceil(n / MAX_POINTS)) for topic, n in counts.items()}


def collect(path: Path, start_s: float | None = None, end_s: float | None = None,
            limit: int = MAX_RECORD_BYTES) -> tuple[Traces, ScanState]:
    """One pass over the log's panel topics inside [start_s, end_s)."""
    strides, seen = _strides(path, limit), dict.fromkeys(panel_topics(), 0)
    series = [s for p in PANELS for s in p.series]
    traces, state, origin = Traces(), ScanState(limit=limit), None
    for m in messages(path, panel_topics(), None, None, state):
        origin = m.log_ns if origin is None else origin
        t = (m.log_ns - origin) / 1e9
        if (start_s is not None and t < start_s) or (end_s is not None and t >= end_s):
            continue
        seen[m.topic] += 1
        if m.topic != EVENTS and (seen[m.topic] - 1) % strides.get(m.topic, 1):
            continue
        try:
            data = json_message(m.data)
        except ValueError:
            continue
        if m.topic == EVENTS:
            traces.event(t, data)
            continue
        for s in series:
            if s.topic != m.topic or (value := _value(data, s.fields)) is None:
                continue
            if abs(value) > MAX_VALUE:
                traces.out_of_range += 1
                continue
            traces.t.setdefault(s.path, []).append(t)
            traces.v.setdefault(s.path, []).append(value)
    if not traces.v:
        raise LogError(f"{path}: {state.problem}" if state.problem else
                       f"{path}: all {traces.out_of_range} values are past ±{MAX_VALUE:g}: "
                       "nothing to draw" if traces.out_of_range else
                       f"{path}: none of the panels' topics ({', '.join(sorted(panel_topics()))})"
                       " has a message in the chosen window")
    return traces, state


def _panel(ax: Any, panel: Panel, traces: Traces, gait: dict[str, Any]) -> None:
    twin = ax.twinx() if any(s.right for s in panel.series) else None
    for n, s in enumerate(panel.series):
        if s.path not in traces.v:
            continue
        where = twin if s.right and twin is not None else ax
        style = {"drawstyle": "steps-post"} if panel.unit == "contact" else {}
        values = traces.v[s.path]
        if panel.unit == "contact":
            values = [v * (1.0 - 0.1 * n) for v in values]  # two step lines apart
        where.plot(traces.t[s.path], values, lw=0.7, label=s.label, ls="--" if s.right else "-",
                   alpha=0.8 if s.right else 1.0, **style)
    for key in panel.thresholds or ():
        angle = _value(gait, [key])
        if angle is not None and abs(angle) <= 360:  # a joint's angle, or no threshold at all
            ax.axhline(angle, color="black", lw=0.6, ls=":")
            ax.annotate(f"{key} {angle:g}°", (0, angle), xycoords=("axes fraction", "data"),
                        xytext=(2, 2), textcoords="offset points", fontsize=7)
    ax.set_title(panel.title, fontsize=9, loc="left")
    ax.set_ylabel(panel.unit)
    handles, labels = ax.get_legend_handles_labels()
    if twin is not None:
        twin.set_ylabel(panel.right_unit or "")
        more = twin.get_legend_handles_labels()
        handles, labels = handles + more[0], labels + more[1]
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.09, 1.0), fontsize=7,
                  borderaxespad=0)


def _events(axes: Any, events: list[tuple[float, str, str]], late_s: float) -> None:
    """A line on every row at each event that is not routine, labelled above the top row
    (right-aligned after ``late_s``, so a label near the end stays on the figure)."""
    for t, kind, message in events:
        colour = EVENT_COLOURS.get(kind, "dimgrey")
        for ax in axes:
            ax.axvline(t, color=colour, lw=0.6, ls="--")
        axes[0].annotate(printable(f"{kind}: {message}"[:40]), (t, 1.0), parse_math=False,
                         xycoords=("data", "axes fraction"),
                         xytext=(2, 12), textcoords="offset points", fontsize=7, color=colour,
                         rotation=20, ha="right" if t > late_s else "left")


def plot_log(path: Path, out: Path, start_s: float | None = None, end_s: float | None = None,
             limit: int = MAX_RECORD_BYTES) -> tuple[Path, ScanState]:
    """Draw the panels of ``path`` into the PNG ``out`` (whole or not at all)."""
    traces, state = collect(path, start_s, end_s, limit)
    gait = log_metadata(path, limit).get("gait")
    shown = [p for p in PANELS if any(s.path in traces.v for s in p.series)]
    plt = pyplot()
    fig, axes = plt.subplots(len(shown), 1, figsize=(12, 1.9 * len(shown) + 1), sharex=True,
                             squeeze=False)
    rows = [row[0] for row in axes]
    for ax, panel in zip(rows, shown, strict=True):
        _panel(ax, panel, traces, gait if isinstance(gait, dict) else {})
    first = min(t[0] for t in traces.t.values())
    _events(rows, traces.events, first + 0.8 * (max(t[-1] for t in traces.t.values()) - first))
    rows[-1].set_xlabel("time (s after the log's first message)")
    notes = [f"{n} {what}" for n, what in ((traces.events_not_marked, "more events not marked"),
                                           (traces.out_of_range, "values past ±1e9 not drawn"))
             if n]
    fig.suptitle(printable(path.name) + (f" ({'; '.join(notes)})" if notes else ""),
                 parse_math=False)
    return save_figure(fig, out), state
