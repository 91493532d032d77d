"""Rewards: pure functions of the true partition's costs.

All rewards are scaled by the same factor ``n / (M_total * area(Q))``, where n is the number
of live agents and ``M_total`` the integral of phi over Q at the current time. For the
uniform density the optimum of ``H_V n / A^2`` tends to Gersho's constant
``2 G_hex = 5 / (18 sqrt 3) ~ 0.1604`` as n grows (and is close to it already for small n),
so the scaled team reward of a good configuration is about -0.16 on every domain, density
and team size; a bad one (all agents in one corner) is of order -1 or below.

================= ========================================= =========================
kind              reward of agent i                         sums to
================= ========================================= =========================
``"team"``        ``-H_V * s``  (every agent the same)      n times the team value
``"local"``       ``-H_i * s``  (its own cell's cost)       ``-H_V * s``
``"improvement"`` ``(H_V(t-1) - H_V(t)) * s``               telescopes to the gain
``"difference"``  ``-n s dH/dp_i . (p_i(t) - p_i(t-1))``:   n times the improvement,
                  agent i's own share of the gain           to first order
================= ========================================= =========================

with ``s = n / (M_total * area(Q))``. ``H_V(t-1)`` is the cost before the step over the
agents alive before it, so a failure shows up as a negative improvement.

The difference reward is the first-order form of D_i, the team cost with agent i's last move
undone minus the team cost: by eq. (2) the change of H_V due to agent i's own move dp_i is
``dH/dp_i . dp_i = -2 M_i (C_i - p_i) . dp_i`` (the partition's ``gradient`` before the step). Each agent is
credited with its own contribution only, and the factor n keeps the mean over agents equal
to the improvement reward (same scale as the team reward, whatever the team size). It costs
one dot product per agent (no extra partition).

Each kind is a :class:`Reward` object (``REWARDS[kind]``); the env's ``reward=`` takes a
name or any :class:`Reward` (a user's own shaping). :data:`REWARDS` is the one registry:
:func:`register_reward` adds a reward under its ``name`` (then ``reward="<name>"`` works in
the env and in the training command lines), :func:`unregister_reward` removes it, and
:func:`reward_kinds` gives the registered names at the time of the call (so does
``REWARD_KINDS``, read from the registry on each access). A reward is computed for B envs
at once from the true partitions' costs; :func:`compute_reward_values` and
:func:`compute_rewards` are the same formula for one env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env._registry import add_entry, remove_entry

__all__ = [
    "REWARD_KINDS",  # noqa: F822  (module __getattr__: computed from the registry)
    "REWARDS",
    "Reward",
    "TeamReward",
    "LocalReward",
    "ImprovementReward",
    "DifferenceReward",
    "RewardContext",
    "make_reward",
    "reward_scale",
    "batch_reward_scale",
    "compute_rewards",
    "compute_reward_values",
    "check_reward_kind",
    "register_reward",
    "unregister_reward",
    "reward_kinds",
]

_F = NDArray[np.float64]


def reward_scale(n: int, total_mass: float, area: float) -> float:
    """``n / (M_total * area)``; 0 when the total mass is 0 (nothing to cover)."""
    denom = float(total_mass) * float(area)
    if not (math.isfinite(denom) and denom > 0):
        return 0.0
    return float(n) / denom


def batch_reward_scale(n: int, total_mass: _F, area: float) -> _F:
    """:func:`reward_scale` for B envs: (B,) from (B,) total masses."""
    denom = total_mass * float(area)
    ok = np.isfinite(denom) & (denom > 0)
    return np.where(ok, float(n) / np.where(ok, denom, 1.0), 0.0)


@dataclass(frozen=True, eq=False)
class RewardContext:
    """What a reward may read besides the costs (B envs, m live agents): positions before
    and after the step and the gradient dH_V/dp_i of eq. (2) before it, all (B, m, 2)."""

    prev_points: _F
    points: _F
    prev_gradient: _F


class Reward:
    """A reward from the true partitions' costs, for B envs at once or for one env.

    For B envs: ``cost`` (B,) H_V now, ``cost_per_agent`` (B, m) H_i, ``total_mass`` (B,),
    ``previous_cost`` (B,) H_V before the step (None right after a reset); the result is
    (B,) (``per_agent`` False: every agent of env b gets the same value) or (B, m). For one
    env the same with the B axis dropped: floats, an (m,) array, and a float or (m,)
    result. ``area`` is area(Q); only rewards that set ``needs_context`` also receive
    ``context`` (a :class:`RewardContext`, with or without the B axis alike). One formula
    serves both: the subclasses write it with operations valid for either. ``name`` is
    its registry name and ``summary`` a one-line description (the ``--reward`` help)."""

    name = "reward"
    summary = ""  # one line for the command lines' --reward help
    per_agent = False
    needs_context = False

    def __call__(
        self,
        cost: Any,
        cost_per_agent: _F,
        total_mass: Any,
        area: float,
        previous_cost: Any,
        context: RewardContext | None = None,
    ) -> Any:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def _scale(cost_per_agent: _F, total_mass: Any, area: float) -> Any:
    """s = m / (M_total area(Q)): a float for one env, (B,) for B envs."""
    m = cost_per_agent.shape[-1]
    if not isinstance(total_mass, np.ndarray) or total_mass.ndim == 0:
        return reward_scale(m, float(total_mass), area)
    return batch_reward_scale(m, total_mass, area)


def _per_agent(s: Any) -> Any:
    """A per-env factor shaped to multiply per-agent values ((B, 1), or a float)."""
    return s[:, None] if isinstance(s, np.ndarray) and s.ndim else s


class TeamReward(Reward):
    """``-H_V * s`` for every agent."""

    name = "team"
    summary = "-H_V, shared"

    def __call__(self, cost, cost_per_agent, total_mass, area, previous_cost, context=None):  # type: ignore[override]
        # "+ 0.0" turns the -0.0 of an empty density into 0.0
        return -cost * _scale(cost_per_agent, total_mass, area) + 0.0


class LocalReward(Reward):
    """``-H_i * s``: each agent its own cell's cost."""

    name = "local"
    summary = "-H_i, its own cell's cost"
    per_agent = True

    def __call__(self, cost, cost_per_agent, total_mass, area, previous_cost, context=None):  # type: ignore[override]
        return -cost_per_agent * _per_agent(_scale(cost_per_agent, total_mass, area)) + 0.0


