"""The fast geometry engine: public functions behind :mod:`coverage_env.geometry`.

How a partition is computed (see also ``DESIGN.md``, "Geometry engine"):

1. Cells. Cell i starts as Q and is clipped by the bisector half-planes of its
   candidate neighbours in order of distance, stopping as soon as the next candidate
   is farther than twice the current cell radius max_v ||v - p_i|| (no farther agent
   can cut the cell: the paper's R_min argument of Section 4). Candidates come from a
   uniform bucket grid visited in square rings around p_i, each ring sorted by distance;
   the sweep ends once every unvisited agent is provably farther than that bound, so the
   cells are exact for every configuration (no Delaunay triangulation is needed, and
   coincident or collinear generators need no special case).
2. Integrals. A uniform density with f = d^2 uses closed-form polygon moments about
   p_i. Otherwise each cell is fan-triangulated from its generator, each triangle
   subdivided s x s and integrated with the symmetric 16-point degree-8 rule
   (:mod:`coverage_env.geometry.quadrature`). A density with a compiled form
   (:meth:`~coverage_env.densities.Density.compiled_form`: the built-in analytic ones) is
   evaluated inside the kernel on each cell's nodes (a vectorised exp); any other density
   is called once on all nodes and the reductions are compiled. s
   (``density.subdivisions`` by default) is the subdivision of a triangle whose longest
   edge is at most l = a quarter of the diagonal of Q's bounding box; a longer triangle
   gets max(s, ceil(s * edge / l)) (at most 4 s), so the few large cells of a small team
   are integrated as accurately as small ones.

Conventions (shared with :mod:`coverage_env.geometry.reference`):

- Coincident generators (closer than ``1e-9 * diameter(Q)``): the lowest index owns
  the cell; the others get an empty cell (no vertices) with zero mass, centroid =
  generator, MEC = the generator with radius 0, and are nobody's neighbour.
- A cell of zero mass (e.g. a density that underflows there) has centroid = generator
  and zero rates; no output is ever NaN.
- Voronoi neighbours share an edge longer than ``1e-10 * diameter(Q)``; each list is
  sorted nearest first (ties by index).

Numba compiles the kernels on first use and caches them on disk (set
``NUMBA_CACHE_DIR`` to a writable folder); :func:`warmup` forces that up front.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import Density, Uniform, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry.performance import PerformanceLike, as_performance
from coverage_env.geometry.quadrature import fan_node_table, stacked_tables  # noqa: F401
from coverage_env.geometry.reference import reference_partition
from coverage_env.geometry.types import Partition

__all__ = [
    "partition",
    "limited_range_cell",
    "adaptive_range_cell",
    "sensed_cells",
    "cell_integrals",
    "minimum_enclosing_circle",
    "density_values",
    "warmup",
]

_F = NDArray[np.float64]
_I = NDArray[np.int64]

_EMPTY_F = np.zeros(0)
_TABLE0 = np.zeros((1, 3))
_TAB_OFF0 = np.zeros(2, dtype=np.int64)
_UNIFORM = Uniform()  # density=None
REFERENCE_EDGE_FRACTION = 0.25  # see _reference_edge
_INF = float("inf")

_kernels: Any = None


def _k() -> Any:
    """The compiled kernels module (imported, hence compiled or loaded, on first use)."""
    global _kernels
    if _kernels is None:
        from coverage_env.geometry import _kernels as mod

        _kernels = mod
    return _kernels


# Contiguous writable copies of the domain arrays, so numba sees one array type.
_domain_cache: dict[int, tuple[ConvexPolygon, _F, _F, _F]] = {}


def _domain_arrays(domain: ConvexPolygon) -> tuple[_F, _F, _F]:
    hit = _domain_cache.get(id(domain))
    if hit is not None and hit[0] is domain:
        return hit[1], hit[2], hit[3]
    if not isinstance(domain, ConvexPolygon):
        raise ValueError(f"domain must be a ConvexPolygon, got {domain!r}")
    arrs = (
        np.array(domain.vertices, dtype=np.float64, order="C"),
        np.array(domain.edge_normals, dtype=np.float64, order="C"),
        np.array(domain.edge_offsets, dtype=np.float64, order="C"),
    )
    if len(_domain_cache) > 16:
        _domain_cache.clear()
    _domain_cache[id(domain)] = (domain, *arrs)
    return arrs


def _as_points(points: ArrayLike, domain: ConvexPolygon) -> _F:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
        p = domain.validate_points(points)  # raises on a bad shape
        if p.shape[0] == 0:
            raise ValueError("points must hold at least one generator, got shape (0, 2)")
    # an own contiguous, writable copy: the Partition keeps it (callers may move their
    # agents in place), and numba would compile a second specialisation for read-only input
    return np.array(p, dtype=np.float64, order="C", copy=True)


def _single_cell(
    p: _F, domain: ConvexPolygon, i: int, radius: float, adaptive: bool
) -> tuple[_F, float]:
    """Cell i alone: W(p_i, radius), or V_i and the doubling radius when adaptive."""
    qv, qn, qo = _domain_arrays(domain)
    todo = np.array([i], dtype=np.int64)
    bad, cx, cy, _, cnt, used = _k().clip_cells(
        p, qv, qn, qo, domain.diameter, todo, float(radius), adaptive
    )
    if bad >= 0:
        _raise_bad_point(p, domain, bad)
    k = int(cnt[i])
    return np.stack([cx[i, :k], cy[i, :k]], axis=1), float(used[i])


def _raise_bad_point(p: _F, domain: ConvexPolygon, bad: int) -> None:
    domain.validate_points(p)  # raises, naming the index
    raise ValueError(f"points[{bad}] = {p[bad].tolist()} is not valid")  # pragma: no cover


def _new_partition(**fields: Any) -> Partition:
    # Partition is a frozen dataclass; filling __dict__ directly skips ~18 guarded setattrs.
    obj = object.__new__(Partition)
    obj.__dict__.update(fields)
    return obj


def partition(
    points: ArrayLike,
    domain: ConvexPolygon,
    density: Density | None = None,
    t: float = 0.0,
    *,
    performance: PerformanceLike = "d2",
    subdivisions: int | None = None,
    method: str = "fast",
    compute_mec: bool = True,
    compute_rates: bool = True,
) -> Partition:
    """Bounded Voronoi partition of ``domain`` by ``points`` and its integrals.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Generators p_i, inside the domain (up to ``1e-9 * diameter``); cell i belongs to
        agent i.
    domain : ConvexPolygon
        The environment Q.
    density : Density, optional
        phi(q, t); None means uniform 1.
    t : float
        Time at which the density is integrated.
    performance : "d2", ("power", alpha) or Performance
        f(d) of eq. (1): d^2 (default) or d^alpha with alpha >= 1.
    subdivisions : int, optional
        s of the s x s subdivision of each quadrature triangle (raised for triangles longer
        than a quarter of the diagonal of Q's bounding box, see the module docstring);
        default ``density.subdivisions``. Unused for a uniform density with f = d^2
        (closed form).
    method : "fast" or "reference"
        The compiled engine or the slow shapely oracle (same result to ~1e-10).
    compute_mec : bool
        Compute minimum enclosing circles (else mec_center = generator, radius 0).
    compute_rates : bool
        Compute M_dot and C_dot for time-varying densities (always zero for static ones).

    Returns
    -------
    Partition
        Everything in agent order; see :class:`Partition`. The conventions for
        coincident generators and zero-mass cells are in this module's docstring. The
        per-agent arrays are views into two packed arrays owned by the partition.

    Raises
    ------
    ValueError
        If a point is not finite or lies outside the domain (the message names its
        index), or an argument is invalid.

    Examples
    --------
    >>> from coverage_env import ConvexPolygon
    >>> P = partition([[0.25, 0.5], [0.75, 0.5]], ConvexPolygon.unit_square())
    >>> round(P.cost, 12) == round(5 / 48, 12)
    True
    """
    if method == "reference":
        return reference_partition(
            np.asarray(points, dtype=np.float64), domain, density, t, performance=performance, subdivisions=subdivisions,
            compute_mec=compute_mec, compute_rates=compute_rates,
        )  # fmt: skip
    if method != "fast":
        raise ValueError(f"method must be 'fast' or 'reference', got {method!r}")
    if isinstance(density, Density):
        dens = density
    else:
        dens = _UNIFORM if density is None else as_density(density)
    perf = performance if performance == "d2" else as_performance(performance)
    alpha = 2.0 if perf == "d2" else perf.alpha  # type: ignore[union-attr]
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"t must be finite, got {t!r}")
    p = _as_points(points, domain)
    K = _k()
    mode, value, table, tab_off, s, kind, form = _integration(dens, alpha, t, subdivisions, p)
    rates = bool(compute_rates) and not dens.is_static
    qv, qn, qo = _domain_arrays(domain)
    bad, verts, I, nb_idx, nodes, S, V, cover, total, lower = K.cells_and_integrals(
        p, qv, qn, qo, domain.diameter, _INF, False, bool(compute_mec), True,
        mode, value, table, tab_off, s, _reference_edge(domain.bounds), kind, form, rates,
    )  # fmt: skip
    if bad >= 0:
        _raise_bad_point(p, domain, bad)
    if mode == MODE_NODES:
        total, lower = _reduce(K, p, I[2], nodes, dens, t, alpha, compute_rates, S, V)
    return _new_partition(
        points=p,
        t=t,
        vertices=verts,
        offsets=I[0],
        mass=S[0],
        centroid=V[0],
        cost_per_agent=S[1],
        cost=total,
        polar_moment=S[2],
        cost_lower_bound=lower,
        gradient=V[1],
        mass_rate=S[3],
        centroid_rate=V[2],
        mec_center=V[3],
        mec_radius=S[4],
        covering_radius=cover,
        neighbor_index=nb_idx,
        neighbor_offsets=I[1],
    )


MODE_UNIFORM, MODE_NODES, MODE_FORM = 0, 1, 2  # as in _kernels
_FORM0 = np.zeros((1, 8))  # placeholder compiled form (modes 0 and 1)


def _integration(
    dens: Density, alpha: float, t: float, subdivisions: int | None, p: _F
) -> tuple[int, float, _F, _I, int, int, _F]:
    """How the engine integrates ``dens``: (mode, uniform value, node tables, table offsets,
    s, form kind, form). Closed-form moments for a uniform density with f = d^2; the
    density's compiled form evaluated inside the kernels when it has one (f = d^2);
    otherwise quadrature nodes that the density is called on."""
    if dens.is_uniform and alpha == 2.0:
        value = float(dens.value) if isinstance(dens, Uniform) else float(dens(p[:1], t)[0])
        return MODE_UNIFORM, value, _TABLE0, _TAB_OFF0, 1, 0, _FORM0
    sub = dens.subdivisions if subdivisions is None else subdivisions
    table, tab_off = stacked_tables(sub)  # validates it
    s = int(sub)
    spec = dens.compiled_form(t) if alpha == 2.0 else None
    if spec is None:
        return MODE_NODES, 1.0, table, tab_off, s, 0, _FORM0
    kind, form = spec
    return MODE_FORM, 1.0, table, tab_off, s, int(kind), np.ascontiguousarray(form, np.float64)


def _reference_edge(bounds: tuple[float, float, float, float]) -> float:
    """Fan triangles whose longest edge exceeds this (a quarter of the diagonal of the
    bounding box) are split further, so large cells keep the accuracy of small ones."""
    xmin, ymin, xmax, ymax = bounds
    return REFERENCE_EDGE_FRACTION * math.hypot(xmax - xmin, ymax - ymin)


def _reduce(
    K: Any, p: _F, node_off: _I, nodes: _F, dens: Density, t: float, alpha: float,
    rates: bool, S: _F, V: _F,
) -> tuple[float, float]:  # fmt: skip
    """Evaluate the density on the nodes and reduce into S, V; returns the cost totals."""
    q = nodes[:2].T  # (N, 2), column-major: each coordinate column is contiguous
    if dens.is_uniform:
        phi = np.full(q.shape[0], float(dens(p[:1], t)[0]))
    else:
        phi = np.asarray(dens(q, t), dtype=np.float64)
    want = rates and not dens.is_static
    dphi = np.asarray(dens.time_derivative(q, t), dtype=np.float64) if want else _EMPTY_F
    if phi.shape != (q.shape[0],) or (want and dphi.shape != phi.shape):
        raise ValueError(
            f"density returned shape {phi.shape} (derivative {dphi.shape}) for {q.shape[0]} points"
        )
    bad, total, lower = K.reduce_nodes(p, node_off, nodes, phi, dphi, alpha, S, V)
    if bad < 0:
        b = -1 - bad
        raise ValueError(
            f"density returned an invalid value phi={phi[b]!r}"
            + (f", dphi/dt={dphi[b]!r}" if want else "")
            + f" at q = {q[b].tolist()} (densities must be finite and non-negative)"
        )
    return total, lower


def _check_radius(radius: Any) -> float:
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise ValueError(
            f"radius must be a positive number or 'adaptive', got {radius!r}"
        ) from None
    if not r > 0:  # also rejects NaN
        raise ValueError(f"radius must be positive, got {radius!r}")
    return r


def _default_r0(domain: ConvexPolygon, n: int) -> float:
    return 2.0 * float(np.sqrt(domain.area / n))


def _check_index(i: Any, n: int) -> int:
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not -n <= i < n:
        raise ValueError(f"agent index must be an integer in [0, {n}), got {i!r}")
    return int(i) % n


def limited_range_cell(i: int, points: ArrayLike, domain: ConvexPolygon, radius: float) -> _F:
    """W(p_i, R) of eq. (5): Q clipped by the bisector half-planes of the agents within
    distance R of p_i (a superset of the Voronoi cell V_i, equal to it once R is large).

    Returns
    -------
    (k, 2) CCW vertices (empty for an agent whose generator coincides with a lower index).
    """
    p = _as_points(points, domain)
    i = _check_index(i, p.shape[0])
    return _single_cell(p, domain, i, _check_radius(radius), False)[0]


def adaptive_range_cell(
    i: int, points: ArrayLike, domain: ConvexPolygon, r0: float | None = None
) -> tuple[_F, float]:
    """The paper's rule (Section 4): start from R = r0 and double R until
    R >= 2 max_{v in W(p_i, R)} ||p_i - v||; then W(p_i, R) is the Voronoi cell V_i.

    Parameters
    ----------
    r0 : float, optional
        Initial radius; default ``2 sqrt(area(Q) / n)``.

    Returns
    -------
    cell : (k, 2) CCW vertices of V_i
    radius : the R used
    """
    p = _as_points(points, domain)
    n = p.shape[0]
    i = _check_index(i, n)
    r = _default_r0(domain, n) if r0 is None else _check_radius(r0)
    return _single_cell(p, domain, i, r, True)


def sensed_cells(
    points: ArrayLike,
    domain: ConvexPolygon,
    radius: float | str,
    *,
    r0: float | None = None,
    return_neighbors: bool = False,
) -> tuple[Any, ...]:
    """Cells W(p_i, R) of eq. (5) for all agents at once.

    Parameters
    ----------
    radius : float or "adaptive"
        The sensing radius R (``inf`` gives the Voronoi cells), or ``"adaptive"`` for the
        paper's doubling rule from ``r0`` (see :func:`adaptive_range_cell`), which gives
        the Voronoi cells and the radius each agent needed.
    return_neighbors : bool
        Also return the sensed neighbours (agents whose bisector bounds the cell by an
        edge of positive length), nearest first.

    Returns
    -------
    vertices : (V, 2) flat CCW cells; cell i is ``vertices[offsets[i]:offsets[i+1]]``
    offsets : (n + 1,) int64
    radii : (n,) the radius used per agent
    neighbor_index, neighbor_offsets : (E,), (n + 1,) int64, if ``return_neighbors``
    """
    p = _as_points(points, domain)
    n = p.shape[0]
    if isinstance(radius, str):
        if radius != "adaptive":
            raise ValueError(f"radius must be a positive number or 'adaptive', got {radius!r}")
        r = _default_r0(domain, n) if r0 is None else _check_radius(r0)
        adaptive = True
    else:
        r = _check_radius(radius)
        adaptive = False
    qv, qn, qo = _domain_arrays(domain)
    bad, verts, I, nb_idx, _, S, _, _, _, _ = _k().cells_and_integrals(
        p, qv, qn, qo, domain.diameter, r, adaptive, False, bool(return_neighbors),
        0, 1.0, _TABLE0, _TAB_OFF0, 1, 1.0, 0, _FORM0, False,
    )  # fmt: skip
    if bad >= 0:
        _raise_bad_point(p, domain, bad)
    if return_neighbors:
        return verts, I[0], S[6], nb_idx, I[1]
    return verts, I[0], S[6]


def cell_integrals(
    vertices: ArrayLike,
    offsets: ArrayLike,
    generators: ArrayLike,
    density: Density | None = None,
    t: float = 0.0,
    subdivisions: int | None = None,
    *,
    domain: ConvexPolygon | None = None,
) -> tuple[_F, _F, _F, _F, _F]:
    """Integrals of the density over given convex cells, with the engine's quadrature.

    Parameters
    ----------
    vertices : (V, 2) CCW cells, flat; offsets : (n + 1,) int, cell i is
        ``vertices[offsets[i]:offsets[i+1]]`` (as returned by :func:`sensed_cells`).
    generators : (n, 2) p_i, the root of each cell's fan (each p_i must lie in its cell,
        as generators do).
    density, t, subdivisions : as in :func:`partition`.
    domain : ConvexPolygon, optional
        The domain the cells live in; its bounding box sets the length above which fan
        triangles are split further (as in :func:`partition`, which this then matches
        exactly). Default: the bounding box of the given vertices.

    Returns
    -------
    mass : (n,) M_i
    centroid : (n, 2) C_i (= p_i when M_i == 0)
    second_moment : (n,) integral of ||q - p_i||^2 phi over the cell (H_i for f = d^2)
    mass_rate : (n,) dM_i/dt at the fixed cell (zero for static densities)
    centroid_rate : (n, 2) dC_i/dt at the fixed cell
    """
    dens = as_density(density)
    v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 2)
    o = np.ascontiguousarray(offsets, dtype=np.int64)
    g = np.ascontiguousarray(generators, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 2 or o.shape != (g.shape[0] + 1,):
        raise ValueError(
            f"need generators (n, 2) and offsets (n + 1,), got {g.shape} and {o.shape}"
        )
    if o[0] != 0 or o[-1] != v.shape[0] or np.any(np.diff(o) < 0):
        raise ValueError(f"offsets must rise from 0 to {v.shape[0]}, got {o.tolist()}")
    if not (np.isfinite(v).all() and np.isfinite(g).all()):
        raise ValueError("vertices and generators must be finite")
    K = _k()
    t = float(t)
    if dens.is_uniform:
        value = float(dens(g[:1], t)[0]) if g.shape[0] else 1.0
        _, _, S, V = K.integrate_cells(
            g, v, o, 0, value, _TABLE0, _TAB_OFF0, 1, 1.0, 0, _FORM0, False
        )
    else:
        mode, _, table, tab_off, s, kind, form = _integration(dens, 2.0, t, subdivisions, g)
        if domain is not None:
            bounds = domain.bounds
        elif v.shape[0]:
            lo, hi = v.min(axis=0), v.max(axis=0)
            bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        else:
            bounds = (0.0, 0.0, 1.0, 1.0)
        l_ref = max(_reference_edge(bounds), 1e-300)
        rates = not dens.is_static
        nodes, node_off, S, V = K.integrate_cells(
            g, v, o, mode, 1.0, table, tab_off, s, l_ref, kind, form, rates
        )
        if mode == MODE_NODES:
            _reduce(K, g, node_off, nodes, dens, t, 2.0, True, S, V)
    return S[0], V[0], S[5], S[3], V[2]


def density_values(density: Density, q: ArrayLike, t: float = 0.0) -> _F:
    """phi(q, t) at the points q (m, 2), as the engine evaluates it: with the density's
    compiled form when it has one (the value the partition integrates, equal to
    ``density(q, t)`` to rounding), else by calling it (checked: finite, non-negative).

    Raises
    ------
    ValueError
        If q is not (m, 2) finite, or the density returns a bad shape or value.
    """
    a = np.ascontiguousarray(q, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"q must have shape (m, 2), got {a.shape}")
    dens = as_density(density)
    spec = dens.compiled_form(float(t))
    if spec is not None:
        if not np.isfinite(a).all():
            raise ValueError("q must be finite")
        return _k().form_at(int(spec[0]), np.ascontiguousarray(spec[1], np.float64), a)
    out = np.asarray(dens(a, t), dtype=np.float64)
    if out.shape != (a.shape[0],):
        raise ValueError(f"density returned shape {out.shape} for {a.shape[0]} points")
    bad = ~(np.isfinite(out) & (out >= 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"density returned an invalid value {float(out[i])!r} at q[{i}] = {a[i].tolist()} "
            "(densities must be finite and non-negative)"
        )
    return out


def minimum_enclosing_circle(points: ArrayLike) -> tuple[_F, float]:
    """The smallest circle containing all points (Welzl's algorithm, exact up to rounding).

    Parameters
    ----------
    points : (k, 2) finite, k >= 1.

    Returns
    -------
    center : (2,)
    radius : float
    """
    q = np.ascontiguousarray(points, dtype=np.float64)
    if q.ndim == 1 and q.shape == (2,):
        q = q[None]
    if q.ndim != 2 or q.shape[1] != 2 or q.shape[0] == 0:
        raise ValueError(f"points must have shape (k, 2) with k >= 1, got {np.shape(points)}")
    bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
    if bad.size:
        raise ValueError(f"points[{int(bad[0])}] is not finite: {q[bad[0]].tolist()}")
    cx, cy, r = _k().mec(q)
    return np.array([cx, cy]), float(r)


def warmup() -> None:
    """Compile (or load from numba's cache) every kernel by running tiny examples."""
    from coverage_env.densities import Gaussian, MovingTarget

    q = ConvexPolygon.unit_square()
    for n in (3, 40):
        pts = (np.arange(2 * n).reshape(n, 2) * 0.618034 % 1.0) * 0.9 + 0.05
        partition(pts, q)
        partition(pts, q, Gaussian((0.5, 0.5), 0.1))
        partition(pts, q, MovingTarget.circle((0.5, 0.5), 0.2), performance=("power", 3.0))
    v, o, r = sensed_cells(pts, q, 0.3, return_neighbors=True)[:3]
    sensed_cells(pts, q, "adaptive")
    limited_range_cell(0, pts, q, 0.3)
    adaptive_range_cell(0, pts, q)
    cell_integrals(v, o, pts)
    cell_integrals(v, o, pts, Gaussian((0.5, 0.5), 0.1))
    minimum_enclosing_circle(pts)
    density_values(Gaussian((0.5, 0.5), 0.1), pts)
    from coverage_env.geometry.batched import batched_partition

    batch = np.stack([pts, pts[::-1].copy()])
    for threaded in (False, True):
        batched_partition(batch, q, parallel=threaded)
        batched_partition(batch, q, Gaussian((0.5, 0.5), 0.1), parallel=threaded)
