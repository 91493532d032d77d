"""The partial-knowledge baselines (:mod:`baselines.knowledge`) against their definition,
computed agent by agent in plain arrays: the cell (clipped to the window for
``decentralized_cvt``), the believed density's midpoint-rule centroid
(:func:`coverage_env.knowledge.raster_integrals`), the vertex mean of an empty cell, and
u = -k (p - C) saturated at the action bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.knowledge import CentralizedCVT, Clairvoyant, DecentralizedCVT
from coverage_env import voronoi_coverage_v0
from coverage_env.knowledge import raster_integrals


def _clip_square(poly: np.ndarray, c: np.ndarray, half: float) -> np.ndarray:
    """A convex polygon clipped to the square of half-side ``half`` about ``c``."""
    for axis, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
        out = []
        for j in range(poly.shape[0]):
            a, b = poly[j], poly[(j + 1) % poly.shape[0]]
            d, dn = sign * (a[axis] - c[axis]) - half, sign * (b[axis] - c[axis]) - half
            if d <= 0:
                out.append(a)
            if (d < 0 < dn) or (dn < 0 < d):
                out.append(a + d / (d - dn) * (b - a))
        poly = np.array(out).reshape(-1, 2)
    return poly


def _action(view, goal, k):
    if goal is None:
        return np.zeros(2)
    a = -k * (view.position - goal) / view.action_scale
    n = math.hypot(*a)
    return a / n if n > 1 else a


def _reference(ctrl, env, views):
    """Each agent's action from the definition (one agent at a time), and how many agents
    believed their cell empty."""
    kv = env.knowledge()
    part = env.partition
    index = {a: i for i, a in enumerate(env.agents)}
    out, empty = {}, 0
    for name, v in views.items():
        i = index[name]
        if isinstance(ctrl, Clairvoyant):
            cell = part.vertices[part.offsets[i] : part.offsets[i + 1]]
            goal = part.centroid[i] if part.mass[i] > 0 else None
        else:
            own = kv.team if isinstance(ctrl, CentralizedCVT) else kv.maps[i]
            u = ctrl.unknown_importance * float(kv.phi[own].max()) if own.any() else 0.0
            if isinstance(ctrl, CentralizedCVT):
                cell = part.vertices[part.offsets[i] : part.offsets[i + 1]]
            else:
                cell = _clip_square(v.cell, v.position, 0.5 * ctrl._side())
            goal = raster_integrals(cell, own, kv.phi, kv.raster, u)[1]
        if goal is None and cell.shape[0]:
            empty += 1
            goal = cell.mean(axis=0)  # CoverageControl's rule for an empty cell
        out[name] = _action(v, goal, ctrl.k)
    return out, empty


@pytest.mark.parametrize(
    "make",
    [
        lambda: DecentralizedCVT(),
        lambda: DecentralizedCVT(unknown_importance=0.5, window=200.0),
        lambda: DecentralizedCVT(window=math.inf),
        lambda: CentralizedCVT(),
        lambda: CentralizedCVT(unknown_importance=0.3),
        lambda: Clairvoyant(),
    ],
    ids=["decentralized", "decentralized-unknown-window", "decentralized-unclipped",
         "centralized", "centralized-unknown", "clairvoyant"],
)  # fmt: skip
def test_knowledge_baselines_act_as_defined_agent_by_agent(make):
    env = voronoi_coverage_v0.parallel_env(scenario="lpac-small", max_cycles=100)
    env.reset(seed=5)
    ctrl = make()
    ctrl.bind(env)
    empty = 0
    for _ in range(30):
        views = env.agent_views()
        act = ctrl.act(views)
        ref, e = _reference(ctrl, env, views)
        empty += e
        assert act.keys() == ref.keys()
        for a in act:
            np.testing.assert_allclose(act[a], ref[a], rtol=1e-6, atol=1e-6)
        env.step(act)
    if not isinstance(ctrl, Clairvoyant) and ctrl.unknown_importance == 0:
        assert empty > 0  # the empty-cell rule was exercised
