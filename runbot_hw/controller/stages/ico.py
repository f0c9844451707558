"""Learning the UBC weight w by input-correlation (ICO) learning (Porr & Wörgötter 2006).

The paper leaves w to the experimenter, per terrain, and names online learning as the next
step. ICO learning fits the body controller as it is: a reflex x0 that comes too late (the
backward fall), and a predictive signal x1 that comes earlier (the prediction error
a_AS − a_IM, which the body controller integrates anyway). ICO changes the predictive
pathway's weight by the correlation of x1 with the reflex's derivative,

    dw/dt = mu · x1(t) · dx0/dt

and with x0 a unit step at the fall that is one update per fall, Δw = mu · |x1(t_fall)|: by how
strongly the robot's own prediction error foretold the fall. A trial without a fall changes
nothing, so w stops where the robot climbs. x1 is the error low-passed over ``tau_s``
(a first-order filter, as ICO's band-pass front end reduces to for a step reflex).

A forward fall is the opposite reflex (the UBC leaned too far): x0 steps to −1 and the same
rule lowers w. Everything here is pure: the same series give the same w, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from runbot_hw.controller.stages.body_controller import W_RANGE


@dataclass(frozen=True)
class IcoSettings:
    """The rule's constants; the defaults are what docs/experiments.md measured."""

    mu: float = 1.0
    """Learning rate: Δw per unit of the low-passed prediction error at the fall."""
    tau_s: float = 2.0
    """The predictive signal's low-pass time constant."""
    lead_s: float = 0.5
    """x1 is read this long before the fall was detected: when the fall began. While the trunk
    pitches back past its walking range, the IM sees joint angles it never learned, and its
    error in that last half second says nothing about the slope."""
    w_max: float = 0.2
    """Never beyond the paper's largest w."""

    def __post_init__(self) -> None:
        check_ranges(self, "ico", RANGES)


RANGES: dict[str, tuple[float, float]] = {
    "mu": (0.0, 100.0), "tau_s": (1e-3, 60.0), "lead_s": (0.0, 10.0), "w_max": (0.0, W_RANGE[1])}
"""What :class:`IcoSettings` accepts of each setting (learn-w's flags too)."""


def check_ranges(settings: object, prefix: str,
                 ranges: dict[str, tuple[float, float]]) -> None:
    """Each named field a finite number within its range, or a ValueError naming it."""
    for name, (lo, hi) in ranges.items():
        value = getattr(settings, name)
        if not (isinstance(value, int | float) and not isinstance(value, bool)
                and math.isfinite(value) and lo <= value <= hi):
            raise ValueError(f"{prefix}: {name} must be in [{lo:g}, {hi:g}], got {value!r}")


DEFAULTS = IcoSettings()
"""The across-trial rule's defaults (learn-w and its command line)."""


def predictive_signal(a_as: Sequence[float], a_im: Sequence[float], dt: float,
                      tau_s: float, lead_s: float = 0.0) -> float:
    """x1 ``lead_s`` before the series' end: the prediction error through a first-order
    low-pass."""
    k = dt / (tau_s + dt)
    end = max(0, len(a_as) - round(lead_s / dt))
    if len(a_im) != len(a_as):
        raise ValueError("a_as and a_im differ in length")
    x1 = 0.0
    for s, m in zip(a_as[:end], a_im[:end], strict=True):
        x1 += k * ((s - m) - x1)
    return x1


def reflex(fell: bool, direction: str | None) -> int:
    """x0's step at the end of a trial: +1 a backward fall, −1 a forward one, 0 none."""
    if not fell:
        return 0
    return 1 if direction == "backward" else -1 if direction == "forward" else 0


def ico_update(w: float, x1: float, x0_step: int, settings: IcoSettings) -> float:
    """Δw = mu · |x1| · Δx0, with w kept in [0, w_max].

    The predictive input enters by its size, as ICO's inputs are non-negative signals: the
    reflex's direction says which way w moves, the error how far. Once the body controller
    leans, it drives the mean error towards zero, so x1 before a backward fall has either sign;
    with the signed x1 those falls pushed w back down (track #2, docs/experiments.md)."""
    w_new = w + settings.mu * abs(x1) * x0_step
    return min(settings.w_max, max(0.0, w_new))


# -- inside a trial: a near-fall reflex -----------------------------------------------------


@dataclass(frozen=True)
class IcoOnline:
    """ICO learning of w inside a trial, every tick (``--learn-w``, config ``w_learning:``).

    The reflex x0 is a near-fall: a_AS low-passed over ``reflex_tau_s`` rising past ``theta``
    (the trunk pitched far back puts gravity on the sensor's forward axis). Each rising edge is
    one update, Δw = mu · |x1|, with x1 the prediction error low-passed over ``tau_s``; the
    reflex re-arms once the low-passed a_AS is back below ``theta − rearm``. As w grows the
    UBC leans the robot out of the near-fall, the reflex stops firing, and learning stops.
    ``theta`` is in a_AS's units, so it belongs to the accelerometer chain of the calibration
    (the shipped sim chain: level walks stay below 0.25, steep slopes reach 0.30–0.39)."""

    mu: float = 1.0
    theta: float = 0.30
    reflex_tau_s: float = 0.5
    tau_s: float = 2.0
    rearm: float = 0.02
    w_max: float = 0.2
    rate_hz: float = 250.0
    """The tick rate the filters are written for (the pipeline's)."""

    def __post_init__(self) -> None:
        check_ranges(self, "w_learning", ONLINE_RANGES)

    def as_dict(self) -> dict[str, float | bool]:
        """The layout of a config's ``w_learning:`` section (and of a log's metadata)."""
        return {"enabled": True, "mu": self.mu, "theta": self.theta,
                "reflex_tau_s": self.reflex_tau_s, "tau_s": self.tau_s, "rearm": self.rearm,
                "w_max": self.w_max}


ONLINE_RANGES: dict[str, tuple[float, float]] = {
    "mu": (0.0, 100.0), "theta": (0.0, 1.0), "reflex_tau_s": (1e-3, 60.0), "tau_s": (1e-3, 60.0),
    "rearm": (0.0, 1.0), "w_max": (0.0, W_RANGE[1]), "rate_hz": (1e-3, 1e5)}
"""What :class:`IcoOnline` accepts of each setting (a config's ``w_learning:`` too)."""


class IcoState(NamedTuple):
    x1: float = 0.0
    reflex: float = 0.0
    armed: bool = True


def ico_tick(a_as: float, error: float, w: float, state: IcoState,
             settings: IcoOnline) -> tuple[float, IcoState]:
    """One tick of in-trial ICO: the new w and filter state. A non-finite input changes
    nothing (w goes to a motor through eq. 2)."""
    if not (math.isfinite(a_as) and math.isfinite(error)):
        return w, state
    dt = 1.0 / settings.rate_hz
    x1 = state.x1 + dt / (settings.tau_s + dt) * (error - state.x1)
    reflex = state.reflex + dt / (settings.reflex_tau_s + dt) * (a_as - state.reflex)
    armed = state.armed
    if armed and reflex > settings.theta:
        w = min(settings.w_max, w + settings.mu * abs(x1))
        armed = False
    elif not armed and reflex < settings.theta - settings.rearm:
        armed = True
    return w, IcoState(x1, reflex, armed)
