"""The neuron forms the reflexive network uses (docs/robot.md §2.2)."""

from __future__ import annotations

import math

LEAK_T = math.exp(-1.0)
"""Leaky-integrator factor per tick: y[n+1] = T·y[n] + (1 − T)·input, τ = one tick."""

THETA = 5.0
"""Output bias of every interneuron and motor neuron: u = σ(y − Θ)."""


def sigmoid(x: float) -> float:
    """Logistic function, safe for large |x|."""
    if x >= 0.0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


def leaky(y: float, drive: float) -> float:
    """One step of the leaky integrator."""
    return LEAK_T * y + (1.0 - LEAK_T) * drive
