"""Coverage baselines for the partial-knowledge setting (``knowledge="sensed"``, the ``lpac``
scenarios): the clairvoyant planner and the centralized and decentralized CVT controllers of
CoverageControl (Agarwal, Kumar et al.), on the env's exact geometry.

========================  ===============================================  ==================
name                      what it knows                                    cell
========================  ===============================================  ==================
``clairvoyant``           the true density everywhere                      exact Voronoi V_i
``centralized_cvt``       phi where *some* agent has sensed it             exact Voronoi V_i
``decentralized_cvt``     phi where *this* agent has sensed it (own map)   W(p_i, R) of eq. (5),
                                                                           R = comm. range
========================  ===============================================  ==================

The controllers that read only ``env.agent_views()`` (``lloyd`` and the other laws of
:mod:`baselines.controllers`) know, under ``knowledge="sensed"``, what the agent has sensed
itself: a view's mass and centroid are those of its own map's density (phi where sensed, 0
elsewhere), like ``decentralized_cvt``'s with ``unknown_importance=0``.

Each moves every agent toward the centroid of its cell under the density it believes in,
u = -k (p - C) (saturated by the env at ``max_speed``); an agent whose believed cell mass is
0 stays. ``unknown_importance`` (CoverageControl's ``UnknownImportance``) is the density
assumed where nothing has been sensed, as a fraction of the largest value sensed so far (0
by default): with a positive value the CVT variants are drawn toward unexplored space, which
makes them exploring baselines.

Integrals: ``clairvoyant`` reads the env's exact partition (the engine's quadrature, about
1e-6 relative or better); the CVT variants integrate the believed density over the cell by
the midpoint rule on the knowledge raster (:func:`coverage_env.knowledge.raster_centroids`,
one compiled pass for all cells;
error O(h^2) in the pixel side h, a few 1e-3 relative for the ``lpac`` features at 256
pixels), which is also how CoverageControl integrates (on its 1024 x 1024 map).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.controllers import Controller, _positive
from coverage_env.knowledge import raster_centroids
from coverage_env.views import AgentView

__all__ = ["Clairvoyant", "CentralizedCVT", "DecentralizedCVT"]

_F = NDArray[np.float64]


class _KnowledgeController(Controller):
    """A law that reads what the team knows (bound to the env by :meth:`bind`)."""

    supported_dynamics = ("single_integrator",)
    requires_knowledge = True

    def __init__(self, k: float = 4.0, unknown_importance: float = 0.0) -> None:
        self.k = _positive("k", k)
        u = unknown_importance
        if isinstance(u, bool) or not isinstance(u, (int, float, np.number)) or not 0 <= u <= 1:
            raise ValueError(f"unknown_importance must be a number in [0, 1], got {u!r}")
        self.unknown_importance = float(u)
        self._env: Any = None

    def bind(self, env: Any) -> None:
        self._env = env

    def _knowledge(self) -> Any:
        if self._env is None:
            raise ValueError(
                f"controller {self.name!r} is not bound to an env: run it with baselines.rollout "
                "or call bind(env)"
            )
        kv = self._env.knowledge()
        if kv is None:
            raise ValueError(
                f"controller {self.name!r} needs an env with knowledge='sensed' (e.g. "
                "scenario='lpac'); this env knows the density everywhere"
            )
        return kv

    def __call__(self, view: AgentView) -> NDArray[np.float32]:
        raise ValueError(
            f"controller {self.name!r} acts on all agents at once: call act(env.agent_views())"
        )

    def _unknown_value(self, known: NDArray[np.bool_], phi: _F) -> float:
        if self.unknown_importance == 0 or not known.any():
            return 0.0
        return self.unknown_importance * float(phi[known].max())

    def _toward(self, views: list[AgentView], centroids: Any) -> dict[str, Any]:
        """u = -k (p - C) for every agent at once (0 where nothing is believed in the
        cell), as actions: ``AgentView.command_to_action`` of the integrators, vectorised."""
        if not views:
            return {}
        pos = np.array([v.position for v in views])
        cen = np.asarray(centroids, dtype=np.float64).reshape(len(views), 2)
        bad = ~np.all(np.isfinite(cen), axis=1)  # nothing believed in the cell
        u = np.where(bad[:, None], 0.0, -self.k * (pos - np.where(bad[:, None], 0.0, cen)))
        a = u / views[0].action_scale
        norm = np.hypot(a[:, 0], a[:, 1])
        a = np.where((norm > 1.0)[:, None], a / np.maximum(norm, 1.0)[:, None], a)
        return dict(zip((v.agent for v in views), a.astype(np.float32)))


class Clairvoyant(_KnowledgeController):
    """Lloyd on the true density and the exact partition (an oracle: the upper reference
    of the partial-knowledge task)."""

    name = "clairvoyant"
    requires_knowledge = False  # the true density and the exact partition: any env

    def __init__(self, k: float = 4.0) -> None:
        super().__init__(k, 0.0)

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        if self._env is None:
            raise ValueError("controller 'clairvoyant' is not bound to an env: call bind(env)")
        part = self._env.partition
        vs = list(views.values())
        if part is None or not vs:
            return {}
        index = {a: i for i, a in enumerate(self._env.agents)}
        return self._toward(vs, [part.centroid[index[v.agent]] for v in vs])


class CentralizedCVT(_KnowledgeController):
    """Exact Voronoi cells; the density where any agent has sensed it (the team's union
    map), ``unknown_importance`` elsewhere."""

    name = "centralized_cvt"

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        kv = self._knowledge()
        part = self._env.partition
        vs = list(views.values())
        if part is None or not vs:
            return {}
        index = {a: i for i, a in enumerate(self._env.agents)}
        unknown = self._unknown_value(kv.team, kv.phi)
        rows = np.array([index[v.agent] for v in vs])
        _, cen = raster_centroids(
            part.vertices, part.offsets, kv.team[None], np.zeros(part.n, dtype=np.intp),
            kv.phi, kv.raster, unknown,
        )  # fmt: skip
        return self._toward(vs, cen[rows])


class DecentralizedCVT(_KnowledgeController):
    """Each agent alone: its cell W(p_i, R) from the agents within communication range (its
    view's cell) and the density of its own map, ``unknown_importance`` elsewhere."""

    name = "decentralized_cvt"

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        kv = self._knowledge()
        vs = list(views.values())
        if not vs:
            return {}
        index = {a: i for i, a in enumerate(self._env.agents)}
        maps = np.array([index[v.agent] for v in vs])
        unknown = np.array([self._unknown_value(kv.maps[i], kv.phi) for i in maps])
        sizes = np.array([v.cell.shape[0] for v in vs])
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        verts = np.concatenate([v.cell for v in vs]) if sizes.sum() else np.zeros((0, 2))
        _, cen = raster_centroids(verts, offsets, kv.maps, maps, kv.phi, kv.raster, unknown)
        return self._toward(vs, cen)
