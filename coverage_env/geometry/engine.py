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
   p_i (``integration_error`` 0). Otherwise each cell is fan-triangulated from its
   generator and integrated with the symmetric 16-point degree-8 rule
   (:mod:`coverage_env.geometry.quadrature`) on leaf triangles, to a relative tolerance
   ``tol`` (default ``DEFAULT_TOL`` = 1e-6, per call):

   - the starting leaves are the s x s subdivision of each fan triangle, s =
     ``density.subdivisions`` (or ``subdivisions=``, 1 .. 16), raised for a triangle
     whose longest edge exceeds l = a quarter of the diagonal of Q's bounding box to
     max(s, ceil(s * edge / l)) (at most 4 s);
   - each leaf is integrated with the rule (value Q, the value returned) and with the
     rule on its four midpoint children (Q2); 1.25 |Q - Q2| estimates the error of Q: an
     upper bound whenever Q2 is at least 5 times more accurate than Q (for smooth
     densities it is about 500 times). The estimates of a cell's leaves (absolute
     values) add up to the cell's estimate;
   - a cell meets the tolerance when, for its mass M_i, first moments F_i about p_i and
     cost H_i, err(M_i) <= tol M_i, err(F_i) <= tol M_i R_i (R_i = max ||v - p_i|| over
     its vertices: the centroid to tol R_i) and err(H_i) <= tol H_i. Cells holding less
     than ``MASS_FLOOR`` = 1e-12 of the total mass are held to those bounds with
     1e-12 of the total mass in place of M_i (an absolute error; their relative error
     is meaningless next to rounding). ``Partition.integration_error`` is the largest
     of the ratios estimate / bound times tol, per cell;
   - while a cell misses the tolerance, its leaves whose estimate exceeds tol / (2 N)
     of the bound (N leaves in the cell) are split into their four children, worst
     first, in rounds, within a budget of 65536 leaves per cell and 2^20 per call. When
     the budget runs out first (a discontinuous density, or features far below the
     cell size) the result carries its estimate and an :class:`IntegrationWarning`
     names the density, the cell and the estimated error (``strict=True``: a
     ``ValueError``). Rates (M_dot, C_dot) are integrated on the same leaves, without a
     separate estimate.

     The estimate relies on the rule resolving the density on the leaves' nodes. For a
     smooth density, however sharp (a narrow Gaussian, the paper's rings), it bounds
     the error (``benchmarks/accuracy.py``). At a jump of a discontinuous density it is
     only indicative: a sliver of a leaf that no node sees is invisible to it (a step
     density measured 2e-5 true against 1e-5 estimated; a callable with kinks, such as
     a bilinear interpolant, 5e-7 against 2.4e-8); such a density warns at tight
     tolerances, but an error of a few (up to ~20) times ``tol`` can pass unwarned.

   For a compiled Gaussian form (Gaussians, mixtures, ``Line``, ``MovingTarget``) the
   starting leaves near each term are first split until they span at most 4 standard
   deviations of its narrowest direction (unless entirely beyond 8 of them): a peak
   narrower than the spacing of the nodes is otherwise invisible to the estimate (a
   Gaussian of covariance 1e-6 in a cell of size 0.5 came out with mass 0 and estimate
   0). A user callable with such a feature should declare ``subdivisions`` to match.

   A Gaussian compiled form (f = d^2: Gaussians, mixtures, ``Line``, ``MovingTarget``) is
   integrated along the cell edges instead (``GAUSS_MOMENTS``; :mod:`._gauss_kernels`): by
   Green's theorem, after whitening each term, the first moments and H_i are closed forms in
   erf and exp at the ends of each edge, and the mass is each edge's angle less its shadow,
   a difference of Owen's T function (:mod:`._k_owen`): nothing is sampled, the error is
   rounding, and each cell carries a bound of it (measured against mpmath: within 1e-12 in
   the measure above, ``tests/coverage_env/geometry/test_gauss_kernels_closed_forms.py``). A cell whose bound
   exceeds ``tol`` (far out in a tail, or tiny next to its distance from the mean, where
   its moments about the mean cancel) is integrated again along its edges by 7-point Gauss
   quadrature with the 15-point Kronrod estimate, bisected to ``tol`` (:mod:`._k_gauss_quad`,
   also the path of forms with a rank-1 term, ``Line``), and if that misses too, with the
   2-D rule. It is faster than the 2-D rule at the same tolerance
   (``benchmarks/gauss_moments.py``) but not than the fixed rule, which ``tol=math.inf``
   keeps.

   A :class:`~coverage_env.densities.Raster` (f = d^2) is integrated exactly instead: each
   cell is split along the raster's grid lines into pieces on which the bilinear
   interpolant is a polynomial of degree <= 2, and a 6-point degree-4 rule on a fan of
   each piece is exact for the moments (``integration_error`` 0).

   A density with a compiled form (:meth:`~coverage_env.densities.Density.compiled_form`:
   the built-in analytic ones) is evaluated inside the kernel on the leaves' nodes (a
   vectorised exp); any other density (a callable, a ``Raster``) is called on the nodes
   of all new leaves of a round at once (at most ``NODE_CHUNK`` leaves per call), the
   reductions compiled. ``tol=math.inf`` turns error control off: the fixed rule on the
   starting leaves only, without an estimate (``integration_error`` inf), the engine's
   computation before error control, and the shapely reference's
   (:mod:`coverage_env.geometry.reference`, which therefore is the oracle of the cells
   and of the fixed rule, not of the error-controlled integrals: where the fixed rule
   misses the tolerance the fast engine is the accurate one).

