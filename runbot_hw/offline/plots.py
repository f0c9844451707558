"""Figures a person would rather look at than read. matplotlib is imported only here."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

from firmware_io.robot import UBC_RANGE_DEG
from runbot_hw.controller.stages.body_controller import N_ZERO, ubc_angle_deg
from runbot_hw.errors import RunbotError
from runbot_hw.output_files import replacing
from runbot_hw.provenance import png_metadata


class TrialSeries(Protocol):
    """What :func:`plot_trial` draws of a run, one value per tick (a simulated trial's
    ``Series``)."""

    t_s: list[float]
    angles_deg: list[tuple[float, ...]]
    a_as: list[float]
    a_im: list[float]
    ubc_deg: list[float]
    section: list[str]


class ReplaySeries(Protocol):
    """What :func:`plot_replay` draws of a replay: records with ``a_as``, ``a_im`` and
    ``n_ubc``, and the track section of each (a :class:`~runbot_hw.offline.replay.ReplayResult`,
    or the window a streaming replay kept)."""

    @property
    def records(self) -> Sequence[Any]: ...

    @property
    def sections(self) -> Sequence[str]: ...


def pyplot():  # type: ignore[no-untyped-def]
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise RunbotError(f"plotting needs matplotlib, which cannot be imported: {exc}") from exc
    return plt


def plot_trial(s: TrialSeries, path: Path, title: str) -> Path:
    """Joint angles, accelerometer neuron and prediction, UBC angle over time, with the
    track's parts and sections marked where they were entered."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    names = ("lhip", "lknee", "rhip", "rknee")
    for i, name in enumerate(names):
        axes[0].plot(s.t_s, [a[i] for a in s.angles_deg], lw=0.8, label=name)
    axes[0].set_ylabel("joint angle (deg)")
    _legend_outside(axes[0])
    axes[1].plot(s.t_s, s.a_as, lw=0.6, label="a_AS (measured, eq. 3)")
    axes[1].plot(s.t_s, s.a_im, lw=0.6, label="a_IM (predicted)")
    axes[1].set_ylabel("accelerometer neuron")
    _legend_outside(axes[1])
    axes[2].plot(s.t_s, s.ubc_deg, color="tab:red", lw=1.0, label="UBC")
    _mark_ubc_zero(axes[2], UBC_ZERO_DEG, "UBC zero (N = 1)")
    axes[2].set_ylabel("UBC angle (deg)")
    axes[2].set_xlabel("time (s)")
    _legend_outside(axes[2])
    _mark_sections(axes, s.t_s, s.section)
    return _save(fig, path, title)


UBC_ZERO_DEG = ubc_angle_deg(N_ZERO, *UBC_RANGE_DEG)
"""N_UBC = 1 on the body controller's map of the nominal UBC range."""


def _legend_outside(ax, **kwargs) -> None:  # type: ignore[no-untyped-def]
    """The legend right of the axes, never over the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0,
              **kwargs)


def _mark_ubc_zero(ax, value: float, label: str) -> None:  # type: ignore[no-untyped-def]
    ax.axhline(value, color="black", lw=0.6, ls=":", label=label)


def _mark_sections(axes, t: list[float], sections: Sequence[str]) -> None:  # type: ignore[no-untyped-def]
    """A dashed line on every axis where the track section changes, each labelled with the
    section entered, above the top axes (so no label sits on the data)."""
    top = axes[0]
    for i in range(min(len(sections), len(t))):
        if i == 0 or sections[i] != sections[i - 1]:
            if i:
                for ax in axes:
                    ax.axvline(t[i], color="grey", lw=0.5, ls="--")
            top.annotate(sections[i], (t[i], 1.0), xycoords=("data", "axes fraction"),
                         xytext=(2, 2), textcoords="offset points", fontsize=8,
                         color="dimgrey")


def _save(fig, path: Path, title: str) -> Path:  # type: ignore[no-untyped-def]
    fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path)


def save_figure(fig, path: Path, **savefig: Any) -> Path:  # type: ignore[no-untyped-def]
    """Lay out, write (with the provenance as PNG text) and close a figure: every PNG the
    tools write goes through here. The file is written aside and renamed into place: whole or
    not at all, and a link at ``path`` is replaced, not followed."""
    fig.tight_layout()
    with replacing(path) as partial:
        fig.savefig(partial, dpi=110, metadata=png_metadata(), **savefig)
    fig.clf()
    pyplot().close(fig)
    return path


def plot_curves(curves: dict[str, list[float]], path: Path, title: str,
                held_out: dict[str, list[float]] | None = None) -> Path:
    """Learning curves (MSE per epoch, log scale), one per input set (Fig. 4): the training
    set solid, the held-out walks dashed in the same colour."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 4.5))
    for label, curve in curves.items():
        (line,) = ax.plot(range(1, len(curve) + 1), curve, label=f"{label}: training")
        test = (held_out or {}).get(label)
        if test:
            ax.plot(range(1, len(test) + 1), test, ls="--", color=line.get_color(),
                    label=f"{label}: held out")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE")
    ax.xaxis.get_major_locator().set_params(integer=True)
    _legend_outside(ax)
    return _save(fig, path, title)


def plot_replay(result: ReplaySeries, path: Path, rate_hz: float, title: str,
                logged: Sequence[Any] | None = None, window: tuple[int, int] | None = None,
                first_tick: int = 0) -> Path:
    """Fig. 9: a_AS and a_IM, their difference, N_UBC over time, track sections marked.

    With ``logged`` (the log's own ticks, when a setting changed) the logged a_IM, error and
    N_UBC are drawn dashed under the replayed ones; ``window`` is the tick range shown, of
    records whose first is tick ``first_tick``."""
    plt = pyplot()
    lo, hi = window or (0, len(result.records))
    recs = result.records[lo:hi]
    t = [(first_tick + lo + i) / rate_hz for i in range(len(recs))]
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
    axes[0].plot(t, [r.a_as for r in recs], lw=0.6, label="a_AS")
    axes[0].plot(t, [r.a_im for r in recs], lw=0.6, label="a_IM" + (" (replayed)" if logged
                                                                    else ""))
    axes[1].plot(t, [r.a_as - r.a_im for r in recs], lw=0.5, color="tab:purple",
                 label="replayed" if logged else None)
    axes[2].plot(t, [r.n_ubc for r in recs], color="tab:red",
                 label="replayed" if logged else None)
    if logged:
        old = logged[lo:hi]
        nan = float("nan")
        axes[0].plot(t, [nan if x.a_im is None else x.a_im for x in old], lw=0.6, ls="--",
                     color="tab:gray", label="a_IM (logged)")
        axes[1].plot(t, [nan if x.a_as is None or x.a_im is None else x.a_as - x.a_im
                         for x in old], lw=0.5, ls="--", color="tab:gray", label="logged")
        axes[2].plot(t, [nan if x.n_ubc is None else x.n_ubc for x in old], ls="--",
                     color="tab:gray", label="logged")
        _legend_outside(axes[1])
    axes[0].set_ylabel("accelerometer neuron")
    _legend_outside(axes[0])
    axes[1].axhline(0.0, color="black", lw=0.5)
    axes[1].set_ylabel("a_AS − a_IM")
    _mark_ubc_zero(axes[2], 1.0, "UBC zero (N = 1)")
    _legend_outside(axes[2])
    axes[2].set_ylabel("N_UBC")
    axes[2].set_xlabel("time (s)")
    _mark_sections(axes, t, result.sections[lo:hi])
    return _save(fig, path, title)
