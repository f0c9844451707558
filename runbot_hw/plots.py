"""Figures a person would rather look at than read. matplotlib is imported only here."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from runbot_hw.errors import RunbotError

if TYPE_CHECKING:
    from runbot_hw.replay import ReplayResult
    from runbot_hw.trial import TrialResult


def pyplot():  # type: ignore[no-untyped-def]
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise RunbotError("plotting needs matplotlib: pip install 'runbot_hw[plot]'") from exc
    return plt


def plot_trial(result: TrialResult, path: Path, title: str) -> Path:
    """Joint angles, accelerometer neuron and prediction, UBC angle over time, with the
    track's parts and sections marked where they were entered."""
    plt = pyplot()
    s = result.series
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    names = ("lhip", "lknee", "rhip", "rknee")
    for i, name in enumerate(names):
        axes[0].plot(s.t_s, [a[i] for a in s.angles_deg], lw=0.8, label=name)
    axes[0].set_ylabel("joint angle (deg)")
    axes[0].legend(loc="upper right", ncol=4, fontsize=8)
    axes[1].plot(s.t_s, s.a_as, lw=0.6, label="a_AS (measured, eq. 3)")
    axes[1].plot(s.t_s, s.a_im, lw=0.6, label="a_IM (predicted)")
    axes[1].set_ylabel("accelerometer neuron")
    axes[1].legend(loc="upper right", fontsize=8)
    axes[2].plot(s.t_s, s.ubc_deg, color="tab:red", lw=1.0)
    axes[2].set_ylabel("UBC angle (deg)")
    axes[2].set_xlabel("time (s)")
    _mark_sections(axes, s.t_s, s.section)
    return _save(fig, path, title)


def _mark_sections(axes, t: list[float], sections: list[str]) -> None:  # type: ignore[no-untyped-def]
    """A dashed line on every axis where the track section changes, labelled on the last."""
    for i in range(1, min(len(sections), len(t))):
        if sections[i] != sections[i - 1]:
            for ax in axes:
                ax.axvline(t[i], color="grey", lw=0.5, ls="--")
            axes[-1].text(t[i], axes[-1].get_ylim()[1], f" {sections[i]}", va="top",
                          fontsize=8)


def _save(fig, path: Path, title: str) -> Path:  # type: ignore[no-untyped-def]
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    fig.clf()
    pyplot().close(fig)
    return path


def plot_curves(curves: dict[str, list[float]], path: Path, title: str) -> Path:
    """Learning curves (MSE per epoch, log scale), one per input set (Fig. 4)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, curve in curves.items():
        ax.plot(range(1, len(curve) + 1), curve, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (training set)")
    ax.legend()
    return _save(fig, path, title)


def plot_replay(result: ReplayResult, path: Path, rate_hz: float, title: str,
                logged: Sequence[Any] | None = None, window: tuple[int, int] | None = None,
                ) -> Path:
    """Fig. 9: a_AS and a_IM, their difference, N_UBC over time, track sections marked.

    With ``logged`` (the log's own ticks, when a setting changed) the logged a_IM, error and
    N_UBC are drawn dashed under the replayed ones; ``window`` is the tick range shown."""
    plt = pyplot()
    lo, hi = window or (0, len(result.records))
    recs = result.records[lo:hi]
    t = [(lo + i) / rate_hz for i in range(len(recs))]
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
        for ax in axes[1:]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    axes[0].set_ylabel("accelerometer neuron")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    axes[1].axhline(0.0, color="black", lw=0.5)
    axes[1].set_ylabel("a_AS − a_IM")
    axes[2].axhline(1.0, color="black", lw=0.5, ls=":")
    axes[2].annotate("UBC zero (N = 1)", (t[0] if t else 0.0, 1.0), fontsize=7,
                     xytext=(2, 2), textcoords="offset points")
    axes[2].set_ylabel("N_UBC")
    axes[2].set_xlabel("time (s)")
    _mark_sections(axes, t, result.sections[lo:hi])
    return _save(fig, path, title)
