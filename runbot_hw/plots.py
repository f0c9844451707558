"""Figures a person would rather look at than read. matplotlib is imported only here."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from runbot_hw.errors import RunbotError

if TYPE_CHECKING:
    from runbot_hw.trial import TrialResult


def _pyplot():  # type: ignore[no-untyped-def]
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
    plt = _pyplot()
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
    for prev, (t, sec) in zip(s.section, zip(s.t_s[1:], s.section[1:])):
        if sec != prev:
            for ax in axes:
                ax.axvline(t, color="grey", lw=0.5, ls="--")
            axes[2].text(t, axes[2].get_ylim()[1], f" {sec}", va="top", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
