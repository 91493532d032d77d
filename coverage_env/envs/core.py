"""The per-step computation of the coverage env over plain arrays.

:class:`~coverage_env.envs.batch.BatchCore` (the simulation core behind the PettingZoo
env, the vector env, the centralized twin and the SB3 bridges) composes these functions,
in this order::

    actions (B, m, 2)  --advance_batch--->  AgentState   (finite check, clip/saturate,
                                                          dynamics, projection onto Q,
                                                          coincident agents held back:
                                                          one compiled call)
                       --evaluate-------->  Partition    (true bounded Voronoi partition)
                       --sense----------->  SensedCells  (W(p_i, R) of eq. (5); only under
                                                          limited sensing)
                       --observe--------->  (m, D) float32 observations
                       --batch_rewards--->  rewards      (the Reward objects of
                                                          :mod:`coverage_env.rewards`)
                       --converged_batch->  (B,) done    (the one convergence rule)

and draws starting positions with :func:`initial_positions` through the :class:`Start`
objects. :func:`advance_checked`, :func:`rewards`, :func:`reward_values` and
:func:`converged` are the same functions for one env.

:class:`CoverageConfig` holds every constant these functions need (domain, density,
dynamics model, dt, observation layout, reward, sensing, quadrature). The functions keep no
state and draw no random numbers; the core owns the state and the generators.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env import geometry
from coverage_env._compiled import env_kernels
from coverage_env.densities import Density
from coverage_env.domain import ConvexPolygon
from coverage_env.dynamics import AgentState, Dynamics
from coverage_env.geometry.prepared import Prepared
from coverage_env.geometry.types import Partition
from coverage_env.observations import (
    ObservationConfig,
    _build_from_arrays,
    density_scale,
    observation_size,
    patch_offsets,
)
from coverage_env.rewards import (
    Reward,
    RewardContext,
    compute_reward_values,
    compute_rewards,
    make_reward,
)

__all__ = [
    "CoverageConfig",
    "SensedCells",
    "check_actions",
    "advance",
    "advance_checked",
    "advance_batch",
    "batch_rewards",
    "converged_batch",
    "closest_pair",
    "observation_size",
    "evaluate",
    "sense",
    "observe",
    "rewards",
    "reward_values",
    "converged",
    "initial_positions",
    "Start",
    "UniformStart",
    "ClusteredStart",
    "FixedStart",
    "check_sensing_radius",
]

_F = NDArray[np.float64]
_I = NDArray[np.int64]
_NO_ROWS = np.zeros(0, dtype=np.intp)

_kernels = env_kernels  # compiled on first use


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
    density : phi(q, t). A static density's parameters are read once, when the config is
        built (its compiled form serves every step): change a density by building a new env
        (or config), not by editing its arrays in place.
    dynamics : the agents' model (declares its action scale).
    dt : step length.
    observation : the observation layout.
    reward : ``"team"``, ``"local"``, ``"improvement"`` or a
        :class:`~coverage_env.rewards.Reward` (its name is then ``reward.name``).
    sensing_radius : None (exact cell), R > 0, or ``"adaptive"``.
    subdivisions : quadrature subdivision (None: the density's own choice).
    integration_tol : relative tolerance of the density integrals (None: the geometry's
        default, ``coverage_env.geometry.DEFAULT_TOL``).
    performance : f(d) of eq. (1): ``"d2"`` (the paper's default) or ``("power", alpha)``,
        alpha >= 1 (a :class:`~coverage_env.geometry.performance.Performance` after
        validation); the cost, the rewards and the gradient follow it.
    geometry_method : ``"fast"`` or ``"reference"``.
    weights : None, or (n,) power-partition weights w_i of the n possible agents: the cells
        are {q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j} (f = d^2, exact cells only) and
        H_V uses the power distance (:mod:`coverage_env.geometry.power`).
    min_separation : agents never end a step closer than this (default 1e-6 D).
    phi_scale : normaliser of the density patch (see :func:`density_scale`).
    """

    domain: ConvexPolygon
    density: Density
    dynamics: Dynamics
    dt: float
    observation: ObservationConfig
    reward: str | Reward = "team"
    sensing_radius: float | str | None = None
    subdivisions: int | None = None
    integration_tol: float | None = None
    performance: Any = "d2"
    geometry_method: str = "fast"
    weights: _F | None = None
    min_separation: float = -1.0
    phi_scale: float = -1.0
    patch_grid: _F = field(default_factory=lambda: np.zeros((0, 2)))
    reward_fn: Reward = field(default=None, init=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and positive, got {self.dt!r}")
        object.__setattr__(self, "reward_fn", make_reward(self.reward))
        object.__setattr__(self, "sensing_radius", check_sensing_radius(self.sensing_radius))
        if self.geometry_method not in ("fast", "reference"):
            raise ValueError(
                f"geometry_method must be 'fast' or 'reference', got {self.geometry_method!r}"
            )
        from coverage_env.geometry.performance import as_performance

        try:
            object.__setattr__(self, "performance", as_performance(self.performance))
        except (ValueError, TypeError) as err:
            raise ValueError(f"performance: {err}") from None
        # the geometry's own rules: subdivisions in 1 .. 16, tol in [1e-12, 1] or inf; the
        # prepared entry holds the checked tolerance, f's exponent and a static density's
        # compiled form (t-independent), so a step checks nothing again
        from coverage_env.geometry.quadrature import check_subdivisions

        if self.subdivisions is not None:
            check_subdivisions(self.subdivisions)
        tol = self.integration_tol
        try:
            prepared = Prepared(
                self.domain, self.density, subdivisions=self.subdivisions, tol=tol,
                performance=self.performance,
            )  # fmt: skip
        except ValueError as err:
            msg = str(err)
            raise ValueError(f"integration_{msg}" if msg.startswith("tol:") else msg) from None
        object.__setattr__(self, "_tol_kwargs", {} if tol is None else {"tol": float(tol)})
        object.__setattr__(self, "_prepared", prepared)
        object.__setattr__(self, "_form", prepared.form)
        # what evaluate() calls for this config when it takes the prepared entry, else None
        direct = prepared if self.weights is None and self.geometry_method == "fast" else None
        object.__setattr__(self, "_direct", direct)
        if self.observation.dynamics != self.dynamics.name:
            raise ValueError(
                f"observation config is for {self.observation.dynamics!r}, dynamics is "
                f"{self.dynamics.name!r}"
            )
        if self.min_separation < 0:
            object.__setattr__(self, "min_separation", 1e-6 * self.domain.diameter)
        sep = self.min_separation
        object.__setattr__(self, "_sep2", sep * sep if sep > 0 else 0.0)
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
    def tol_kwargs(self) -> dict[str, Any]:
        """``{"tol": integration_tol}`` for the geometry calls, or nothing (its default)."""
        return self._tol_kwargs  # type: ignore[attr-defined,no-any-return]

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
    """:func:`check_actions` and :func:`advance` in one pass for one env (``state`` (m,),
    ``actions`` (m, 2)): :func:`advance_batch` at B = 1.

    Returns ``(new_state, -1)``, or ``(state, i)`` with ``i`` the first row of ``actions``
    that is not finite (nothing is computed then).
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.shape != state.positions.shape:
        rows = check_actions(a)
        if rows.size:
            return state, int(rows[0])
        return advance(cfg, state, a), -1
    one = AgentState(state.positions[None], state.velocities[None], state.headings[None])
    new, bad = advance_batch(cfg, one, a[None])
    if bad >= 0:
        return state, bad
    return AgentState(new.positions[0], new.velocities[0], new.headings[0]), -1


def advance_batch(cfg: CoverageConfig, state: AgentState, actions: _F) -> tuple[AgentState, int]:
    """The one move of every env front-end: :func:`check_actions` and :func:`advance` for
    B envs at once (``state`` of batch shape (B, m), ``actions`` (B, m, 2)).

    Returns ``(new_state, -1)``, or ``(state, b * m + i)`` for the first non-finite action
    (env b, agent i; nothing is computed then). For the built-in dynamics models this is one
    compiled call over all envs; otherwise :func:`advance` runs per env. The state passed in
    is never modified.
    """
    p = state.positions
    B, m = p.shape[0], p.shape[1]
    kind = cfg._fused_kind  # type: ignore[attr-defined]
    a = np.ascontiguousarray(actions, dtype=np.float64)
    if kind < 0:
        bad = check_actions(a.reshape(B * m, 2))
        if bad.size:
            return state, int(bad[0])
        steps = [advance(cfg, AgentState(p[b], state.velocities[b], state.headings[b]), a[b])
                 for b in range(B)]  # fmt: skip
        return AgentState(
            np.stack([s.positions for s in steps]),
            np.stack([s.velocities for s in steps]),
            np.stack([s.headings for s in steps]),
        ), -1
    dyn = cfg.dynamics
    dom = cfg.domain
    out_p = np.empty((B, m, 2))
    out_v = np.empty((B, m, 2))
    out_h = np.empty((B, m))
    bad = _kernels().step_envs(
        kind,
        p,
        state.velocities,
        state.headings,
        a,
        cfg.dt,
        dyn._scale0,
        dyn._scale1,
        dyn.max_speed,
        dom.edge_normals,
        dom.edge_offsets,
        dom.vertices,
        cfg._sep2,  # type: ignore[attr-defined]
        out_p,
        out_v,
        out_h,
        np.empty((B, m), dtype=np.bool_),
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
    agents: NDArray[np.int64] | None = None,
) -> Partition:
    """The true partition of Q by ``positions`` (m, 2) at time t (MEC and rates only on
    request, they cost extra); ``agents`` (m,): which of the n possible agents the rows are
    (for their weights; None: all n, in order)."""
    w = cfg.weights
    prepared: Prepared | None = cfg._direct  # type: ignore[attr-defined]
    if prepared is not None:  # no weights, the fast method
        # the prepared entry: the config's arguments were checked when it was built (the
        # kernel itself refuses a point that is not finite or outside Q)
        return prepared.partition(
            positions, float(t), compute_mec=compute_mec, compute_rates=compute_rates
        )
    return geometry.partition(
        positions,
        cfg.domain,
        cfg.density,
        t,
        subdivisions=cfg.subdivisions,
        method=cfg.geometry_method,
        compute_mec=compute_mec,
        compute_rates=compute_rates,
        performance=cfg.performance,
        weights=None if w is None else (w if agents is None else w[agents]),
        **cfg.tol_kwargs,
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
            v, o, positions, cfg.density, t, cfg.subdivisions, **cfg.tol_kwargs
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
        cfg._form,  # type: ignore[attr-defined]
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


def batch_rewards(
    kind: str | Reward,
    cost: _F | float,
    cost_per_agent: _F,
    total_mass: _F | float,
    area: float,
    previous_cost: _F | float | None,
    context: RewardContext | None = None,
) -> _F:
    """The rewards of B envs: (B,) the common reward of each env (``"team"``,
    ``"improvement"``) or (B, m) per agent (``"local"``, ``"difference"``): the
    :class:`~coverage_env.rewards.Reward` object of ``kind`` (see
    :mod:`coverage_env.rewards`); for one env the same with the B axis dropped."""
    r = make_reward(kind)
    if r.needs_context:
        return r(cost, cost_per_agent, total_mass, area, previous_cost, context)
    return r(cost, cost_per_agent, total_mass, area, previous_cost)


def converged_batch(points: _F, centroid: _F, tol: float, diameter: float) -> NDArray[np.bool_]:
    """The one convergence rule, for B envs (``points``, ``centroid`` (B, m, 2)): (B,) True
    where every agent is within ``tol * diameter`` of its cell's centroid."""
    d = points - centroid
    return np.asarray(np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2).max(axis=-1) <= tol * diameter)