Conventions (shared with :mod:`coverage_env.geometry.reference`):

- Coincident generators (closer than ``1e-9 * diameter(Q)``): the lowest index owns
  the cell; the others get an empty cell (no vertices) with zero mass, centroid =
  generator, MEC = the generator with radius 0, and are nobody's neighbour.
- A cell of zero mass (e.g. a density that underflows there) has centroid = generator
  and zero rates; no output is ever NaN.
- Voronoi neighbours share an edge longer than ``1e-10 * diameter(Q)``; each list is
  sorted nearest first (ties by index).
- Power partitions (``weights=``): the cells are clipped by power bisectors, with the
  stopping bound of step 1 raised to rho + sqrt(rho^2 + max_j w_j - w_i) (2 rho for equal
  weights); empty cells follow the zero-mass convention; see
  :mod:`coverage_env.geometry.power`.

Numba compiles the kernels on first use and caches them on disk (set
``NUMBA_CACHE_DIR`` to a writable folder); :func:`warmup` forces that up front.
"""

from __future__ import annotations

import math
import threading
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import (
    KIND_GAUSSIANS,
    KIND_NORMAL_FEATURES,
    Density,
    Raster,
    Uniform,
    as_density,
)
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry._k_layout import (
    I_CELLS,
    I_NEIGHBORS,
    I_NODES,
    MODE_FORM,
    MODE_GAUSS,
    MODE_NODES,
    MODE_SKIP,
    MODE_UNIFORM,
    N_EST,
    N_RAW,
    S_COST,
    S_ERR,
    S_JP,
    S_MASS,
    S_MECR,
    S_MRATE,
    S_POLAR,
    S_RADIUS,
    V_CENTROID,
    V_CRATE,
    V_GRAD,
    V_MEC,
)
from coverage_env.geometry.performance import PerformanceLike, as_performance
from coverage_env.geometry.power import check_weights
from coverage_env.geometry.quadrature import (  # noqa: F401
    check_subdivisions,
    degree4_rule,
    fan_node_table,
    leaf_rule,
    stacked_tables,
)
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
    "IntegrationWarning",
    "DEFAULT_TOL",
]

DEFAULT_TOL = 1e-6  # relative tolerance of the density integrals (see the module docstring)
MIN_TOL = 1e-12  # smaller tolerances are below what double rounding of the sums allows


class IntegrationWarning(UserWarning):
    """The density integrals of some cell missed their tolerance: the refinement budget ran
    out first (the message names the density, the cell and its estimated error)."""


_F = NDArray[np.float64]
_I = NDArray[np.int64]

_EMPTY_F = np.zeros(0)
_TABLE0 = np.zeros((1, 3))
_TAB_OFF0 = np.zeros(2, dtype=np.int64)
_UNIFORM = Uniform()  # density=None
_RULE = leaf_rule()
NODE_CHUNK = 1 << 14  # leaves per density call of the error-controlled quadrature (80 nodes each)
REFERENCE_EDGE_FRACTION = 0.25  # see _reference_edge
_INF = float("inf")


class _FromDensity:
    """The default of the private entries' ``spec``: ask the density. One instance, which
    pickles and copies as itself (an env's config holds it)."""

    def __reduce__(self) -> str:
        return "_FROM_DENSITY"

    def __repr__(self) -> str:
        return "_FROM_DENSITY"


_FROM_DENSITY: Any = _FromDensity()

_kernels: Any = None


def _k() -> Any:
    """The compiled kernels module (imported, hence compiled or loaded, on first use)."""
    global _kernels
    if _kernels is None:
        from coverage_env.geometry import _kernels as mod

        _kernels = mod
    return _kernels


# Per domain (a ConvexPolygon is immutable): contiguous writable copies of its arrays, so
# numba sees one array type, its diameter and the reference edge length of the quadrature.
_DomainEntry = tuple[ConvexPolygon, _F, _F, _F, float, float]
_domain_cache: dict[int, _DomainEntry] = {}


def _domain_entry(domain: ConvexPolygon) -> _DomainEntry:
    """(domain, vertices, edge normals, edge offsets, diameter, reference edge), cached."""
    hit = _domain_cache.get(id(domain))
    if hit is not None and hit[0] is domain:
        return hit
    if not isinstance(domain, ConvexPolygon):
        raise ValueError(f"domain must be a ConvexPolygon, got {domain!r}")
    entry = (
        domain,
        np.array(domain.vertices, dtype=np.float64, order="C"),
        np.array(domain.edge_normals, dtype=np.float64, order="C"),
        np.array(domain.edge_offsets, dtype=np.float64, order="C"),
        float(domain.diameter),
        _reference_edge(domain.bounds),
    )
    if len(_domain_cache) > 16:
        _domain_cache.clear()
    _domain_cache[id(domain)] = entry
    return entry


def _domain_arrays(domain: ConvexPolygon) -> tuple[_F, _F, _F]:
    """The domain's vertices, edge normals and edge offsets as the kernels take them."""
    _, qv, qn, qo, _, _ = _domain_entry(domain)
    return qv, qn, qo


def _as_points(points: ArrayLike, domain: ConvexPolygon) -> _F:
    if type(points) is np.ndarray and points.dtype == np.float64 and points.ndim == 2:
        if points.shape[1] == 2 and points.shape[0] > 0:  # the common case, one copy
            return points.copy()  # C order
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
    weights: ArrayLike | None = None,
    performance: PerformanceLike = "d2",
    subdivisions: int | None = None,
    method: str = "fast",
    compute_mec: bool = True,
    compute_rates: bool = True,
    tol: float | None = None,
    strict: bool = False,
) -> Partition:
    """Bounded Voronoi (or, with ``weights``, power) partition of ``domain`` by ``points``
    and its integrals.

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
    weights : array_like, shape (n,), optional
        Power weights w_i (finite reals): the cells become the power cells
        {q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j} clipped to Q (convex, possibly
        empty, not always holding their generator) and H_i the integral of the power
        distance ||q - p_i||^2 - w_i (f = d^2 only); see :mod:`coverage_env.geometry.power`
        for what each field means then. None (the default) and all-zero weights give the
        Voronoi partition bit for bit; equal weights c give its cells and integrals with
        every H_i lowered by c M_i.
    performance : "d2", ("power", alpha) or Performance
        f(d) of eq. (1): d^2 (default) or d^alpha with alpha >= 1.
    subdivisions : int, optional
        s of the s x s subdivision of each quadrature triangle to start from (raised for
        triangles longer than a quarter of the diagonal of Q's bounding box, see the module
        docstring), 1 .. 16; default ``density.subdivisions``. Unused for a uniform density
        with f = d^2 (closed form).
    method : "fast" or "reference"
        The compiled engine or the slow shapely oracle (the fixed rule at the starting
        subdivision; equal to the fast engine to ~1e-10 where that rule meets ``tol``,
        otherwise the fast engine is the accurate one, see the module docstring).
    compute_mec : bool
        Compute minimum enclosing circles (else mec_center = generator, radius 0).
    compute_rates : bool
        Compute M_dot and C_dot for time-varying densities (always zero for static ones).
    tol : float, optional
        Relative tolerance of each cell's mass, first moments and cost (see the module
        docstring); default ``DEFAULT_TOL`` = 1e-6. ``math.inf`` turns error control off:
        the fixed rule at the starting subdivision, as before, without an estimate.
    strict : bool
        Raise instead of warning when a cell misses ``tol`` because the refinement budget
        ran out.

    Returns
    -------
    Partition
        Everything in agent order; see :class:`Partition`; ``integration_error`` holds each
        cell's estimated relative error. The conventions for
        coincident generators and zero-mass cells are in this module's docstring. The
        per-agent arrays are views into two packed arrays owned by the partition.

    Raises
    ------
    ValueError
        If a point is not finite or lies outside the domain (the message names its
        index), or an argument is invalid (weights not (n,) finite reals, or weights with a
        performance other than d^2); with ``strict``, if a cell misses ``tol``.

    Warns
    -----
    IntegrationWarning
        If a cell misses ``tol`` because the refinement budget ran out (not ``strict``).

    Examples
    --------
    >>> from coverage_env import ConvexPolygon
    >>> P = partition([[0.25, 0.5], [0.75, 0.5]], ConvexPolygon.unit_square())
    >>> round(P.cost, 12) == round(5 / 48, 12)
    True
    """
    if not isinstance(domain, ConvexPolygon):  # 3-D: a ConvexPolyhedron (geometry.partition3d)
        from coverage_env.geometry.partition3d import dispatch

        return dispatch(
            points, domain, density, t, method=method, weights=weights, performance=performance,
            subdivisions=subdivisions, compute_mec=compute_mec, compute_rates=compute_rates,
            tol=tol, strict=strict,
        )  # fmt: skip
    if method == "reference":
        return reference_partition(
            np.asarray(points, dtype=np.float64), domain, density, t, performance=performance, subdivisions=subdivisions,
            compute_mec=compute_mec, compute_rates=compute_rates, weights=weights,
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
    tol_ = check_tol(tol)
    p = _as_points(points, domain)
    if weights is not None:
        w = check_weights(weights, p.shape[0], alpha)
        return _power_partition(
            p, w, domain, dens, t, subdivisions, bool(compute_mec), bool(compute_rates), tol_,
            strict,
        )  # fmt: skip
    return _voronoi_partition(
        p, domain, dens, t, alpha, subdivisions, bool(compute_mec), bool(compute_rates), tol_,
        strict,
    )  # fmt: skip


def _voronoi_partition(
    p: _F, domain: ConvexPolygon, dens: Density, t: float, alpha: float,
    subdivisions: int | None, compute_mec: bool, compute_rates: bool, tol: float, strict: bool,
    spec: Any = _FROM_DENSITY,
) -> Partition:  # fmt: skip
    """:func:`partition` without weights, from checked arguments: ``p`` an own (n, 2)
    C-contiguous float64 array (the partition keeps it), ``dens`` a Density, ``t`` a finite
    float, ``alpha`` the exponent of f, ``tol`` as :func:`check_tol` returns it (a private
    entry for callers that hold checked arguments, such as the envs). ``spec``: the
    density's ``compiled_form(t)`` when the caller already holds it (one call per step
    serves this and :func:`_density_values`)."""
    K = _k()
    mode, value, table, tab_off, s, kind, form = _integration(dens, alpha, t, subdivisions, p, spec)
    mode = _prefer_gauss(mode, kind, form, tol)
    rates = compute_rates and not dens.is_static
    _, qv, qn, qo, diam, l_ref = _domain_entry(domain)
    grid = _raster_grid(dens, alpha, tol, mode)
    leaves = mode == MODE_NODES and tol < _INF and grid is None
    pk, qv, qo, origin = _relative_to_domain(p, domain, qv, qo, mode)
    bad, verts, I, nb_idx, nodes, S, V, cover, total, lower, worst = K.cells_and_integrals(
        pk, qv, qn, qo, diam, _INF, False, compute_mec, True,
        MODE_SKIP if leaves or grid is not None else mode, value, table, tab_off, s, l_ref,
        kind, form, rates, tol, _RULE,
    )  # fmt: skip
    if bad >= 0:
        _raise_bad_point(p, domain, bad)
    if origin is not None:  # back to the domain's coordinates
        verts = verts + origin
        V[V_CENTROID] += origin
        V[V_MEC] += origin
    if grid is not None:
        rnodes, roff = K.raster_nodes(p, verts, I[I_CELLS], grid[0], grid[1], degree4_rule())
        total, lower = _reduce(K, p, roff, rnodes, dens, t, alpha, compute_rates, S, V)
    elif leaves:
        total, lower = _adaptive_nodes(
            K, p, verts, I[I_CELLS], dens, t, alpha, compute_rates, s, l_ref, tol, S, V
        )
        worst = _INF
    elif mode == MODE_NODES:
        total, lower = _reduce(K, p, I[I_NODES], nodes, dens, t, alpha, compute_rates, S, V)
    if worst > tol:  # some cell may be above tol (never under tol = inf)
        _check_errors(S[S_ERR], tol, dens, strict)
    return _new_partition(
        points=p,
        t=t,
        vertices=verts,
        offsets=I[I_CELLS],
        mass=S[S_MASS],
        centroid=V[V_CENTROID],
        cost_per_agent=S[S_COST],
        cost=total,
        polar_moment=S[S_POLAR],
        cost_lower_bound=lower,
        gradient=V[V_GRAD],
        mass_rate=S[S_MRATE],
        centroid_rate=V[V_CRATE],
        mec_center=V[V_MEC],
        mec_radius=S[S_MECR],
        covering_radius=cover,
        neighbor_index=nb_idx,
        neighbor_offsets=I[I_NEIGHBORS],
        integration_error=S[S_ERR],
    )


def _relative_to_domain(
    p: _F, domain: ConvexPolygon, qv: _F, qo: _F, mode: int
) -> tuple[_F, _F, _F, _F | None]:
    """The points and the domain's vertices and edge offsets about the domain's local
    origin, where the integrals do not depend on where Q lies (a uniform density with
    f = d^2, the closed-form moments): far from (0, 0) the cells are then computed without
    cancellation. Returns ``(p, vertices, offsets, origin)``, origin None (nothing moved)
    near (0, 0) or for the other modes."""
    o = domain.local_origin
    if mode != MODE_UNIFORM or (o[0] == 0.0 and o[1] == 0.0):
        return p, qv, qo, None
    q = np.array(p - o, dtype=np.float64, order="C")
    lo = np.ascontiguousarray(domain.local_edge_offsets, dtype=np.float64)
    # points the domain accepts but that lie outside it by the rounding of their absolute
    # coordinates (an agent pushed against the boundary) are put on it: the kernels'
    # tolerance about the local origin no longer includes that rounding
    nrm = domain.edge_normals
    accept = 1e-9 * domain.diameter + domain._slack
    for _ in range(4):
        sd = q.reshape(-1, 2) @ nrm.T - lo
        e = np.argmax(sd, axis=1)
        worst = sd[np.arange(sd.shape[0]), e]
        fix = (worst > 0.0) & (worst <= accept)
        if not fix.any():
            break
        q.reshape(-1, 2)[fix] -= worst[fix, None] * nrm[e[fix]]
    return q, np.ascontiguousarray(qv - o), lo, o


GAUSS_MOMENTS = True  # False: Gaussian forms through the 2-D quadrature too (comparisons)


def _prefer_gauss(mode: int, kind: int, form: _F, tol: float) -> int:
    """MODE_GAUSS for a Gaussian compiled form (f = d^2) under error control: its moments by
    Green's theorem along the cell edges, in closed form (:mod:`._gauss_kernels`), faster
    than the 2-D quadrature at the same tolerance; otherwise ``mode`` unchanged."""
    if not GAUSS_MOMENTS or mode != MODE_FORM or kind != KIND_GAUSSIANS or tol == _INF:
        return mode
    global _gauss
    if _gauss is None:
        from coverage_env.geometry import _gauss_kernels

        _gauss = _gauss_kernels
    return MODE_GAUSS if _gauss.supported(form) else mode


_gauss: Any = None  # coverage_env.geometry._gauss_kernels, imported on first use


def _power_partition(
    p: _F, w: _F, domain: ConvexPolygon, dens: Density, t: float, subdivisions: int | None,
    compute_mec: bool, compute_rates: bool, tol: float, strict: bool,
) -> Partition:  # fmt: skip
    """:func:`partition` with weights (f = d^2; see :mod:`coverage_env.geometry.power`):
    the power cells from the clipper, their integrals (as :func:`cell_integrals`) with the
    fan rooted at each cell's point nearest its generator, the moments carried to p_i."""
    if np.all(w == w[0]):  # the Voronoi partition; the cost lowered by w_0 per unit mass
        P = partition(
            p, domain, dens, t, subdivisions=subdivisions, compute_mec=compute_mec,
            compute_rates=compute_rates, tol=tol, strict=strict,
        )  # fmt: skip
        if w[0] == 0.0:
            return P
        fields = dict(P.__dict__)
        cpa = P.cost_per_agent - w * P.mass
        fields["cost_per_agent"] = cpa
        fields["cost"] = float(np.sum(cpa))
        fields["cost_lower_bound"] = P.cost_lower_bound - float(np.sum(w * P.mass))
        return _new_partition(**fields)
    K = _k()
    qv, qn, qo = _domain_arrays(domain)
    bad, verts, I, nb_idx, S, V, cover, roots = K.power_cells(
        p, w, qv, qn, qo, domain.diameter, compute_mec, MODE_SKIP, 1.0, _TABLE0, _TAB_OFF0, 1,
        1.0, 0, _FORM0, False, _INF, _RULE,
    )  # fmt: skip
    if bad >= 0:
        _raise_bad_point(p, domain, bad)
    if dens.is_uniform:  # closed-form moments about the roots (cell_integrals, unchecked)
        value = float(dens(p[:1], t)[0])
        _, _, Si, Vi = K.integrate_cells(
            roots, verts, I[I_CELLS], MODE_UNIFORM, value, _TABLE0, _TAB_OFF0, 1, 1.0, 0, _FORM0,
            False, _INF, _RULE,
        )  # fmt: skip
        mass, cen, J, mrate, crate, err = (
            Si[S_MASS],
            Vi[V_CENTROID],
            Si[S_JP],
            Si[S_MRATE],
            Vi[V_CRATE],
            Si[S_ERR],
        )
    else:
        mass, cen, J, mrate, crate, err = cell_integrals(
            verts, I[I_CELLS], roots, dens, t, subdivisions, domain=domain, tol=tol, strict=strict,
            return_error=True,
        )  # fmt: skip
    rates = compute_rates and not dens.is_static
    centroid, cpa, polar, grad, total, lower = K.power_moments(p, roots, w, mass, cen, J)
    return _new_partition(
        points=p,
        t=t,
        vertices=verts,
        offsets=I[I_CELLS],
        mass=mass,
        centroid=centroid,
        cost_per_agent=cpa,
        cost=total,
        polar_moment=polar,
        cost_lower_bound=lower,
        gradient=grad,
        mass_rate=mrate if rates else np.zeros_like(mass),
        centroid_rate=crate if rates else np.zeros_like(centroid),
        mec_center=V[V_MEC],
        mec_radius=S[S_MECR],
        covering_radius=cover,
        neighbor_index=nb_idx,
        neighbor_offsets=I[I_NEIGHBORS],
        integration_error=err,
    )


def _raster_grid(dens: Density, alpha: float, tol: float, mode: int) -> tuple[_F, _F] | None:
    """The grid lines of a Raster integrated exactly (f = d^2, error control on), else None."""
    if mode != MODE_NODES or alpha != 2.0 or tol == _INF or not isinstance(dens, Raster):
        return None
    return dens.grid_lines()


def check_tol(tol: Any) -> float:
    """``tol`` as a float: None gives ``DEFAULT_TOL``; ``inf`` turns error control off.

    Raises
    ------
    ValueError
        Unless tol is None, inf, or a number in [``MIN_TOL``, 1].
    """
    if tol is None:
        return DEFAULT_TOL
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.integer, np.floating)):
        raise ValueError(f"tol must be a number in [{MIN_TOL:g}, 1] or inf, got {tol!r}")
    v = float(tol)
    if v == _INF:
        return v
    if not (MIN_TOL <= v <= 1.0):  # also rejects NaN
        raise ValueError(f"tol must be a number in [{MIN_TOL:g}, 1] or inf, got {tol!r}")
    return v


