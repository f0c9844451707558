"""The panels a run is looked at through, as the log's topics and field paths: the shipped
Foxglove layout (runbot_hw.live.layout) and ``runbot log plot`` (runbot_hw.offline.log_plot)
draw the same ones, so a run looks the same live, in Foxglove from its log, and on paper.

The reflexive controller has no angle set-points: what it commands of a leg joint is a motor
voltage, so each joint's angle is drawn against its command (right axis), and ``log plot``
adds the gait's stretch-receptor angles, between which the reflexes swing the joint. The UBC
is a position servo: its commanded angle against the simulator's true one.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_io.samples import JOINTS

TICK = "/runbot/tick"
TRUTH = "/sim/truth"
EVENTS = "/runbot/events"


@dataclass(frozen=True)
class Series:
    """One line: ``path`` is ``TOPIC.field.field``, as Foxglove's message paths spell it."""

    path: str
    label: str
    right: bool = False
    """Drawn against the panel's right axis (its ``right_unit``)."""

    @property
    def topic(self) -> str:
        return self.path.split(".", 1)[0]

    @property
    def fields(self) -> list[str]:
        return self.path.split(".")[1:]


@dataclass(frozen=True)
class Panel:
    title: str
    series: tuple[Series, ...]
    unit: str
    right_unit: str | None = None
    thresholds: tuple[str, str] | None = None
    """The gait's keys of the stretch-receptor angles this panel's joints swing between."""


def _joints(kind: str, keys: tuple[str, str]) -> Panel:
    names = [j for j in JOINTS if j.endswith(kind)]
    return Panel(
        f"{kind}s: angle and motor command",
        tuple(Series(f"{TICK}.sensors.angles_deg.{j}", j) for j in names)
        + tuple(Series(f"{TICK}.command.motor_v.{j}", f"{j} command", right=True)
                for j in names),
        "deg", "V", keys)


PANELS: tuple[Panel, ...] = (
    _joints("hip", ("min_hip", "max_hip")),
    _joints("knee", ("min_knee", "max_knee")),
    Panel("UBC: commanded and true angle",
          (Series(f"{TICK}.ubc_deg", "commanded"), Series(f"{TRUTH}.ubc_deg", "true (simulator)")),
          "deg"),
    Panel("accelerometer neuron: measured vs predicted",
          (Series(f"{TICK}.a_as", "a_AS"), Series(f"{TICK}.a_im", "a_IM")), ""),
    Panel("prediction error and body controller",
          (Series(f"{TICK}.error", "a_AS − a_IM"), Series(f"{TICK}.n_ubc", "N_UBC", right=True)),
          "", "N (1 = zero)"),
    Panel("foot contacts",
          (Series(f"{TICK}.sensors.contact.left", "left"),
           Series(f"{TICK}.sensors.contact.right", "right")), "contact"),
    Panel("loop lateness", (Series(f"{TICK}.timing.lateness_us", "lateness"),
                            Series(f"{TICK}.timing.compute_us", "compute")), "µs"),
)
"""Top to bottom, as the layout's columns and the plot's rows show them."""


def panel_topics() -> set[str]:
    return {s.topic for p in PANELS for s in p.series} | {EVENTS}
