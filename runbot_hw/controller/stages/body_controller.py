"""The body controller of eq. (2): the UBC motor neuron integrates the prediction error.

    Ñ(t) = w·(a_AS(t) − a_IM(t)) + N(t−1);  N(t) = clamp(Ñ(t), 0, 4)

and N maps linearly onto the UBC angle range (19.0°–157.4° on the paper's robot). The
paper calls N = 1 the zero position (54.5°); a strictly linear map puts N = 1 at 53.6°
(runbot-robot.md §0.2), so the map's ends come from calibration.
"""

from __future__ import annotations

from typing import NamedTuple

N_MIN = 0.0
N_MAX = 4.0
N_ZERO = 1.0
W_RANGE = (-1.0, 1.0)
"""UBC weights w accepted anywhere (config, flags, ``set w``, logs): the paper's are 0–0.2."""


class BodyState(NamedTuple):
    n_ubc: float = N_ZERO


def body_controller(a_as: float, a_im: float, w: float, state: BodyState) -> BodyState:
    """Eq. (2), clamped to [0, 4]."""
    n = w * (a_as - a_im) + state.n_ubc
    return BodyState(N_MIN if n <= N_MIN else N_MAX if n >= N_MAX else n)


def ubc_angle_deg(n_ubc: float, min_deg: float, max_deg: float) -> float:
    """Linear map of N_UBC ∈ [0, 4] to the UBC angle."""
    return min_deg + (max_deg - min_deg) * (n_ubc - N_MIN) / (N_MAX - N_MIN)


def n_of_angle(ubc_deg: float, min_deg: float, max_deg: float) -> float:
    """The N_UBC whose angle is ``ubc_deg`` (the inverse of :func:`ubc_angle_deg`)."""
    return N_MIN + (N_MAX - N_MIN) * (ubc_deg - min_deg) / (max_deg - min_deg)