def _check_errors(err: _F, tol: float, dens: Density, strict: bool, where: str = "") -> None:
    """Warn (or raise, when ``strict``) when a cell's estimated error exceeds tol."""
    over = np.flatnonzero(err > tol)
    if over.size == 0:
        return
    i = int(over[np.argmax(err[over])])
    msg = (
        f"{where}density {dens!r}: cell {i} has an estimated relative integration error of "
        f"{float(err[i]):.3g}, above tol = {tol:g} ({over.size} of {err.shape[0]} cells above "
        f"tol); the refinement budget ({_k().MAX_LEAVES_PER_CELL} triangles per cell, "
        f"{_k().MAX_LEAVES_TOTAL} per call) ran out. The density is probably discontinuous "
        "or sharper than the cells can resolve; pass a larger tol, or smooth the density"
    )
    if strict:
        raise ValueError(msg)
    warnings.warn(msg, IntegrationWarning, stacklevel=3)


def _adaptive_nodes(
    K: Any, p: _F, verts: _F, offsets: _I, dens: Density, t: float, alpha: float,
    rates: bool, s: int, l_ref: float, tol: float, S: _F, V: _F,
) -> tuple[float, float]:  # fmt: skip
    """The error-controlled quadrature for a density called on arrays of nodes: rounds of
    (evaluate the new leaves, refine) as the compiled path does, the density called once per
    round on the nodes of at most ``NODE_CHUNK`` leaves at a time. Writes S, V (and the
    estimates into S[S_ERR]); returns the cost totals."""
    n = p.shape[0]
    want = rates and not dens.is_static
    R = K.cell_radius(p, verts, offsets)
    LV, LC = K.initial_leaves(p, verts, offsets, s, l_ref)
    spec = dens.compiled_form(t)  # a Gaussian form under f = d^alpha: resolve its terms too
    if spec is not None and int(spec[0]) in (KIND_GAUSSIANS, KIND_NORMAL_FEATURES):
        LV, LC = K.presplit_gaussians(p, LV, LC, np.ascontiguousarray(spec[1], np.float64))
    T = LV.shape[0]
    LQ = np.empty((T, N_RAW))
    LE = np.empty((T, N_EST))
    todo = np.arange(T, dtype=np.int64)
    raw = np.zeros((n, N_RAW))
    err = np.zeros(n)
    max_total = max(K.MAX_LEAVES_TOTAL, T)
    while True:
        for c0 in range(0, todo.shape[0], NODE_CHUNK):
            idx = todo[c0 : c0 + NODE_CHUNK]
            q = K.leaf_nodes(p, LV, LC, idx, _RULE).T  # (m, 2)
            phi, dphi = _density_on(dens, q, t, want, p)
            bad = K.leaf_sums(p, LV, LC, idx, _RULE, phi, dphi, alpha, LQ, LE)
            _raise_bad_value(bad, phi, dphi, q, want)
        LV, LC, LQ, LE, todo, _ = K.refine(
            LV, LC, LQ, LE, n, R, tol, alpha, raw, err, K.MAX_LEAVES_PER_CELL, max_total
        )
        if todo.shape[0] == 0:
            break
    total, lower = K.finish(p, raw, err, want, S, V)
    return float(total), float(lower)


