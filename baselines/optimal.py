"""A centralized near-optimal reference H* for the locational cost H_V.

H_V (eq. (3)) is non-convex with many centroidal local minima (Section 3), so the reference
is a best-of-many search:

1. ``n_starts`` initial configurations, alternating uniform samples of Q and samples drawn
   with probability proportional to the density (these seed agents where the mass is, which
   matters for sharp densities such as the rings of Section 5, where a uniformly placed
   agent can sit in a zero-mass cell and never move);
2. discrete Lloyd iterations p <- C_V(p) from each start until max ||p - C|| is below
   ``lloyd_tol`` times the diameter of Q;
3. a quasi-Newton refinement of each Lloyd result with scipy's L-BFGS-B on H_V and its exact
   gradient dH_V/dp_i = 2 M_i (p_i - C_i) (eq. (2)).

Constraint p_i in Q: L-BFGS-B takes box bounds only, so the variables are bounded by the
bounding box of Q and the objective is evaluated at the projection Pi_Q(x) with a quadratic
penalty, f(x) = H_V(Pi_Q(x)) + mu ||x - Pi_Q(x)||^2 (gradient: dH_V at Pi_Q(x) plus
2 mu (x - Pi_Q(x))). Inside Q, f is H_V exactly. The constraint is never active at a
critical point (every centroid lies in its cell, hence in Q), so the penalty only keeps the
line search inside Q. The best configuration over all starts is returned.

Results are cached in memory per (domain, density, n, t and the search settings).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon

__all__ = [
    "OptimalResult",
    "optimal_cost",
    "scenario_optimal_cost",
    "clear_cache",
    "lloyd_fixed_point",
]

_F = NDArray[np.float64]

_CACHE: dict[tuple[Any, ...], OptimalResult] = {}


@dataclass(frozen=True, eq=False)
class OptimalResult:
    """Best configuration found by :func:`optimal_cost`.

    Attributes
    ----------
    positions : (n, 2) best generators found.
    cost : H* = H_V(positions).
    cost_lower_bound : H_V,1 at the best configuration (equals ``cost`` at a centroidal one).
    gradient_norm : max_i ||dH_V/dp_i|| at the best configuration.
    start_costs : (n_starts,) final H_V of every start, after refinement.
    """

    positions: _F
    cost: float
    cost_lower_bound: float
    gradient_norm: float
    start_costs: _F


def _partition(points: _F, domain: ConvexPolygon, density: Density, t: float):
    from coverage_env.geometry import partition

    return partition(points, domain, density, t, compute_mec=False, compute_rates=False)


def _density_key(density: Density) -> Any:
    """A value key for caching: the density's type and public fields (arrays as bytes);
    anything not reducible to plain values falls back to the object's identity."""
    items: list[Any] = [type(density).__qualname__]
    for k, v in sorted(vars(density).items()):
        if isinstance(v, np.ndarray):
            items.append((k, v.shape, v.tobytes()))
        elif isinstance(v, (int, float, str, bool, type(None))):
            items.append((k, v))
        elif isinstance(v, (list, tuple)) and all(isinstance(c, Density) for c in v):
            items.append((k, tuple(_density_key(c) for c in v)))
        else:
            return (type(density).__qualname__, id(density))
    return tuple(items)


def clear_cache() -> None:
    """Forget all cached :func:`optimal_cost` results."""
    _CACHE.clear()


def _density_starts(
    domain: ConvexPolygon, density: Density, n: int, t: float, rng: np.random.Generator
) -> _F:
    cand = domain.sample_uniform(rng, max(2000, 50 * n))  # (m, 2)
    w = np.asarray(density(cand, t), dtype=np.float64)
    w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
    if np.count_nonzero(w) < n:
        return domain.sample_uniform(rng, n)
    idx = rng.choice(cand.shape[0], size=n, replace=False, p=w / w.sum())
    return cand[idx]


def lloyd_fixed_point(
    points: _F,
    domain: ConvexPolygon,
    density: Density | None = None,
    *,
    t: float = 0.0,
    max_iter: int = 300,
    tol: float = 1e-7,
) -> _F:
    """Discrete Lloyd iterations p <- C_V(p) from ``points`` (n, 2).

    Stops when max_i ||p_i - C_i|| <= ``tol`` * diameter(Q) or after ``max_iter`` steps;
    returns the last positions (n, 2).
    """
    density = as_density(density)
    p = domain.validate_points(points)
    if int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    for _ in range(int(max_iter)):
        part = _partition(p, domain, density, t)
        step = float(np.max(np.linalg.norm(part.centroid - p, axis=1)))
        p = np.array(part.centroid, dtype=np.float64)
        if step <= tol * domain.diameter:
            break
    return p


