"""Partial knowledge of the density (``knowledge="sensed"``): each agent's map of where it
has sensed phi, for B envs, and what the observations read of it.

:class:`KnowledgeState` owns the arrays: ``known`` (B, m, H, W) bool, each agent's map on
the :class:`~coverage_env.knowledge.Raster` of Q; ``team_known`` (B, H, W) the union over
the team; ``phi_px`` (B, H, W) each episode's phi at the pixel centres; ``explored`` (B,)
the mass the team has sensed, ``total_px`` (B,) the mass on the raster and ``phi_max`` (B,)
the largest pixel value (the maps' scale). Sensing (:meth:`KnowledgeState.sense`: each
agent's footprint, then the merges along the communication graph with ``share_maps``)
writes ``known``, ``team_known`` and ``explored`` in place; the observation passes
(:meth:`~KnowledgeState.mask_patch`, :meth:`~KnowledgeState.mask_mass_centroid`,
:meth:`~KnowledgeState.with_maps`) read them and never the true density where an agent has
not sensed it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.state import Declared
from coverage_env.geometry.batched import BatchedPartition, run_on_threads
from coverage_env.geometry.types import Partition
from coverage_env.knowledge import (
    KnowledgeConfig,
    Raster,
    communication_graph,
    mask_patch,
    merge_maps,
    raster_centroids,
    sense,
)
from coverage_env.observations import build_maps, observation_layout

__all__ = ["KnowledgeState"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]


class KnowledgeState(Declared):
    """The knowledge maps of B envs of m agents (see the module docstring).

    Parameters
    ----------
    config : the shared constants (domain, observation layout, sensing).
    knowledge : the :class:`~coverage_env.knowledge.KnowledgeConfig` (``sensed``).
    maps : the egocentric map spec (``observation="maps"``/``"maps_flat"``) or None.
    num_envs, n_agents : B and the team at reset.
    """

    STATE = ("known", "team_known", "phi_px", "explored", "total_px", "phi_max")
    SETTINGS = ("config", "spec", "raster", "maps", "map_dim", "num_envs")

    def __init__(
        self,
        config: core.CoverageConfig,
        knowledge: KnowledgeConfig,
        maps: Any,
        num_envs: int,
        n_agents: int,
    ) -> None:
        self.config = config
        self.spec = knowledge
        self.num_envs = int(num_envs)
        self.maps = maps
        self.map_dim = 0 if maps is None else int(maps.flat_size)
        self.raster = Raster.of(config.domain, knowledge.resolution)
        H, W = self.raster.shape
        B = self.num_envs
        self.known: NDArray[np.bool_] = np.zeros((B, n_agents, H, W), dtype=bool)
        self.team_known: NDArray[np.bool_] = np.zeros((B, H, W), dtype=bool)
        self.phi_px: _F = np.zeros((B, H, W))
        self.explored: _F = np.zeros(B)  # mass the team has sensed
        self.total_px: _F = np.ones(B)  # mass on the raster
        self.phi_max: _F = np.ones(B)  # largest phi on the raster (the maps' scale)

    # ------------------------------------------------------------------ episodes
    def reset(
        self, idx: NDArray[np.intp], configs: list[core.CoverageConfig], n_agents: int
    ) -> None:
        """Empty maps for envs ``idx`` (teams of ``n_agents``), each with the pixels of its
        episode's density (``configs[b]``)."""
        if self.known.shape[1] != n_agents:  # the team changed size in the last episode
            self.known = np.zeros((self.num_envs, n_agents, *self.known.shape[2:]), dtype=bool)
        self.known[idx] = False
        self.team_known[idx] = False
        self.explored[idx] = 0.0
        for b in idx:
            self.phi_px[b] = self.phi_pixels(configs[b])
            self.total_px[b] = float(self.phi_px[b].sum())
            self.phi_max[b] = float(self.phi_px[b].max())

    def phi_pixels(self, cfg: core.CoverageConfig) -> _F:
        """phi at the raster's pixel centres (0 outside Q)."""
        r = self.raster
        vals = np.asarray(cfg.density(r.centers.reshape(-1, 2), 0.0), dtype=np.float64)
        return np.where(r.inside, vals.reshape(r.shape), 0.0)

    def follow_team(self, src: _I) -> None:
        """The team of env 0 changed (B = 1): row k of the new team was row ``src[k]``
        (-1: a newcomer, who starts with an empty map); survivors keep their maps."""
        old = self.known[0]
        out = np.zeros((src.size, *old.shape[1:]), dtype=bool)
        kept = src >= 0
        out[kept] = old[src[kept]]
        self.known = out[None]

    def drop_team(self) -> None:
        """The whole team of env 0 failed: no maps left (B = 1)."""
        self.known = self.known[:, :0]

    # ------------------------------------------------------------------ sensing
    def sense(self, positions: _F, envs: NDArray[np.intp]) -> None:
        """Every agent of the envs ``envs`` (rows of ``positions``) senses its footprint;
        with ``share_maps`` the maps are then merged along the communication graph."""
        kn = self.spec
        for k, b in enumerate(envs):
            maps = self.known[b]
            self.explored[b] += sense(
                maps, positions[k], self.raster, kn, self.team_known[b], self.phi_px[b]
            )
            if kn.share_maps:
                adj = communication_graph(positions[k], kn.communication_range)
                self.known[b] = merge_maps(maps, adj)

    def exploration_ratio(self) -> _F:
        """(B,) share of each env's mass that its team has sensed."""
        ok = self.total_px > 0
        return np.where(ok, self.explored / np.where(ok, self.total_px, 1.0), 0.0)

    def believed_integrals(
        self, b: int, positions: _F, verts: _F, offsets: _I
    ) -> tuple[_F, _F, _F]:
        """What each agent of env ``b`` believes of its cell (``verts``/``offsets``, one
        per row of ``positions``): the density of its own knowledge map (phi where it has
        sensed, 0 elsewhere) integrated by the midpoint rule on the raster. Returns masses
        (m,), centroids (m, 2) (p_i where the mass is 0) and the mass (m,) of that density
        over all of Q."""
        m = positions.shape[0]
        known, phi = self.known[b], self.phi_px[b]
        mass, cen = raster_centroids(
            verts, offsets, known, np.arange(m, dtype=np.intp), phi, self.raster
        )
        cen = np.where(np.isfinite(cen), cen, positions)
        h2 = self.raster.pixel * self.raster.pixel
        total = np.array([float(phi[known[i]].sum()) * h2 for i in range(m)])
        return mass, cen, total

    # ------------------------------------------------------------------ observations
    def observe(
        self,
        obs: NDArray[np.float32],
        state: AgentState,
        envs: NDArray[np.intp],
        part: BatchedPartition | None,
        single: Partition | None,
        last_sensed: Any,
        threaded: Callable[[int], bool],
    ) -> NDArray[np.float32]:
        """``obs`` of the agents of ``state`` (rows: the envs ``envs``) as their maps say,
        after this step's sensing: the density patch and the mass/centroid blocks masked,
        the egocentric maps in front (a new array with maps, else ``obs`` written)."""
        self.mask_patch(obs, state, envs)
        self.mask_mass_centroid(obs, state, envs, part, single, last_sensed)
        return self.with_maps(obs, state, envs, threaded)

    def mask_patch(self, obs: NDArray[np.float32], state: AgentState, envs: _I) -> None:
        """Hide, in the density patch, the sample points the agent has not sensed (value 0,
        ``density_known`` 0); points outside Q keep their -1."""
        lay = observation_layout(self.config.observation)
        if "density_known" not in lay:
            return
        grid = self.config.patch_grid  # (k2, 2) in the agent frame
        rot = self.config.observation.rotates
        for k, b in enumerate(envs):
            mask_patch(obs[k], lay["density_patch"], lay["density_known"], self.known[b],
                       state.positions[k], state.headings[k] if rot else None, grid,
                       self.raster)  # fmt: skip

    def mask_mass_centroid(
        self,
        obs: NDArray[np.float32],
        state: AgentState,
        envs: _I,
        part: BatchedPartition | None,
        single: Partition | None,
        last_sensed: Any,
    ) -> None:
        """The ``mass`` and ``centroid`` blocks (``include_mass_centroid``) from what each
        agent has sensed (:meth:`believed_integrals` over its observed cell: M_i / its
        known mass of Q, and (C_i - p_i) / L in the agent frame), never from the true
        density. ``last_sensed``: the (positions, t, SensedCells) of the last one-env
        evaluation (its cells serve when they are of ``state``)."""
        cfg = self.config
        lay = observation_layout(cfg.observation)
        if "mass" not in lay:
            return
        inv = 1.0 / cfg.observation.scale(cfg.domain.diameter)
        for k, b in enumerate(envs):
            p = state.positions[k]
            if cfg.sensing_radius is not None:
                last = last_sensed
                if single is not None and last is not None and last[0] is state.positions:
                    sc = last[2]
                else:
                    sc = core.sense(cfg, p, 0.0)
                verts, offs = sc.vertices, sc.offsets
            else:
                cell = single if single is not None else cast(BatchedPartition, part).env(k)
                verts, offs = cell.vertices, cell.offsets
            mass, cen, total = self.believed_integrals(int(b), p, verts, offs)
            with np.errstate(invalid="ignore", divide="ignore"):
                fm = np.where(total > 0, mass / np.where(total > 0, total, 1.0), 0.0)
            d = (cen - p) * inv
            if cfg.observation.rotates:
                c, sn = np.cos(state.headings[k]), np.sin(state.headings[k])
                d = np.stack([c * d[:, 0] + sn * d[:, 1], c * d[:, 1] - sn * d[:, 0]], axis=1)
            obs[k][:, lay["mass"]] = np.clip(np.nan_to_num(fm), 0.0, 1.0)[:, None]
            obs[k][:, lay["centroid"]] = np.clip(d, -1.0, 1.0)

    def with_maps(
        self,
        obs: NDArray[np.float32],
        state: AgentState,
        envs: NDArray[np.intp],
        threaded: Callable[[int], bool],
    ) -> NDArray[np.float32]:
        """``obs`` (Bs, m, D) with the egocentric maps of the agents of ``state`` (rows:
        the envs ``envs``) in front, (Bs, m, C K K + D), from the maps as sensed after this
        step (``observation="maps"``/``"maps_flat"``; ``obs`` itself otherwise)."""
        if self.maps is None:
            return obs
        Bs, m = obs.shape[:2]
        full = np.empty((Bs, m, self.map_dim + obs.shape[2]), dtype=np.float32)
        full[..., self.map_dim :] = obs
        r = self.raster
        inv = 1.0 / np.where(self.phi_max > 0, self.phi_max, 1.0)
        rows = np.asarray(envs, dtype=np.int64)
        known, phi, maps = self.known, self.phi_px, self.maps

        def chunk(b0: int, b1: int) -> None:
            build_maps(
                full[b0:b1], maps, state.positions[b0:b1], state.headings[b0:b1], known, phi,
                r.inside, r.origin, r.pixel, inv, rows[b0:b1],
            )  # fmt: skip

        if threaded(Bs):  # the kernel releases the GIL
            run_on_threads(chunk, Bs)
        else:
            chunk(0, Bs)
        return full