def converged(part: Partition, tol: float, diameter: float) -> bool:
    """True when every agent is within ``tol * diameter`` of its cell's centroid
    (:func:`converged_batch` for one env)."""
    return bool(converged_batch(part.points[None], part.centroid[None], tol, diameter)[0])


def closest_pair(p: _F) -> tuple[int, int, float] | None:
    """The closest pair ``(i, j, squared distance)`` of the points (n, 2) (None for n < 2), in
    O(n log n) memory and time for large n (a k-d tree), by brute force for small n."""
    n = p.shape[0]
    if n < 2:
        return None
    if n <= 64:
        d = p[:, None, :] - p[None, :, :]
        d2 = np.einsum("ijk,ijk->ij", d, d)
        np.fill_diagonal(d2, np.inf)
        r, c = np.unravel_index(np.argmin(d2), d2.shape)
        return int(r), int(c), float(d2[r, c])
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(p).query(p, k=2)
    a = int(np.argmin(dist[:, 1]))
    b = int(idx[a, 1])
    dx, dy = p[a] - p[b]
    return min(a, b), max(a, b), float(dx * dx + dy * dy)


_MAX_DRAWS = 100  # whole redraws when two starting positions come too close
_MAX_REJECTION_ROUNDS = 64  # rounds of disk sampling before the direct construction


