"""The per-step computation of the coverage env over plain arrays.

The PettingZoo env (:mod:`coverage_env.envs.voronoi_coverage`), the centralized Gymnasium
env and any batched vector env compose the same functions, in this order::

    actions (m, 2)  --check_actions-->  finite (m, 2)
                    --advance-------->  AgentState   (clip/saturate, dynamics, projection onto Q,
                                                      coincident agents held back)
                    --evaluate------->  Partition    (true bounded Voronoi partition at t)
                    --sense---------->  SensedCells  (W(p_i, R) of eq. (5); only when sensing
                                                      is limited)
                    --observe-------->  (m, D) float32 observations
                    --rewards-------->  (m,) rewards (:mod:`coverage_env.rewards`)

The env's step runs the first two as one compiled call (:func:`advance_checked`) and takes
the common reward as a float (:func:`reward_values`); both equal the separate functions.

:class:`CoverageConfig` holds every constant these functions need (domain, density,
dynamics model, dt, observation layout, reward kind, sensing). The functions keep no
state and draw no random numbers; the env owns the state and the RNG.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from coverage_env import geometry
from coverage_env.densities import Density
from coverage_env.domain import ConvexPolygon
from coverage_env.dynamics import AgentState, Dynamics
from coverage_env.geometry.types import Partition
from coverage_env.observations import (
    ObservationConfig,
    _build_from_arrays,
    density_scale,
    patch_offsets,
)
from coverage_env.rewards import check_reward_kind, compute_reward_values, compute_rewards

__all__ = [
    "CoverageConfig",
    "SensedCells",
    "check_actions",
    "advance",
    "advance_checked",
    "evaluate",
    "sense",
    "observe",
    "rewards",
    "reward_values",
    "converged",
    "initial_positions",
    "check_sensing_radius",
]

_F = NDArray[np.float64]
_I = NDArray[np.int64]
_NO_ROWS = np.zeros(0, dtype=np.intp)

_KERNELS = None


def _kernels():
    # compiled on first use, so that importing coverage_env does not import numba
    global _KERNELS
    if _KERNELS is None:
        from coverage_env import _env_kernels

        _KERNELS = _env_kernels
    return _KERNELS


def check_sensing_radius(radius: object) -> float | str | None:
    """None (exact cells), a positive finite number R, or ``"adaptive"``."""
    if radius is None or radius == "adaptive":
        return radius  # type: ignore[return-value]
    if isinstance(radius, (bool, str)) or not isinstance(radius, (int, float, np.number)):
        raise ValueError(
            f"sensing_radius must be None, a positive number or 'adaptive', got {radius!r}"
        )
    r = float(radius)
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"sensing_radius must be finite and positive, got {radius!r}")
    return r


@dataclass(frozen=True, eq=False)
class CoverageConfig:
    """Constants of one coverage task (shared by all agents and all steps).

    Attributes
    ----------
    domain : Q.
    density : phi(q, t).
    dynamics : the agents' model (declares its action scale).
    dt : step length.
    observation : the observation layout.
    reward : ``"team"``, ``"local"`` or ``"improvement"``.
    sensing_radius : None (exact cell), R > 0, or ``"adaptive"``.
    subdivisions : quadrature subdivision (None: the density's own choice).
    geometry_method : ``"fast"`` or ``"reference"``.
    min_separation : agents never end a step closer than this (default 1e-6 D).
    phi_scale : normaliser of the density patch (see :func:`density_scale`).
    """

    domain: ConvexPolygon
    density: Density
    dynamics: Dynamics
    dt: float
    observation: ObservationConfig
    reward: str = "team"
    sensing_radius: float | str | None = None
    subdivisions: int | None = None
    geometry_method: str = "fast"
    min_separation: float = -1.0
    phi_scale: float = -1.0
    patch_grid: _F = field(default_factory=lambda: np.zeros((0, 2)))

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and positive, got {self.dt!r}")
        check_reward_kind(self.reward)
        object.__setattr__(self, "sensing_radius", check_sensing_radius(self.sensing_radius))
        if self.geometry_method not in ("fast", "reference"):
            raise ValueError(
                f"geometry_method must be 'fast' or 'reference', got {self.geometry_method!r}"
            )
        if self.subdivisions is not None and (
            isinstance(self.subdivisions, bool)
            or not isinstance(self.subdivisions, (int, np.integer))
            or self.subdivisions < 1
        ):
            raise ValueError(
                f"subdivisions must be None or an integer >= 1, got {self.subdivisions!r}"
            )
        if self.observation.dynamics != self.dynamics.name:
            raise ValueError(
                f"observation config is for {self.observation.dynamics!r}, dynamics is "
                f"{self.dynamics.name!r}"
            )
        if self.min_separation < 0:
            object.__setattr__(self, "min_separation", 1e-6 * self.domain.diameter)
        if self.phi_scale <= 0:
            object.__setattr__(self, "phi_scale", density_scale(self.density, self.domain))
        object.__setattr__(
            self, "patch_grid", patch_offsets(self.observation, self.domain.diameter)
        )
        # the built-in models whose step is the fused compiled pass; -1: call dynamics.step
        dyn = self.dynamics
        fused = type(dyn).step is Dynamics.step and getattr(dyn, "_kind", -1) >= 0
        object.__setattr__(self, "_fused_kind", int(dyn._kind) if fused else -1)

    @property
    def needs_sensed_cells(self) -> bool:
        return self.sensing_radius is not None


@dataclass(frozen=True, eq=False)
class SensedCells:
    """Cells under limited sensing: W(p_i, R_i) for the m agents.

    Attributes
    ----------
    vertices : (V, 2); offsets : (m + 1,); radii : (m,) R_i used.
    neighbor_index, neighbor_offsets : (E,), (m + 1,) the sensed neighbours (agents within
        R_i whose bisector bounds W by an edge), nearest first.
    mass, centroid : (m,), (m, 2) integrals over W (None until computed).
    """

    vertices: _F
    offsets: _I
    radii: _F
    neighbor_index: _I
    neighbor_offsets: _I
    mass: _F | None = None
    centroid: _F | None = None


def check_actions(actions: _F) -> NDArray[np.intp]:
    """Row indices of actions (m, 2) that are not finite (empty when all are)."""
    if np.isfinite(actions).all():
        return _NO_ROWS
    return np.flatnonzero(~np.isfinite(actions).all(axis=1))


def advance(cfg: CoverageConfig, state: AgentState, actions: _F) -> AgentState:
    """Apply finite actions (m, 2): clip and saturate, integrate the dynamics for ``dt``,
    project onto Q, and hold back agents that would coincide."""
    return cfg.dynamics.step(state, actions, cfg.dt, cfg.domain, cfg.min_separation)


def advance_checked(cfg: CoverageConfig, state: AgentState, actions: _F) -> tuple[AgentState, int]:
    """:func:`check_actions` and :func:`advance` in one pass for one env.

    Returns ``(new_state, -1)``, or ``(state, i)`` with ``i`` the first row of ``actions``
    (m, 2) that is not finite (nothing is computed then). For the built-in dynamics models
    this is a single compiled call (the same arithmetic as
    :meth:`Dynamics.step <coverage_env.dynamics.Dynamics.step>`); otherwise it calls the
    two functions.
    """
    p = state.positions
    kind = cfg._fused_kind  # type: ignore[attr-defined]
    if (
        kind < 0
        or p.ndim != 2
        or not isinstance(actions, np.ndarray)
        or actions.dtype != np.float64
        or actions.shape != p.shape
    ):
        bad = check_actions(actions)
        if bad.size:
            return state, int(bad[0])
        return advance(cfg, state, actions), -1
    m = p.shape[0]
    dyn = cfg.dynamics
    dom = cfg.domain
    out_p = np.empty((m, 2))
    out_v = np.empty((m, 2))
    out_h = np.empty(m)
    sep = cfg.min_separation
    bad = _kernels().step_agents(
        kind,
        p,
        state.velocities,
        state.headings,
        actions,
        cfg.dt,
        dyn._scale0,
        dyn._scale1,
        dyn.max_speed,
        dom.edge_normals,
        dom.edge_offsets,
        dom.vertices,
        sep * sep if sep > 0 else 0.0,
        out_p,
        out_v,
        out_h,
        np.empty(m, dtype=np.bool_),
    )
    if bad >= 0:
        return state, int(bad)
    return AgentState(out_p, out_v, out_h), -1


def evaluate(
    cfg: CoverageConfig,
    positions: _F,
    t: float,
    *,
    compute_mec: bool = False,
    compute_rates: bool = False,
) -> Partition:
    """The true partition of Q by ``positions`` (m, 2) at time t (MEC and rates only on
    request, they cost extra)."""
    return geometry.partition(
        positions,
        cfg.domain,
        cfg.density,
        t,
        subdivisions=cfg.subdivisions,
        method=cfg.geometry_method,
        compute_mec=compute_mec,
        compute_rates=compute_rates,
    )


def sense(
    cfg: CoverageConfig, positions: _F, t: float, *, integrals: bool = False
) -> SensedCells | None:
    """W(p_i, R_i) for all agents (None under exact sensing); with ``integrals`` also the
    mass and centroid of each sensed cell."""
    if cfg.sensing_radius is None:
        return None
    v, o, r, ni, no = geometry.sensed_cells(
        positions, cfg.domain, cfg.sensing_radius, return_neighbors=True
    )
    mass = cen = None
    if integrals:
        mass, cen, _, _, _ = geometry.cell_integrals(
            v, o, positions, cfg.density, t, cfg.subdivisions
        )
    return SensedCells(v, o, np.asarray(r, dtype=np.float64), ni, no, mass, cen)


def observe(
    cfg: CoverageConfig,
    state: AgentState,
    part: Partition,
    sensed: SensedCells | None,
    t: float,
    *,
    total_mass: float | None = None,
) -> NDArray[np.float32]:
    """Observations (m, D) float32 of the m agents (layout in :mod:`coverage_env.observations`).

    ``total_mass`` is ``part.mass.sum()`` when the caller has it already (None: summed here).
    """
    radii: _F | None = None
    mass: _F | None
    cen: _F | None
    if sensed is None:
        verts, offs = part.vertices, part.offsets
        nbi, nbo = part.neighbor_index, part.neighbor_offsets
        mass, cen = part.mass, part.centroid
    else:
        verts, offs, radii = sensed.vertices, sensed.offsets, sensed.radii
        nbi, nbo = sensed.neighbor_index, sensed.neighbor_offsets
        mass, cen = sensed.mass, sensed.centroid
    # the arrays go to the compiled passes as they are (any real dtype and layout compiles;
    # the partition's own float64 / int64 arrays need no conversion)
    return _build_from_arrays(
        cfg.observation,
        cfg.domain,
        cfg.density,
        state.positions,
        state.velocities,
        state.headings,
        verts,
        offs,
        nbi,
        nbo,
        radii,
        mass,
        cen,
        float(part.mass.sum()) if total_mass is None else float(total_mass),
        t,
        cfg.dynamics.max_speed,
        cfg.phi_scale,
        cfg.patch_grid,
    )


def rewards(cfg: CoverageConfig, part: Partition, previous_cost: float | None) -> _F:
    """Rewards (m,) of the live agents from the true partition."""
    return compute_rewards(
        cfg.reward,
        part.cost,
        part.cost_per_agent,
        float(part.mass.sum()),
        cfg.domain.area,
        previous_cost,
    )


def reward_values(
    cfg: CoverageConfig,
    part: Partition,
    previous_cost: float | None,
    *,
    total_mass: float | None = None,
) -> float | _F:
    """:func:`rewards` without the broadcast: a float when every agent gets the same reward
    (``"team"``, ``"improvement"``), else the (m,) array. ``total_mass`` as in
    :func:`observe`."""
    return compute_reward_values(
        cfg.reward,
        part.cost,
        part.cost_per_agent,
        float(part.mass.sum()) if total_mass is None else float(total_mass),
        cfg.domain.area,
        previous_cost,
    )


def converged(part: Partition, tol: float, diameter: float) -> bool:
    """True when every agent is within ``tol * diameter`` of its cell's centroid."""
    d = part.points - part.centroid
    return bool(np.max(np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)) <= tol * diameter)


