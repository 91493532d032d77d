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
u = -k (p - C) (saturated by the env at ``max_speed``). Where the believed cell mass is 0,
CoverageControl's rule applies (``empty_cell="vertices"``, the default): the goal is the
mean of the cell's vertices (``VoronoiCell::ComputeFinalCentroid`` in its ``voronoi.cpp``),
which spreads agents over unexplored space; ``empty_cell="stay"`` keeps the agent where it
is. ``decentralized_cvt`` clips its cell W(p_i, R) to the square of side ``window`` centred
at the agent, as CoverageControl's DecentralizedCVT computes the cell on the robot's local
map of side ``LocalMapSize`` (256) only (default 2 R: 256 on the ``lpac`` scenarios;
``window=math.inf``: W(p_i, R) unclipped). With both rules the three baselines end within
a few percent of CoverageControl 1.3.1's on instances it draws (``python -m
benchmarks.coveragecontrol``); with ``empty_cell="stay"`` and no clip, ``centralized_cvt``
ended 1.19 times above its CentralizedCVT on average (3 instances).
``unknown_importance`` (CoverageControl's ``UnknownImportance``) is the density
assumed where nothing has been sensed, as a fraction of the largest value sensed so far (0
by default): with a positive value the CVT variants are drawn toward unexplored space, which
makes them exploring baselines.

Integrals: ``clairvoyant`` reads the env's exact partition (the engine's quadrature, about
1e-6 relative or better); the CVT variants integrate the believed density over the cell by
the midpoint rule on the knowledge raster (:func:`coverage_env.knowledge.raster_centroids`;
``decentralized_cvt``'s clip to its window and the integrals in one compiled pass for all
cells, :func:`coverage_env.knowledge.window_centroids`;
error O(h^2) in the pixel side h, a few 1e-3 relative for the ``lpac`` features at 256
pixels), which is also how CoverageControl integrates (on its 1024 x 1024 map).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.controllers import VELOCITY_COMMAND, Controller, _positive
from coverage_env.knowledge import raster_centroids, window_centroids
from coverage_env.views import AgentView

__all__ = ["Clairvoyant", "CentralizedCVT", "DecentralizedCVT", "EMPTY_CELL_RULES"]

_F = NDArray[np.float64]
EMPTY_CELL_RULES = ("vertices", "stay")  # the goal of an agent whose believed cell mass is 0


class _KnowledgeController(Controller):
    """A law that reads what the team knows (bound to the env by :meth:`bind`)."""

    needs = VELOCITY_COMMAND
    reference_on = ("sensed",)  # training.evaluate's defaults on sensed scenarios
    requires_knowledge = True

    def __init__(
        self, k: float = 4.0, unknown_importance: float = 0.0, empty_cell: str = "vertices"
    ) -> None:
        self.k = _positive("k", k)
        u = unknown_importance
        if isinstance(u, bool) or not isinstance(u, (int, float, np.number)) or not 0 <= u <= 1:
            raise ValueError(f"unknown_importance must be a number in [0, 1], got {u!r}")
        self.unknown_importance = float(u)
        if empty_cell not in EMPTY_CELL_RULES:
            raise ValueError(f"empty_cell must be one of {EMPTY_CELL_RULES}, got {empty_cell!r}")
        self.empty_cell = empty_cell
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

    def _toward(
        self,
        views: list[AgentView],
        centroids: Any,
        fallback: _F | Callable[[NDArray[np.intp]], _F] | None = None,
        pos: _F | None = None,
    ) -> dict[str, Any]:
        """u = -k (p - C) for every agent at once, as actions (``AgentView.command_to_action``
        of the integrators, vectorised). A centroid that is not finite (nothing believed in
        the cell) becomes, under ``empty_cell="vertices"``, the mean of the vertices of the
        agent's cell: ``fallback`` holds those means (m, 2), or computes them for the rows it
        is given (NaN for a cell without vertices); else, or without a cell, u = 0. ``pos``:
        the views' positions (m, 2) when the caller has them."""
        if not views:
            return {}
        if pos is None:
            pos = np.array([v.position for v in views])
        cen = np.array(centroids, dtype=np.float64).reshape(len(views), 2)
        bad = ~np.all(np.isfinite(cen), axis=1)  # nothing believed in the cell
        if self.empty_cell == "vertices" and fallback is not None and bad.any():
            idx = np.flatnonzero(bad)
            fb = fallback(idx) if callable(fallback) else np.asarray(fallback)[idx]
            ok = np.all(np.isfinite(fb), axis=1)
            cen[idx[ok]] = fb[ok]
            bad[idx[ok]] = False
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

    def __init__(self, k: float = 4.0, empty_cell: str = "vertices") -> None:
        super().__init__(k, 0.0, empty_cell)

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        if self._env is None:
            raise ValueError("controller 'clairvoyant' is not bound to an env: call bind(env)")
        part = self._env.partition
        vs = list(views.values())
        if part is None or not vs:
            return {}
        index = {a: i for i, a in enumerate(self._env.agents)}
        rows = np.array([index[v.agent] for v in vs])
        cen = np.where((part.mass[rows] > 0)[:, None], part.centroid[rows], np.nan)
        return self._toward(vs, cen, _vertex_means(part, rows))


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
        return self._toward(vs, cen[rows], _vertex_means(part, rows))


