"""Rewards: pure functions of the true partition's costs.

All rewards are scaled by the same factor ``n / (M_total * area(Q))``, where n is the number
of live agents and ``M_total`` the integral of phi over Q at the current time. For the
uniform density the optimum of ``H_V n / A^2`` tends to Gersho's constant
``2 G_hex = 5 / (18 sqrt 3) ~ 0.1604`` as n grows (and is close to it already for small n),
so the scaled team reward of a good configuration is about -0.16 on every domain, density
and team size; a bad one (all agents in one corner) is of order -1 or below.

================= ====================================== =========================
kind              reward of agent i                      sums to
================= ====================================== =========================
``"team"``        ``-H_V * s``  (every agent the same)   n times the team value
``"local"``       ``-H_i * s``  (its own cell's cost)    ``-H_V * s``
``"improvement"`` ``(H_V(t-1) - H_V(t)) * s``            telescopes to the gain
================= ====================================== =========================

with ``s = n / (M_total * area(Q))``. ``H_V(t-1)`` is the cost before the step over the
agents alive before it, so a failure shows up as a negative improvement.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "REWARD_KINDS",
    "reward_scale",
    "compute_rewards",
    "compute_reward_values",
    "check_reward_kind",
]

REWARD_KINDS = ("team", "local", "improvement")

_F = NDArray[np.float64]


def check_reward_kind(kind: object) -> str:
    """Validate a reward kind name."""
    if kind not in REWARD_KINDS:
        raise ValueError(f"unknown reward {kind!r}; expected one of {REWARD_KINDS}")
    return str(kind)


def reward_scale(n: int, total_mass: float, area: float) -> float:
    """``n / (M_total * area)``; 0 when the total mass is 0 (nothing to cover)."""
    denom = float(total_mass) * float(area)
    if not (math.isfinite(denom) and denom > 0):
        return 0.0
    return float(n) / denom


def compute_rewards(
    kind: str,
    cost: float,
    cost_per_agent: _F,
    total_mass: float,
    area: float,
    previous_cost: float | None = None,
) -> _F:
    """Per-agent rewards (n,) for the n live agents after a step.

    Parameters
    ----------
    kind : ``"team"``, ``"local"`` or ``"improvement"``.
    cost : H_V of the true partition now.
    cost_per_agent : (n,) H_i.
    total_mass, area : M_total and area(Q) for the scale.
    previous_cost : H_V before the step (``"improvement"`` only; None gives 0).
    """
    r = compute_reward_values(kind, cost, cost_per_agent, total_mass, area, previous_cost)
    if isinstance(r, float):
        return np.full(int(cost_per_agent.shape[0]), r)
    return r


def compute_reward_values(
    kind: str,
    cost: float,
    cost_per_agent: _F,
    total_mass: float,
    area: float,
    previous_cost: float | None = None,
) -> float | _F:
    """:func:`compute_rewards` before the broadcast: the common reward as a float for the
    kinds that give every agent the same (``"team"``, ``"improvement"``), the (n,) array for
    ``"local"``. Same arguments; ``compute_rewards`` is ``np.full(n, value)`` of a float."""
    n = int(cost_per_agent.shape[0])
    s = reward_scale(n, total_mass, area)
    # "+ 0.0" turns the -0.0 of an empty density (s = 0) into 0.0
    if kind == "team":
        return float(-cost * s + 0.0)
    if kind == "local":
        return -cost_per_agent * s + 0.0
    if kind == "improvement":
        gain = 0.0 if previous_cost is None else (previous_cost - cost)
        return float(gain * s)
    raise ValueError(f"unknown reward {kind!r}; expected one of {REWARD_KINDS}")