def _refine(
    p0: _F, domain: ConvexPolygon, density: Density, t: float, maxiter: int, mu: float
) -> _F:
    n = p0.shape[0]
    xmin, ymin, xmax, ymax = domain.bounds
    bounds = [(xmin, xmax), (ymin, ymax)] * n

    def fun(x: _F) -> tuple[float, _F]:
        z = x.reshape(n, 2)
        q = domain.project(z)
        part = _partition(q, domain, density, t)
        d = z - q
        f = float(part.cost) + mu * float(np.sum(d * d))
        g = np.asarray(part.gradient, dtype=np.float64) + 2.0 * mu * d
        return f, g.ravel()

    res = minimize(
        fun,
        p0.ravel(),
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options={"maxiter": int(maxiter), "ftol": 1e-15, "gtol": 1e-12},
    )
    return domain.project(np.asarray(res.x).reshape(n, 2))


def optimal_cost(
    domain: ConvexPolygon,
    density: Density | None,
    n: int,
    *,
    t: float = 0.0,
    n_starts: int = 8,
    seed: int = 0,
    lloyd_iters: int = 300,
    lloyd_tol: float = 1e-7,
    refine: bool = True,
    maxiter: int = 500,
    use_cache: bool = True,
) -> OptimalResult:
    """Near-optimal H* = min over P in Q^n of H_V(P) (multi-start Lloyd + L-BFGS-B).

    Parameters
    ----------
    domain : ConvexPolygon
        The environment Q.
    density : Density or None
        phi (None: uniform); integrated at time ``t``.
    n : int
        Number of agents (>= 1).
    n_starts : int
        Number of random starts (>= 1); starts alternate uniform and density-weighted.
    seed : int
        Seed of the Generator that draws the starts.
    lloyd_iters, lloyd_tol : see :func:`lloyd_fixed_point`.
    refine : bool
        Whether to polish each Lloyd result with L-BFGS-B.
    maxiter : int
        L-BFGS-B iteration cap.
    use_cache : bool
        Reuse an in-memory result computed with the same arguments.

    Returns
    -------
    OptimalResult
    """
    if not isinstance(domain, ConvexPolygon):
        raise ValueError(f"domain must be a ConvexPolygon, got {domain!r}")
    density = as_density(density)
    for name, val, lo in (("n", n, 1), ("n_starts", n_starts, 1), ("maxiter", maxiter, 1)):
        if isinstance(val, bool) or int(val) != val or val < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not np.isfinite(t):
        raise ValueError(f"t must be finite, got {t!r}")
    n, n_starts = int(n), int(n_starts)
    key = (
        domain,
        _density_key(density),
        n,
        float(t),
        n_starts,
        int(seed),
        int(lloyd_iters),
        float(lloyd_tol),
        bool(refine),
        int(maxiter),
    )
    if use_cache and key in _CACHE:
        return _CACHE[key]

    rng = np.random.default_rng(int(seed))
    total_mass = float(np.sum(_partition(domain.centroid[None, :], domain, density, t).mass))
    # penalty weight: H_V ~ mass * length^2, so this makes a step outside Q cost far more
    mu = 1e4 * max(total_mass, 1e-12) / domain.diameter**2
    best_p: _F | None = None
    best_cost = np.inf
    start_costs = np.empty(n_starts)
    for s in range(n_starts):
        if s % 2 == 0:
            p0 = domain.sample_uniform(rng, n)
        else:
            p0 = _density_starts(domain, density, n, t, rng)
        p = lloyd_fixed_point(p0, domain, density, t=t, max_iter=lloyd_iters, tol=lloyd_tol)
        cost = float(_partition(p, domain, density, t).cost)
        if refine:
            q = _refine(p, domain, density, t, maxiter, mu)
            cq = float(_partition(q, domain, density, t).cost)
            if cq <= cost:
                p, cost = q, cq
        start_costs[s] = cost
        if cost < best_cost:
            best_p, best_cost = p, cost
    assert best_p is not None  # n_starts >= 1
    part = _partition(best_p, domain, density, t)
    result = OptimalResult(
        positions=best_p,
        cost=float(part.cost),
        cost_lower_bound=float(part.cost_lower_bound),
        gradient_norm=float(np.max(np.linalg.norm(part.gradient, axis=1))),
        start_costs=start_costs,
    )
    if use_cache:
        _CACHE[key] = result
    return result


def scenario_optimal_cost(
    scenario: str, n_agents: int | None = None, *, t: float = 0.0, n_starts: int = 8, seed: int = 0
) -> OptimalResult:
    """:func:`optimal_cost` for a named scenario's domain and density (cached like it).

    Parameters
    ----------
    scenario : a name from :func:`coverage_env.scenarios.scenario_names`.
    n_agents : number of agents (None: the scenario's default).
    t : time at which a time-varying density is frozen.
    """
    from coverage_env.scenarios import get_scenario

    sc = get_scenario(scenario)
    n = sc.defaults["n_agents"] if n_agents is None else n_agents
    return optimal_cost(sc.make_domain(), sc.make_density(), n, t=t, n_starts=n_starts, seed=seed)