_FORM0 = np.zeros((1, 8))  # placeholder compiled form (modes 0 and 1)


def _integration(
    dens: Density, alpha: float, t: float, subdivisions: int | None, p: _F,
    spec: Any = _FROM_DENSITY,
) -> tuple[int, float, _F, _I, int, int, _F]:  # fmt: skip
    """How the engine integrates ``dens``: (mode, uniform value, node tables, table offsets,
    s, form kind, form). Closed-form moments for a uniform density with f = d^2; the
    density's compiled form (``spec``, by default ``dens.compiled_form(t)``) evaluated inside
    the kernels when it has one (f = d^2); otherwise quadrature nodes that the density is
    called on."""
    if dens.is_uniform and alpha == 2.0:
        value = float(dens.value) if isinstance(dens, Uniform) else float(dens(p[:1], t)[0])
        return MODE_UNIFORM, value, _TABLE0, _TAB_OFF0, 1, 0, _FORM0
    sub = dens.subdivisions if subdivisions is None else subdivisions
    hit = _TABLES.get(sub) if type(sub) is int else None
    if hit is None:
        hit = _tables(sub)
    s, table, tab_off = hit
    if alpha != 2.0:
        spec = None
    elif spec is _FROM_DENSITY:
        spec = dens.compiled_form(t)
    if spec is None:
        return MODE_NODES, 1.0, table, tab_off, s, 0, _FORM0
    kind, form = spec
    return MODE_FORM, 1.0, table, tab_off, s, int(kind), np.ascontiguousarray(form, np.float64)