def initial_positions(
    domain: ConvexPolygon,
    n: int,
    rng: np.random.Generator,
    mode: str = "uniform",
    *,
    corner: int | None = None,
    cluster_radius: float = 0.1,
    min_separation: float = 0.0,
) -> _F:
    """Starting positions (n, 2) drawn from ``rng``.

    ``"uniform"``: uniform in Q. ``"clustered"``: uniform in the part of Q within
    ``cluster_radius * D`` of a point 20 % of the way from a vertex of Q (``corner``; drawn
    from ``rng`` when None) to Q's centroid. Draws are repeated until all pairwise distances
    exceed ``min_separation``.
    """
    if mode not in ("uniform", "clustered"):
        raise ValueError(
            f"initial_positions must be 'uniform', 'clustered' or an array, got {mode!r}"
        )
    k = domain.n_vertices
    if corner is not None and not (0 <= corner < k):
        raise ValueError(f"cluster_corner must be in [0, {k}), got {corner!r}")
    for _ in range(100):
        if mode == "uniform":
            p = domain.sample_uniform(rng, n)
        else:
            c = int(rng.integers(k)) if corner is None else int(corner)
            center = domain.vertices[c] + 0.2 * (domain.centroid - domain.vertices[c])
            rad = cluster_radius * domain.diameter
            chunks: list[_F] = []
            got = 0
            while got < n:
                r = rad * np.sqrt(rng.random(2 * n + 8))
                a = 2.0 * np.pi * rng.random(2 * n + 8)
                q = center + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
                q = q[domain.contains(q, tol=0.0)]
                chunks.append(q)
                got += q.shape[0]
            p = np.concatenate(chunks)[:n]
        if n < 2 or min_separation <= 0:
            return p
        d = p[:, None, :] - p[None, :, :]
        d2 = np.einsum("ijk,ijk->ij", d, d)
        np.fill_diagonal(d2, np.inf)
        if d2.min() > min_separation**2:
            return p
    raise ValueError(f"could not draw {n} separated starting positions")  # pragma: no cover