class DecentralizedCVT(_KnowledgeController):
    """Each agent alone: its cell W(p_i, R) from the agents within communication range (its
    view's cell) clipped to the square of side ``window`` centred at it (None: 2 R;
    ``math.inf``: no clip), and the density of its own map, ``unknown_importance``
    elsewhere."""

    name = "decentralized_cvt"

    def __init__(
        self,
        k: float = 4.0,
        unknown_importance: float = 0.0,
        empty_cell: str = "vertices",
        window: float | None = None,
    ) -> None:
        super().__init__(k, unknown_importance, empty_cell)
        if window is not None:
            window = _positive("window", window) if window != math.inf else math.inf
        self.window = window

    def _side(self) -> float:
        if self.window is not None:
            return self.window
        r = self._env.task.knowledge.communication_range
        return math.inf if r is None else 2.0 * float(r)

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        kv = self._knowledge()
        vs = list(views.values())
        if not vs:
            return {}
        index = {a: i for i, a in enumerate(self._env.agents)}
        maps = np.array([index[v.agent] for v in vs])
        if self.unknown_importance == 0:
            unknown: float | _F = 0.0
        else:
            unknown = np.array([self._unknown_value(kv.maps[i], kv.phi) for i in maps])
        cells = [v.cell for v in vs]
        sizes = np.array([c.shape[0] for c in cells])
        offsets = np.zeros(len(vs) + 1, dtype=np.int64)
        np.cumsum(sizes, out=offsets[1:])
        verts = np.concatenate(cells) if offsets[-1] else np.zeros((0, 2))
        pos = np.array([v.position for v in vs], dtype=np.float64)
        # the cell clipped to the window, its integrals and its vertex mean in one pass
        _, cen, vmean = window_centroids(
            verts, offsets, pos, 0.5 * self._side(), kv.maps, maps, kv.phi, kv.raster, unknown
        )
        return self._toward(vs, cen, vmean, pos)


def _vertex_means(part: Any, rows: NDArray[np.intp]) -> Callable[[NDArray[np.intp]], _F]:
    """The mean of the vertices of the partition's cells ``rows[j]``, for the j asked
    (NaN for a cell without vertices)."""

    def means(js: NDArray[np.intp]) -> _F:
        v, o = part.vertices, part.offsets
        out = np.full((js.size, 2), np.nan)
        for n, i in enumerate(rows[js]):
            if o[i + 1] > o[i]:
                out[n] = v[o[i] : o[i + 1]].mean(axis=0)
        return out

    return means


def _clip_boxes(
    verts: _F, offsets: NDArray[np.int64], centers: _F, half: float
) -> tuple[_F, NDArray[np.int64]]:
    """Convex polygons (flat: polygon i is ``verts[offsets[i]:offsets[i + 1]]``) each clipped
    to the square of half-side ``half`` about ``centers[i]``: the clip ``decentralized_cvt``
    applies to its cells (Sutherland-Hodgman on the four sides, compiled; the cells it
    integrates are clipped in :func:`~coverage_env.knowledge.window_centroids` itself).
    Returns the flat clipped polygons and offsets."""
    from coverage_env import _knowledge_kernels as kk

    v, off = kk.clip_squares(
        np.ascontiguousarray(verts, dtype=np.float64), np.asarray(offsets, dtype=np.int64),
        np.ascontiguousarray(centers, dtype=np.float64), float(half),
    )  # fmt: skip
    return v, off