def _cluster_region(domain: ConvexPolygon, center: _F, rad: float) -> ConvexPolygon:
    """Q intersected with a 128-gon inscribed in the disk (center, rad): a convex polygon."""
    import shapely

    a = np.linspace(0.0, 2.0 * np.pi, 128, endpoint=False)
    disk = shapely.Polygon(center + rad * np.stack([np.cos(a), np.sin(a)], axis=1))
    region = shapely.Polygon(domain.vertices).intersection(disk)
    if region.is_empty or region.area <= 0 or region.geom_type != "Polygon":
        raise ValueError(
            f"the cluster region (radius {rad:.6g} around {center.tolist()}) has no area in Q"
        )
    coords = np.asarray(region.exterior.coords)[:-1]
    x, y = coords[:, 0] - coords[0, 0], coords[:, 1] - coords[0, 1]
    if np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) < 0:
        coords = coords[::-1]  # counter-clockwise
    return ConvexPolygon(coords)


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
    from ``rng`` when None) to Q's centroid (rejection sampling in the disk; where Q covers
    too little of the disk, e.g. a sliver, the points are drawn directly in Q intersected
    with the disk). Draws are repeated (at most 100 times, then ``ValueError``) until all
    pairwise distances exceed ``min_separation``; the check takes O(n log n) time and memory.
    """
    if not isinstance(mode, str) or mode not in ("uniform", "clustered"):
        raise ValueError(
            f"initial_positions must be 'uniform', 'clustered' or an array, got {mode!r}"
        )
    k = domain.n_vertices
    if corner is not None and not (0 <= corner < k):
        raise ValueError(f"cluster_corner must be in [0, {k}), got {corner!r}")
    for _ in range(_MAX_DRAWS):
        if mode == "uniform":
            p = domain.sample_uniform(rng, n)
        else:
            c = int(rng.integers(k)) if corner is None else int(corner)
            center = domain.vertices[c] + 0.2 * (domain.centroid - domain.vertices[c])
            rad = cluster_radius * domain.diameter
            chunks: list[_F] = []
            got = 0
            rounds = 0
            while got < n and rounds < _MAX_REJECTION_ROUNDS:
                r = rad * np.sqrt(rng.random(2 * n + 8))
                a = 2.0 * np.pi * rng.random(2 * n + 8)
                q = center + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
                q = q[domain.contains(q, tol=0.0)]
                chunks.append(q)
                got += q.shape[0]
                rounds += 1
            if got < n:
                chunks.append(_cluster_region(domain, center, rad).sample_uniform(rng, n - got))
            p = np.concatenate(chunks)[:n]
        if n < 2 or min_separation <= 0:
            return p
        pair = closest_pair(p)
        if pair is None or pair[2] > min_separation**2:
            return p
    raise ValueError(
        f"could not draw {n} starting positions at least {min_separation:.3g} apart in "
        f"{_MAX_DRAWS} tries ({mode!r}); use fewer agents or a larger region"
    )


class Start:
    """How the agents of one episode start: :meth:`sample` draws (n, 2) positions in Q from
    the env's generator, no two within ``min_separation``. The env's ``initial_positions=``
    takes ``"uniform"``, ``"clustered"``, an (n, 2) array or any Start (a user's own)."""

    def sample(
        self, domain: ConvexPolygon, n: int, rng: np.random.Generator, min_separation: float
    ) -> _F:
        raise NotImplementedError


@dataclass(frozen=True)
class UniformStart(Start):
    """Uniform in Q (:func:`initial_positions` ``"uniform"``)."""

    def sample(self, domain, n, rng, min_separation):  # type: ignore[override]
        return initial_positions(domain, n, rng, "uniform", min_separation=min_separation)


@dataclass(frozen=True)
class ClusteredStart(Start):
    """All agents near one vertex of Q (:func:`initial_positions` ``"clustered"``; the
    paper's Figure 1); ``corner`` None draws the vertex per episode."""

    corner: int | None = None
    radius: float = 0.1

    def sample(self, domain, n, rng, min_separation):  # type: ignore[override]
        return initial_positions(
            domain,
            n,
            rng,
            "clustered",
            corner=self.corner,
            cluster_radius=self.radius,
            min_separation=min_separation,
        )


@dataclass(frozen=True, eq=False)
class FixedStart(Start):
    """The same (n, 2) positions every episode (validated by the env)."""

    positions: _F

    def sample(self, domain, n, rng, min_separation):  # type: ignore[override]
        if self.positions.shape != (n, 2):
            raise ValueError(
                f"initial_positions must have shape ({n}, 2), got {self.positions.shape}"
            )
        return self.positions.copy()
