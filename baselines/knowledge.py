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
the midpoint rule on the knowledge raster (:func:`coverage_env.knowledge.raster_centroids`,
one compiled pass for all cells;
error O(h^2) in the pixel side h, a few 1e-3 relative for the ``lpac`` features at 256
pixels), which is also how CoverageControl integrates (on its 1024 x 1024 map).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.controllers import Controller, _positive
from coverage_env.knowledge import raster_centroids
from coverage_env.views import AgentView

__all__ = ["Clairvoyant", "CentralizedCVT", "DecentralizedCVT", "EMPTY_CELL_RULES"]

_F = NDArray[np.float64]
EMPTY_CELL_RULES = ("vertices", "stay")  # the goal of an agent whose believed cell mass is 0


class _KnowledgeController(Controller):
    """A law that reads what the team knows (bound to the env by :meth:`bind`)."""

    supported_dynamics = ("single_integrator",)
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
        self, views: list[AgentView], centroids: Any, cells: list[_F] | None = None
    ) -> dict[str, Any]:
        """u = -k (p - C) for every agent at once, as actions (``AgentView.command_to_action``
        of the integrators, vectorised). A centroid that is not finite (nothing believed in
        the cell) becomes the mean of the vertices of ``cells[i]`` under
        ``empty_cell="vertices"``, else u = 0."""
        if not views:
            return {}
        pos = np.array([v.position for v in views])
        cen = np.array(centroids, dtype=np.float64).reshape(len(views), 2)
        bad = ~np.all(np.isfinite(cen), axis=1)  # nothing believed in the cell
        if self.empty_cell == "vertices" and cells is not None and bad.any():
            for i in np.flatnonzero(bad):
                if cells[i].shape[0]:
                    cen[i] = cells[i].mean(axis=0)
                    bad[i] = False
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
        return self._toward(vs, cen, _cells(part, rows))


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
        return self._toward(vs, cen[rows], _cells(part, rows))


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
        unknown = np.array([self._unknown_value(kv.maps[i], kv.phi) for i in maps])
        sizes = np.array([v.cell.shape[0] for v in vs])
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        verts = np.concatenate([v.cell for v in vs]) if sizes.sum() else np.zeros((0, 2))
        half = 0.5 * self._side()
        if half != math.inf:
            pos = np.array([v.position for v in vs], dtype=np.float64)
            verts, offsets = _clip_boxes(verts, offsets, pos, half)
        _, cen = raster_centroids(verts, offsets, kv.maps, maps, kv.phi, kv.raster, unknown)
        cells = [verts[offsets[i] : offsets[i + 1]] for i in range(len(vs))]
        return self._toward(vs, cen, cells)


def _cells(part: Any, rows: NDArray[np.intp]) -> list[_F]:
    """The partition's cells ``rows`` as (k, 2) arrays."""
    v, o = part.vertices, part.offsets
    return [v[o[i] : o[i + 1]] for i in rows]


def _clip_boxes(
    verts: _F, offsets: NDArray[np.int64], centers: _F, half: float
) -> tuple[_F, NDArray[np.int64]]:
    """Convex polygons (flat: polygon i is ``verts[offsets[i]:offsets[i + 1]]``) each clipped
    to the square of half-side ``half`` about ``centers[i]`` (Sutherland-Hodgman on the
    four sides, all polygons at once). Returns the flat clipped polygons and offsets."""
    v = np.asarray(verts, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.int64)
    m = off.shape[0] - 1
    for axis, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
        cnt = np.diff(off)
        pid = np.repeat(np.arange(m), cnt)
        d = sign * (v[:, axis] - centers[pid, axis]) - half  # inside: d <= 0
        if np.all(d <= 0):
            continue
        nxt = np.arange(v.shape[0]) + 1
        full = cnt > 0
        nxt[off[1:][full] - 1] = off[:-1][full]  # each polygon's last vertex -> its first
        ins = d <= 0
        dn = d[nxt]
        cross = ((d < 0) & (dn > 0)) | ((d > 0) & (dn < 0))  # a vertex on the side: itself only
        den = d - dn
        t = np.divide(d, den, out=np.zeros_like(d), where=cross)
        cut = v + t[:, None] * (v[nxt] - v)
        keep = np.stack([ins, cross], axis=1)  # per vertex: itself, then its edge's crossing
        v = np.stack([v, cut], axis=1)[keep]
        counts = np.bincount(pid, weights=keep.sum(axis=1), minlength=m).astype(np.int64)
        off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return v, off