_TABLES: dict[int, tuple[int, _F, _I]] = {}  # (s, stacked node tables) by valid int subdivision


def _tables(sub: Any) -> tuple[int, _F, _I]:
    """(s, stacked node tables, their offsets) of the subdivision ``sub`` (checked)."""
    s = check_subdivisions(sub)
    table, tab_off = stacked_tables(s)
    if type(sub) is int:
        _TABLES[sub] = (s, table, tab_off)
    return s, table, tab_off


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
    want = rates and not dens.is_static
    phi, dphi = _density_on(dens, q, t, want, p)
    bad, total, lower = K.reduce_nodes(p, node_off, nodes, phi, dphi, alpha, S, V)
    _raise_bad_value(bad, phi, dphi, q, want)
    return total, lower


def _density_on(dens: Density, q: _F, t: float, want: bool, p: _F) -> tuple[_F, _F]:
    """phi and (when ``want``, else empty) d(phi)/dt of ``dens`` at the nodes q (m, 2), of
    the shape the reductions need (a uniform density: its value at p[0] everywhere)."""
    if dens.is_uniform:
        phi = np.full(q.shape[0], float(dens(p[:1], t)[0]))
    else:
        phi = _call_density(dens, q, t)
    dphi = np.asarray(dens.time_derivative(q, t), dtype=np.float64) if want else _EMPTY_F
    if phi.shape != (q.shape[0],) or (want and dphi.shape != phi.shape):
        raise ValueError(
            f"density returned shape {phi.shape} (derivative {dphi.shape}) for {q.shape[0]} points"
        )
    return phi, dphi


