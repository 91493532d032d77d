"""The parallel env's per-agent info dicts (their keys: the ``Infos`` section of
:mod:`coverage_env.envs.voronoi_coverage`).

Every call returns fresh dicts and fresh arrays: an info never shares memory with the env's
state or with another step's infos, so a user may keep or change them. Each agent's dict is
a copy of one template per step that already holds the values every agent shares (the
global costs, ``failed``, the partial-knowledge figures), its own entries then set in
place: the same keys, in the same order, as a literal per agent, at less cost.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env._compiled import env_kernels
from coverage_env.geometry.types import Partition

__all__ = ["agent_infos", "failed_infos"]


def agent_infos(
    level: str,
    names: list[str],
    alive: NDArray[np.int64],
    part: Partition,
    max_neighbors: int,
    extra: dict[str, float] | None = None,
) -> dict[str, dict[str, Any]]:
    """The infos of the live agents ``names`` (rows of ``part``; ``alive``: their indices
    into ``possible_agents``) at info level ``level`` (``"full"``, ``"minimal"`` or
    ``"ragged"``); ``extra``: entries every agent's info ends with (partial knowledge)."""
    shared: dict[str, Any] = {
        "cost": part.cost,
        "cost_lower_bound": part.cost_lower_bound,
        "covering_radius": part.covering_radius,
        "failed": False,
    }
    if extra:
        shared.update(extra)
    cost = part.cost_per_agent.tolist()
    out: dict[str, dict[str, Any]] = {}
    tmpl: dict[str, Any]
    if level == "minimal":
        tmpl = {"cost_i": 0.0, **shared}
        copy = tmpl.copy
        for a, ci in zip(names, cost):
            d = copy()
            d["cost_i"] = ci
            out[a] = d
        return out
    cen = part.centroid.copy()
    if level == "ragged":
        nb = alive[part.neighbor_index]  # a fresh array: the infos' views never alias part
        no = part.neighbor_offsets.tolist()
        tmpl = {"mass": 0.0, "centroid": None, "cost_i": 0.0, "neighbors": None, **shared}
        copy = tmpl.copy
        for a, mi, ce, ci, lo, hi in zip(names, part.mass.tolist(), cen, cost, no, no[1:]):
            d = copy()
            d["mass"] = mi
            d["centroid"] = ce
            d["cost_i"] = ci
            d["neighbors"] = nb[lo:hi]
            out[a] = d
        return out
    # fixed shapes: neighbours nearest first, padded with -1 to max_neighbors
    off = part.neighbor_offsets
    padded = np.empty((len(names), max_neighbors), dtype=np.int64)
    env_kernels().pad_neighbors(part.neighbor_index, off, alive, padded)
    mask = padded >= 0
    counts = (off[1:] - off[:-1]).tolist()
    tmpl = {
        "mass": 0.0,
        "centroid": None,
        "cost_i": 0.0,
        "neighbors": None,
        "neighbors_mask": None,
        "num_neighbors": 0,
        **shared,
    }
    copy = tmpl.copy
    for a, mi, ce, ci, pi, mk, ni in zip(
        names, part.mass.tolist(), cen, cost, padded, mask, counts
    ):
        d = copy()
        d["mass"] = mi
        d["centroid"] = ce
        d["cost_i"] = ci
        d["neighbors"] = pi
        d["neighbors_mask"] = mk
        d["num_neighbors"] = ni
        out[a] = d
    return out


def failed_infos(
    level: str, dead: list[str], max_neighbors: int, sensed: bool
) -> dict[str, dict[str, Any]]:
    """Infos of the agents that failed in this step: the keys of the info level, zeros,
    ``failed`` True (so that every agent's info has the same keys and shapes); ``sensed``:
    with the partial-knowledge entries."""
    if level == "ragged":
        return {a: {"failed": True} for a in dead}
    out: dict[str, dict[str, Any]] = {}
    k = max_neighbors
    for a in dead:
        info: dict[str, Any] = {
            "cost_i": 0.0,
            "cost": 0.0,
            "cost_lower_bound": 0.0,
            "covering_radius": 0.0,
            "failed": True,
        }
        if sensed:
            info.update(exploration_ratio=0.0, normalized_cost=0.0)
        if level == "full":
            info.update(
                mass=0.0,
                centroid=np.zeros(2),
                neighbors=np.full(k, -1, dtype=np.int64),
                neighbors_mask=np.zeros(k, dtype=bool),
                num_neighbors=0,
            )
        out[a] = info
    return out