class ImprovementReward(Reward):
    """``(H_V(t-1) - H_V(t)) * s`` for every agent (0 right after a reset)."""

    name = "improvement"
    summary = "H_V(t-1) - H_V(t), shared"

    def __call__(self, cost, cost_per_agent, total_mass, area, previous_cost, context=None):  # type: ignore[override]
        gain = cost * 0.0 if previous_cost is None else previous_cost - cost
        return gain * _scale(cost_per_agent, total_mass, area)


class DifferenceReward(Reward):
    """``-n s dH/dp_i . dp_i``: agent i's own first-order share of the team's gain (see the
    module docstring); 0 right after a reset."""

    name = "difference"
    summary = "each agent's first-order share of the improvement"
    per_agent = True
    needs_context = True

    def __call__(self, cost, cost_per_agent, total_mass, area, previous_cost, context=None):  # type: ignore[override]
        if context is None:
            return np.zeros_like(cost_per_agent)
        m = cost_per_agent.shape[-1]
        dp = context.points - context.prev_points
        gain = -(context.prev_gradient * dp).sum(axis=-1)  # (B, m) or (m,)
        return gain * (m * _per_agent(_scale(cost_per_agent, total_mass, area)))


REWARDS: dict[str, Reward] = {}
"""Registry name -> :class:`Reward` (:func:`register_reward`), in registration order."""


def register_reward(reward: Reward) -> Reward:
    """Add ``reward`` to :data:`REWARDS` under ``reward.name`` and return it (the env's
    ``reward=`` and the command lines' ``--reward`` take the name from then on).
    ValueError for an object that is not a :class:`Reward`, one whose class does not
    define ``__call__``, an empty name, or a name another reward holds."""
    if not isinstance(reward, Reward):
        raise ValueError(f"reward must be a Reward instance, got {reward!r}")
    if type(reward).__call__ is Reward.__call__:
        raise ValueError(f"reward {reward!r} does not define __call__ (its formula)")
    return add_entry(REWARDS, reward.name, reward, "reward")


for _reward in (TeamReward(), LocalReward(), ImprovementReward(), DifferenceReward()):
    register_reward(_reward)
_BUILTIN = frozenset(REWARDS)


def unregister_reward(name: str) -> Reward:
    """Remove the registered reward ``name`` (not a built-in one) and return it."""
    return remove_entry(REWARDS, name, _BUILTIN, "reward")


def reward_kinds() -> tuple[str, ...]:
    """The registered reward names, in registration order (the built-in ``team``,
    ``local``, ``improvement``, ``difference`` first)."""
    return tuple(REWARDS)


def __getattr__(name: str) -> Any:
    # REWARD_KINDS follows the registry: computed on each access (PEP 562)
    if name == "REWARD_KINDS":
        return reward_kinds()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def check_reward_kind(kind: object) -> str:
    """Validate a reward kind name against the registry (:func:`reward_kinds`)."""
    if not isinstance(kind, str) or kind not in REWARDS:
        raise ValueError(f"unknown reward {kind!r}; expected one of {reward_kinds()}")
    return kind


def make_reward(reward: str | Reward) -> Reward:
    """A reward name (:func:`reward_kinds`) or a :class:`Reward` instance, as a Reward."""
    if isinstance(reward, Reward):
        return reward
    return REWARDS[check_reward_kind(reward)]


def compute_rewards(
    kind: str | Reward,
    cost: float,
    cost_per_agent: _F,
    total_mass: float,
    area: float,
    previous_cost: float | None = None,
) -> _F:
    """Per-agent rewards (n,) for the n live agents of one env after a step.

    Parameters
    ----------
    kind : a registered reward name (:func:`reward_kinds`) or a :class:`Reward`.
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
    kind: str | Reward,
    cost: float,
    cost_per_agent: _F,
    total_mass: float,
    area: float,
    previous_cost: float | None = None,
) -> float | _F:
    """:func:`compute_rewards` before the broadcast: the common reward as a float for the
    rewards that give every agent the same (``"team"``, ``"improvement"``), the (n,) array
    for ``"local"``: the reward object's formula for one env."""
    r = make_reward(kind)
    out = r(
        float(cost),
        np.asarray(cost_per_agent, dtype=np.float64),
        float(total_mass),
        area,
        None if previous_cost is None else float(previous_cost),
    )
    return out if r.per_agent else float(out)