def _raise_bad_value(bad: int, phi: _F, dphi: _F, q: _F, want: bool) -> None:
    """Raise ValueError naming the node of a reduction's code bad = -1 - q (bad >= 0: none)."""
    if bad < 0:
        b = -1 - bad
        raise ValueError(
            f"density returned an invalid value phi={phi[b]!r}"
            + (f", dphi/dt={dphi[b]!r}" if want else "")
            + f" at q = {q[b].tolist()} (densities must be finite and non-negative)"
        )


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
    K = _k()
    bad, verts, I, nb_idx, _, S, _, _, _, _, _ = K.cells_and_integrals(
        p, qv, qn, qo, domain.diameter, r, adaptive, False, bool(return_neighbors),
        MODE_SKIP, 1.0, _TABLE0, _TAB_OFF0, 1, 1.0, 0, _FORM0, False, _INF, _RULE,
    )  # fmt: skip
    if bad >= 0:
        _raise_bad_point(p, domain, bad)
    if return_neighbors:
        return verts, I[I_CELLS], S[S_RADIUS], nb_idx, I[I_NEIGHBORS]
    return verts, I[I_CELLS], S[S_RADIUS]


def cell_integrals(
    vertices: ArrayLike,
    offsets: ArrayLike,
    generators: ArrayLike,
    density: Density | None = None,
    t: float = 0.0,
    subdivisions: int | None = None,
    *,
    domain: ConvexPolygon | None = None,
    tol: float | None = None,
    strict: bool = False,
    return_error: bool = False,
) -> tuple[_F, ...]:
    """Integrals of the density over given convex cells, with the engine's quadrature.

    Parameters
    ----------
    vertices : (V, 2) counter-clockwise convex cells, flat; offsets : (n + 1,) int, cell i is
        ``vertices[offsets[i]:offsets[i+1]]`` (as returned by :func:`sensed_cells`).
    generators : (n, 2) p_i, the root of each cell's fan (each p_i must lie in its cell,
        as generators do).
    density, t, subdivisions, tol, strict : as in :func:`partition`.
    domain : ConvexPolygon, optional
        The domain the cells live in; its bounding box sets the length above which fan
        triangles are split further (as in :func:`partition`, which this then matches
        exactly). Default: the bounding box of the given vertices.
    return_error : bool
        Also return the estimated relative error of each cell (as
        ``Partition.integration_error``).

    Returns
    -------
    mass : (n,) M_i
    centroid : (n, 2) C_i (= p_i when M_i == 0)
    second_moment : (n,) integral of ||q - p_i||^2 phi over the cell (H_i for f = d^2)
    mass_rate : (n,) dM_i/dt at the fixed cell (zero for static densities)
    centroid_rate : (n, 2) dC_i/dt at the fixed cell
    integration_error : (n,), only with ``return_error``

    Raises
    ------
    ValueError
        For bad shapes or offsets, non-finite input, or a cell given clockwise (its signed
        area is negative: the integrals would come out negated); with ``strict``, when a
        cell misses ``tol``.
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
    _check_orientation(v, o)
    tol_ = check_tol(tol)
    K = _k()
    t = float(t)
    if dens.is_uniform:
        value = float(dens(g[:1], t)[0]) if g.shape[0] else 1.0
        _, _, S, V = K.integrate_cells(
            g, v, o, 0, value, _TABLE0, _TAB_OFF0, 1, 1.0, 0, _FORM0, False, _INF, _RULE
        )
    else:
        mode, _, table, tab_off, s, kind, form = _integration(dens, 2.0, t, subdivisions, g)
        mode = _prefer_gauss(mode, kind, form, tol_)
        if domain is not None:
            bounds = domain.bounds
        elif v.shape[0]:
            lo, hi = v.min(axis=0), v.max(axis=0)
            bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        else:
            bounds = (0.0, 0.0, 1.0, 1.0)
        l_ref = max(_reference_edge(bounds), 1e-300)
        rates = not dens.is_static
        grid = _raster_grid(dens, 2.0, tol_, mode)
        leaves = mode == MODE_NODES and tol_ < _INF and grid is None
        nodes, node_off, S, V = K.integrate_cells(
            g, v, o, MODE_SKIP if leaves or grid is not None else mode, 1.0, table, tab_off, s,
            l_ref, kind, form, rates, tol_, _RULE,
        )  # fmt: skip
        if grid is not None:
            nodes, node_off = K.raster_nodes(g, v, o, grid[0], grid[1], degree4_rule())
            _reduce(K, g, node_off, nodes, dens, t, 2.0, True, S, V)
        elif leaves:
            _adaptive_nodes(K, g, v, o, dens, t, 2.0, True, s, l_ref, tol_, S, V)
        elif mode == MODE_NODES:
            _reduce(K, g, node_off, nodes, dens, t, 2.0, True, S, V)
        if tol_ < _INF:
            _check_errors(S[S_ERR], tol_, dens, strict)
    out = (S[S_MASS], V[V_CENTROID], S[S_JP], S[S_MRATE], V[V_CRATE])
    return (*out, S[S_ERR]) if return_error else out


def _check_orientation(v: _F, o: _I) -> None:
    """Raise ValueError naming the first cell (of >= 3 vertices) whose signed area is
    negative beyond rounding (a clockwise cell)."""
    if v.shape[0] == 0:
        return
    nxt = np.arange(1, v.shape[0] + 1)
    ends = o[1:][np.diff(o) > 0]
    nxt[ends - 1] = o[:-1][np.diff(o) > 0]  # the last vertex of each cell wraps to its first
    cr = v[:, 0] * v[nxt, 1] - v[nxt, 0] * v[:, 1]
    mag = np.abs(v[:, 0] * v[nxt, 1]) + np.abs(v[nxt, 0] * v[:, 1])
    starts = o[:-1]
    nonempty = np.diff(o) > 0
    area2 = np.zeros(o.shape[0] - 1)
    scale = np.zeros(o.shape[0] - 1)
    area2[nonempty] = np.add.reduceat(cr, starts[nonempty])
    scale[nonempty] = np.add.reduceat(mag, starts[nonempty])
    bad = np.flatnonzero((np.diff(o) >= 3) & (area2 < -1e-12 * scale))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"cell {i} is clockwise (signed area {0.5 * float(area2[i]):.6g}); cells must be "
            "given counter-clockwise, as sensed_cells and partition return them"
        )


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
    return _density_values(as_density(density), a, float(t))


def _density_values(dens: Density, a: _F, t: float, spec: Any = _FROM_DENSITY) -> _F:
    """:func:`density_values` from checked arguments (``a`` (m, 2) C-contiguous float64);
    ``spec``: the density's ``compiled_form(t)`` when the caller holds it (see
    :func:`_voronoi_partition`)."""
    if spec is _FROM_DENSITY:
        spec = dens.compiled_form(t)
    if spec is not None:
        bad, vals = _k().form_at(int(spec[0]), np.ascontiguousarray(spec[1], np.float64), a)
        if bad >= 0:
            raise ValueError(f"q must be finite, got q[{bad}] = {a[bad].tolist()}")
        return vals  # type: ignore[no-any-return]
    out = _call_density(dens, a, t)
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


_ComplexWarning = getattr(getattr(np, "exceptions", np), "ComplexWarning", Warning)


def _call_density(dens: Density, a: _F, t: float) -> _F:
    """``dens(a, t)`` as float64, with ``ValueError`` (not a numpy warning, a raw
    ``TypeError``) for complex values and for a callable that does not take ``(q, t)``.
    Complex values are caught on the main thread (the warnings filters are process-wide;
    the envs evaluate their density there first, when they are built)."""
    try:
        if threading.current_thread() is not threading.main_thread():
            return _as_real(dens, dens(a, t))
        with warnings.catch_warnings():
            warnings.simplefilter("error", _ComplexWarning)
            return _as_real(dens, dens(a, t))
    except _ComplexWarning:
        raise ValueError(_complex_message(dens)) from None
    except TypeError as err:
        raise ValueError(
            f"density {type(dens).__name__} could not be evaluated at (q, t): {err} (a "
            "time-varying density, such as DensityFunction(fn, static=False), calls fn(q, t))"
        ) from err


def _as_real(dens: Density, raw: Any) -> _F:
    if np.iscomplexobj(raw):
        raise ValueError(_complex_message(dens))
    return np.asarray(raw, dtype=np.float64)


def _complex_message(dens: Density) -> str:
    return (
        f"density {type(dens).__name__} returned complex values (densities must be real, "
        "finite and non-negative)"
    )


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
    # on a centred copy scaled to [-1, 1]: coordinates near the overflow or underflow limits
    # (1e200, 1e-200) keep their digits through the squares of the circumcircle formulas
    big = float(np.max(np.abs(q)))
    if big == 0.0:
        return np.zeros(2), 0.0
    z = q / big
    mid = 0.5 * (z.max(axis=0) + z.min(axis=0))
    z = z - mid
    ext = float(np.max(np.abs(z)))
    if ext == 0.0:
        return q[0].copy(), 0.0
    cx, cy, r = _k().mec(np.ascontiguousarray(z / ext))
    return (np.array([cx, cy]) * ext + mid) * big, float(r) * ext * big
