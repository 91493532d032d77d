"""The reference implementation: short, obviously correct, slow. The test oracle.

Cells are built with shapely straight from the definitions: the bounded Voronoi cell
V_i is Q intersected with the half-planes S_ij = {q : ||q - p_i|| <= ||q - p_j||}
(eq. (5) with R = inf). ``algorithm="voronoi"`` instead clips
``shapely.voronoi_polygons(..., ordered=True)`` to Q: much faster for many agents (the
benchmark uses it), but GEOS mishandles some degenerate inputs (coincident generators
raise, eight cocircular generators give overlapping cells), so it is not the default. Integrals use closed-form polygon moments for a uniform density
with f = d^2 and otherwise the same fan quadrature as the fast engine (16-point
degree-8 rule on the s x s subdivision of the triangles (p_i, v_k, v_k+1)), in plain
numpy, one cell at a time. Minimum enclosing circles are found by brute force over
all pairs and triples of cell vertices.

Conventions shared with the fast engine (:func:`coverage_env.geometry.partition`):

- generators closer than ``1e-9 * diameter(Q)`` are coincident; among coincident
  generators the lowest index owns the cell, the others get an empty cell (no
  vertices, zero mass, centroid = generator, MEC = generator with radius 0) and are
  nobody's neighbour (they cut no cell: their bisectors are their owner's);
- a zero-mass cell has centroid = generator and zero rates;
- j is a Voronoi neighbour of i when V_i and V_j share an edge longer than
  ``EDGE_TOL * diameter(Q)`` (``EDGE_TOL = 1e-10``, the fast engine's threshold); here the
  shared edge is measured directly: the overlap, along the bisector of p_i and p_j, of the
  parts of both cells' boundaries that lie on it (within ``LINE_TOL * diameter(Q)`` plus
  the rounding of Q's coordinates);
- vertex order (the fast engine's, so that observations built from either agree): each
  cell is counter-clockwise, starting where the fast engine's clipping leaves it. The
  engine starts from Q's vertices in Q's order and clips by the bisectors of the other
  generators in a fixed order (nearest first for teams of up to ``SMALL_TEAM`` agents;
  larger teams by square rings of a bucket grid, nearest first within a ring); a cut that
  removes the current first vertex makes the end of the new edge (the point where the
  boundary re-enters the half-plane) the first vertex. The halfplanes algorithm below
  intersects in that same order and follows the first vertex the same way (the
  ``"voronoi"`` algorithm has no such order: its cells start at GEOS's first vertex).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry._k_layout import SMALL_TEAM  # the fast engine's (no buckets up to it)
from coverage_env.geometry.performance import PerformanceLike, as_performance
from coverage_env.geometry.power import check_weights
from coverage_env.geometry.quadrature import fan_node_table
from coverage_env.geometry.types import Partition

__all__ = [
    "reference_partition",
    "reference_cells",
    "reference_mec",
    "polygon_moments",
    "fan_integrals",
    "COINCIDENT_TOL",
    "EDGE_TOL",
    "LINE_TOL",
    "SMALL_TEAM",
]

_F = NDArray[np.float64]

COINCIDENT_TOL = 1e-9  # times diameter(Q): closer generators coincide (closer pairs than
# this give cells thinner than rounding, whose neighbour relations are not resolvable)
EDGE_TOL = 1e-10  # times diameter(Q): shorter shared boundaries do not make neighbours
LINE_TOL = 1e-12  # times diameter(Q): a cell vertex this close to a bisector lies on it
# (plus _ROUNDING units in the last place of Q's coordinates: far from the origin the
# vertices themselves carry that much rounding)
_ROUNDING = 64.0 * float(np.finfo(np.float64).eps)
CLIP_EPS = 1e-14  # times diameter(Q): the fast engine's in/out margin of a clip


def _halfplane(pi: _F, pj: _F, size: float, h: float | None = None) -> shapely.Polygon:
    """The half-plane {q : ||q - p_i|| <= ||q - p_j||} cut to a square of side ~ 2 size;
    with ``h``, {q : (q - p_i) . u <= h} (u from p_i to p_j; the power bisector for
    h = :func:`_power_offset`)."""
    u = (pj - pi) / np.linalg.norm(pj - pi)  # towards p_j
    m = 0.5 * (pi + pj) if h is None else pi + h * u
    t = np.array([-u[1], u[0]])
    return shapely.Polygon(
        [m + size * t, m - size * t, m - size * t - size * u, m + size * t - size * u]
    )


def _ccw_vertices(g: shapely.Geometry, dup_tol: float = 0.0) -> _F:
    if g.is_empty or g.area <= 0.0:
        return np.zeros((0, 2))
    if g.geom_type != "Polygon":  # a sliver collection: keep the largest polygon
        g = max(
            (x for x in getattr(g, "geoms", []) if x.geom_type == "Polygon"), key=lambda x: x.area
        )
    g = shapely.geometry.polygon.orient(g, 1.0)
    v = np.asarray(g.exterior.coords, dtype=np.float64)[:-1]
    # drop vertices within dup_tol of the previous kept one (and a last one within dup_tol
    # of the first), as the fast engine does, then collinear ones (shapely keeps some), so
    # that the vertex lists and the fan triangulation from the generator match the engine's
    if dup_tol > 0.0 and v.shape[0] > 3:
        kept = [0]
        for k in range(1, v.shape[0]):
            if float(np.sum((v[k] - v[kept[-1]]) ** 2)) > dup_tol * dup_tol:
                kept.append(k)
        if len(kept) > 1 and float(np.sum((v[kept[-1]] - v[0]) ** 2)) <= dup_tol * dup_tol:
            kept.pop()
        v = v[kept]
    while v.shape[0] > 3:
        e_in = v - np.roll(v, 1, axis=0)
        e_out = np.roll(v, -1, axis=0) - v
        cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
        lens = np.linalg.norm(e_in, axis=1) * np.linalg.norm(e_out, axis=1)
        flat = np.abs(cross) <= 1e-12 * lens
        if not flat.any():
            break
        v = np.delete(v, int(np.flatnonzero(flat)[0]), axis=0)
    return v


def _line_tol(domain: ConvexPolygon) -> float:
    """Distance within which a cell vertex lies on a bisector (see LINE_TOL)."""
    return LINE_TOL * domain.diameter + _ROUNDING * float(np.max(np.abs(domain.vertices)))


def _owners(points: _F, domain: ConvexPolygon, weights: _F | None = None) -> NDArray[np.bool_]:
    """True for generators that own their cell (lowest index among coincident ones; with
    weights, the largest weight, ties to the lowest index)."""
    tol = COINCIDENT_TOL * domain.diameter
    n = points.shape[0]
    own = np.ones(n, dtype=bool)
    for i in range(n):
        if weights is None:
            d = np.linalg.norm(points[:i] - points[i], axis=1)
            if np.any(d <= tol):
                own[i] = False
            continue
        close = np.linalg.norm(points - points[i], axis=1) <= tol
        close[i] = False
        k = np.flatnonzero(close)
        if np.any((weights[k] > weights[i]) | ((weights[k] == weights[i]) & (k < i))):
            own[i] = False
    return own


def _power_offset(pi: _F, pj: _F, wi: float, wj: float) -> float:
    """h with {q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j} = {q : (q - p_i) . u <= h},
    u the unit vector from p_i to p_j: h = d / 2 + (w_i - w_j) / (2 d)."""
    d = float(np.linalg.norm(pj - pi))
    return 0.5 * d + 0.5 * (wi - wj) / d


def _clip_order(points: _F, domain: ConvexPolygon, i: int) -> NDArray[np.int64]:
    """The other generators in the order in which the fast engine offers their bisectors to
    cell i: by squared distance (ties by index) for teams of up to ``SMALL_TEAM``; else by
    the Chebyshev ring of their bucket around p_i's bucket on the engine's grid (about two
    agents per bucket over Q's bounding box), then squared distance, then bucket row,
    column and index (the order in which the engine gathers and stably sorts a ring)."""
    n = points.shape[0]
    dx = points[:, 0] - points[i, 0]
    dy = points[:, 1] - points[i, 1]
    d2 = dx * dx + dy * dy  # the engine's rounding
    idx = np.arange(n)
    if n <= SMALL_TEAM:
        order = np.lexsort((idx, d2))
    else:
        qv = domain.vertices
        xmin, xmax = float(qv[:, 0].min()), float(qv[:, 0].max())
        ymin, ymax = float(qv[:, 1].min()), float(qv[:, 1].max())
        w = max(xmax - xmin, 1e-300)
        hgt = max(ymax - ymin, 1e-300)
        hb = np.sqrt(2.0 * w * hgt / n)
        gx = max(1, min(int(w / hb) + 1, 4096))
        gy = max(1, min(int(hgt / hb) + 1, 4096))
        bx = np.clip(((points[:, 0] - xmin) / (w / gx)).astype(np.int64), 0, gx - 1)
        by = np.clip(((points[:, 1] - ymin) / (hgt / gy)).astype(np.int64), 0, gy - 1)
        ring = np.maximum(np.abs(bx - bx[i]), np.abs(by - by[i]))
        order = np.lexsort((idx, bx, by, d2, ring))
    return order[order != i]


def _next_first(
    first: _F, cell: _F, pi: _F, pj: _F, d: float, eps: float, tol: float, h: float | None = None
) -> _F:
    """The fast engine's first vertex after clipping by the bisector of (p_i, p_j) (at
    offset ``h`` from p_i, default d / 2): the old one if the half-plane keeps it (within
    ``eps``), else the end of the new edge, i.e. the vertex of the new cell on the bisector
    farthest along its CCW direction."""
    u = (pj - pi) / d
    h = 0.5 * d if h is None else h
    if float((first - pi) @ u) - h <= eps:
        return first
    s = (cell - pi) @ u - h
    on = np.flatnonzero(np.abs(s) <= tol)
    if on.size == 0:  # rounding beyond tol: the vertices nearest to the bisector
        on = np.flatnonzero(np.abs(s) <= np.abs(s).min() * 2.0 + tol)
    t = np.array([-u[1], u[0]])  # the direction of the new edge (the cell on its left)
    return cell[on[int(np.argmax((cell[on] - pi) @ t))]].copy()


def _starting_at(v: _F, first: _F) -> _F:
    """The CCW vertex list v rotated to start at its vertex nearest to ``first``."""
    if v.shape[0] == 0:
        return v
    k = int(np.argmin(np.sum((v - first) ** 2, axis=1)))
    return np.roll(v, -k, axis=0)


def reference_cells(
    points: _F,
    domain: ConvexPolygon,
    radius: float = np.inf,
    algorithm: str = "halfplanes",
    weights: _F | None = None,
) -> list[_F]:
    """Cells W(p_i, radius) of eq. (5) (the Voronoi cells for ``radius = inf``), CCW.

    ``algorithm`` is ``"halfplanes"`` (intersect Q with every S_ij, j within radius, in the
    fast engine's order, so each cell also starts at the fast engine's first vertex; the
    default) or ``"voronoi"`` (shapely's ordered Voronoi diagram clipped to Q; needs
    distinct generators in general position and ``radius = inf``; cells start anywhere).
    ``weights`` (n,) (halfplanes only): the power cells, S_ij the power half-planes
    {q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j} (a cell may come out empty).
    """
    p = domain.validate_points(points)
    n = p.shape[0]
    Q = shapely.Polygon(domain.vertices)
    own = _owners(p, domain, weights)
    if algorithm == "voronoi":
        if weights is not None:
            raise ValueError("the voronoi algorithm has no weights; use algorithm='halfplanes'")
        if not own.all() or not np.isinf(radius):
            raise ValueError("the voronoi algorithm needs distinct generators and radius = inf")
        if n == 1:
            return [np.array(domain.vertices)]
        regions = shapely.voronoi_polygons(shapely.MultiPoint(p), extend_to=Q, ordered=True)
        dup = 4.0 * CLIP_EPS * domain.diameter
        return [_ccw_vertices(g.intersection(Q), dup) for g in regions.geoms]
    if algorithm != "halfplanes":
        raise ValueError(f"unknown algorithm {algorithm!r}")
    size = 4.0 * domain.diameter
    tol = COINCIDENT_TOL * domain.diameter
    eps = CLIP_EPS * domain.diameter
    line_tol = _line_tol(domain)
    dup = 4.0 * eps  # the fast engine's near-duplicate vertex distance
    cells = []
    for i in range(n):
        if not own[i]:
            cells.append(np.zeros((0, 2)))
            continue
        cell = Q
        verts = np.array(domain.vertices)
        first = verts[0].copy()
        dist = np.linalg.norm(p - p[i], axis=1)
        for j in _clip_order(p, domain, i):
            if not own[j] or not tol < dist[j] <= radius:
                continue  # (a coincident non-owner's bisector is its owner's)
            # skip half-planes that contain the whole (convex) cell: the intersection is a
            # no-op (within the fast engine's margin, so that both keep the same vertices)
            u = (p[j] - p[i]) / dist[j]
            h = None if weights is None else _power_offset(p[i], p[j], weights[i], weights[j])
            if h is None:
                if np.all((verts - 0.5 * (p[i] + p[j])) @ u <= eps):
                    continue
            elif np.all((verts - p[i]) @ u - h <= eps):
                continue
            # (a power line that misses the cell with the cell outside: the square lies on
            # the line's inner side, so the intersection is empty, as it should be)
            cell = cell.intersection(_halfplane(p[i], p[j], size, h))
            if cell.is_empty or cell.area <= 0.0:
                cell = shapely.Polygon()
                verts = verts[:0]
                break
            verts = _ccw_vertices(cell, dup)
            first = _next_first(first, verts, p[i], p[j], dist[j], eps, line_tol, h)
        cells.append(_starting_at(_ccw_vertices(cell, dup), first))
    return cells


def polygon_moments(cell: _F, origin: _F) -> tuple[float, _F, float]:
    """Area, first moment (2,) and polar second moment of a CCW polygon about ``origin``."""
    if cell.shape[0] < 3:
        return 0.0, np.zeros(2), 0.0
    r = cell - origin
    x, y = r[:, 0], r[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y1 - x1 * y
    area = float(np.sum(cr)) / 2.0
    first = np.array([np.sum((x + x1) * cr), np.sum((y + y1) * cr)]) / 6.0
    polar = float(np.sum(cr * (x * x + x * x1 + x1 * x1 + y * y + y * y1 + y1 * y1))) / 12.0
    return area, first, polar


def fan_integrals(
    cell: _F, p: _F, density: Density, t: float, s: int, alpha: float, l_ref: float = np.inf
) -> tuple[float, _F, float, float, _F, float, _F]:
    """Fan quadrature over one cell about its generator p.

    The triangle (p, v_k, v_k+1) gets the regular subdivision max(s, ceil(s * edge /
    l_ref)), at most 4 s, for its longest edge (the engine's rule). Returns mass, first moment
    about p (2,), polar moment about p, cost integral of ||q - p||^alpha phi, gradient (2,)
    of eq. (2), mass rate and rate of the first moment about p (2,).
    """
    if cell.shape[0] < 3:
        return 0.0, np.zeros(2), 0.0, 0.0, np.zeros(2), 0.0, np.zeros(2)
    rs, ws = [], []
    for k in range(cell.shape[0]):
        a, b = cell[k] - p, cell[(k + 1) % cell.shape[0]] - p
        edge = max(np.linalg.norm(a), np.linalg.norm(b), np.linalg.norm(b - a))
        sub = min(max(int(np.ceil(s * edge / l_ref)), s), 4 * s)
        table = fan_node_table(sub)
        rs.append(table[:, :1] * a + table[:, 1:2] * b)
        ws.append(0.5 * (a[0] * b[1] - a[1] * b[0]) * table[:, 2])
    r = np.concatenate(rs)
    w = np.concatenate(ws)
    q = p + r
    phi = np.asarray(density(q, t), dtype=np.float64)
    dphi = np.zeros_like(phi) if density.is_static else np.asarray(density.time_derivative(q, t))
    d2 = np.sum(r * r, axis=1)
    mass = float(np.sum(w * phi))
    first = (w * phi) @ r
    polar = float(np.sum(w * phi * d2))
    cost = polar if alpha == 2.0 else float(np.sum(w * phi * d2 ** (alpha / 2.0)))
    if alpha == 2.0:
        grad = -2.0 * first
    else:
        grad = -alpha * ((w * phi * d2 ** (alpha / 2.0 - 1.0)) @ r)
    return mass, first, polar, cost, grad, float(np.sum(w * dphi)), (w * dphi) @ r


def reference_mec(vertices: _F) -> tuple[_F, float]:
    """Minimum enclosing circle of a point set by brute force over pairs and triples."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.shape[0] == 0:
        raise ValueError("minimum enclosing circle of an empty point set")
    origin = v[0].copy()
    v = v - origin  # work relative to one point: small sets far from 0 keep their digits
    spread = float(np.max(np.ptp(v, axis=0)))
    if spread == 0.0:
        return origin, 0.0
    cands = []
    for i, j in itertools.combinations(range(v.shape[0]), 2):
        cands.append((0.5 * (v[i] + v[j]), 0.5 * float(np.linalg.norm(v[i] - v[j]))))
    for i, j, k in itertools.combinations(range(v.shape[0]), 3):
        a, b, c = v[i], v[j], v[k]
        d = 2.0 * (a[0] * (b[1] - c[1]) + b[0] * (c[1] - a[1]) + c[0] * (a[1] - b[1]))
        if abs(d) < 1e-14 * spread * spread:
            continue
        ux = ((a @ a) * (b[1] - c[1]) + (b @ b) * (c[1] - a[1]) + (c @ c) * (a[1] - b[1])) / d
        uy = ((a @ a) * (c[0] - b[0]) + (b @ b) * (a[0] - c[0]) + (c @ c) * (b[0] - a[0])) / d
        cc = np.array([ux, uy])
        cands.append((cc, float(np.linalg.norm(a - cc))))
    best_c, best_r = np.zeros(2), np.inf
    for c, r in cands:
        if r < best_r and np.all(np.linalg.norm(v - c, axis=1) <= r + 1e-10 * spread):
            best_c, best_r = c, r
    return origin + best_c, float(best_r)


def _shared_edge(ci: _F, cj: _F, pi: _F, pj: _F, tol: float, h: float | None = None) -> float:
    """Length of V_i ∩ V_j: the overlap, along the bisector of (p_i, p_j) (the power
    bisector at offset ``h`` from p_i when given), of the parts of both cells' boundaries
    within ``tol`` of it (0 when either touches it in a point)."""
    d = pj - pi
    u = d / np.linalg.norm(d)
    t = np.array([-u[1], u[0]])
    m = 0.5 * (pi + pj) if h is None else pi + h * u
    spans = []
    for c in (ci, cj):
        on = np.abs((c - m) @ u) <= tol
        if np.count_nonzero(on) < 2:
            return 0.0
        along = (c[on] - m) @ t
        spans.append((float(along.min()), float(along.max())))
    return max(0.0, min(spans[0][1], spans[1][1]) - max(spans[0][0], spans[1][0]))


def _neighbors(
    cells: list[_F], p: _F, domain: ConvexPolygon, weights: _F | None = None
) -> list[NDArray[np.int64]]:
    """j is a neighbour of i when V_i ∩ V_j is an edge longer than ``EDGE_TOL * diameter``
    (see :func:`_shared_edge`; on the power bisector with weights); each list nearest
    first, ties by index."""
    n = len(cells)
    diam = domain.diameter
    line_tol = _line_tol(domain)
    polys = np.array([shapely.Polygon(c) if c.shape[0] >= 3 else shapely.Polygon() for c in cells])
    nbrs: list[list[int]] = [[] for _ in range(n)]
    # candidate pairs: cells that touch (up to a band far wider than any rounding)
    a, b = shapely.STRtree(polys).query(polys, predicate="dwithin", distance=1e-9 * diam)
    keep = a < b
    for i, j in zip(a[keep], b[keep]):
        i, j = int(i), int(j)
        h = None if weights is None else _power_offset(p[i], p[j], weights[i], weights[j])
        if _shared_edge(cells[i], cells[j], p[i], p[j], line_tol, h) > EDGE_TOL * diam:
            nbrs[i].append(j)
            nbrs[j].append(i)
    out = []
    for i in range(n):
        js = np.array(sorted(nbrs[i]), dtype=np.int64)
        dx, dy = p[js, 0] - p[i, 0], p[js, 1] - p[i, 1]
        d2 = dx * dx + dy * dy  # the same rounding as the fast engine, so ties break alike
        out.append(js[np.lexsort((js, d2))] if js.size else js)
    return out


def reference_partition(
    points: _F,
    domain: ConvexPolygon,
    density: Density | None = None,
    t: float = 0.0,
    *,
    performance: PerformanceLike = "d2",
    subdivisions: int | None = None,
    compute_mec: bool = True,
    compute_rates: bool = True,
    algorithm: str = "halfplanes",
    weights: ArrayLike | None = None,
) -> Partition:
    """The partition and its integrals computed the slow, obvious way (the test oracle).

    Same arguments and result as :func:`coverage_env.geometry.partition`; ``algorithm`` as
    in :func:`reference_cells`. With ``weights``: the power cells of
    :func:`reference_cells`, and H_i the integral of ||q - p_i||^2 - w_i (see
    :mod:`coverage_env.geometry.power`): closed-form moments about p_i for a uniform
    density, else the fan quadrature rooted at the cell's point nearest p_i (shapely's
    ``shortest_line``), J carried to p_i as J_C + M ||C - p_i||^2.
    """
    dens = as_density(density)
    perf = as_performance(performance)
    s = int(dens.subdivisions if subdivisions is None else subdivisions)
    if s < 1:
        raise ValueError(f"subdivisions must be a positive integer, got {subdivisions!r}")
    p = domain.validate_points(points)
    n = p.shape[0]
    if n == 0:
        raise ValueError("points must hold at least one generator, got shape (0, 2)")
    if weights is not None:
        w = check_weights(weights, n, perf.alpha)
        if np.all(w == w[0]):  # the Voronoi cells; H_i lowered by w_0 M_i
            P = reference_partition(
                p, domain, dens, t, performance=perf, subdivisions=subdivisions,
                compute_mec=compute_mec, compute_rates=compute_rates, algorithm=algorithm,
            )  # fmt: skip
            if w[0] == 0.0:
                return P
            cpa = P.cost_per_agent - w * P.mass
            return dataclasses.replace(
                P, cost_per_agent=cpa, cost=float(np.sum(cpa)),
                cost_lower_bound=P.cost_lower_bound - float(np.sum(w * P.mass)),
            )  # fmt: skip
        return _power_reference(p, w, domain, dens, t, s, compute_mec, compute_rates)
    cells = reference_cells(p, domain, algorithm=algorithm)
    l_ref, mass, centroid, cost, polar_c, mrate, crate = _outputs(p, domain)
    grad = np.zeros((n, 2))
    for i, c in enumerate(cells):
        if dens.is_uniform and perf.is_d2:
            value = float(dens(p[i : i + 1], t)[0])
            area, first, polar = polygon_moments(c, p[i])
            m, first, polar = value * area, value * first, value * polar
            h, g, md, fd = polar, -2.0 * first, 0.0, np.zeros(2)
        else:
            m, first, polar, h, g, md, fd = fan_integrals(c, p[i], dens, t, s, perf.alpha, l_ref)
        mass[i], cost[i], grad[i] = m, h, g
        if m > 0.0:
            off = first / m  # C - p
            centroid[i] = p[i] + off
            polar_c[i] = max(0.0, polar - m * float(off @ off))
            if compute_rates and not dens.is_static:
                mrate[i] = md
                crate[i] = (fd - md * off) / m
    return _assemble(
        p, t, domain, cells, None, compute_mec, mass, centroid, cost, polar_c,
        float(np.sum(polar_c)), grad, mrate, crate,
    )  # fmt: skip


def _assemble(
    p: _F, t: float, domain: ConvexPolygon, cells: list[_F], weights: _F | None,
    compute_mec: bool, mass: _F, centroid: _F, cost: _F, polar_c: _F, lower: float,
    grad: _F, mrate: _F, crate: _F,
) -> Partition:  # fmt: skip
    """The reference :class:`Partition` from its cells and per-cell integrals: enclosing
    circles, covering radius, neighbours (power bisectors with ``weights``) and packing."""
    n = p.shape[0]
    mec_c = p.copy()
    mec_r = np.zeros(n)
    if compute_mec:
        for i, c in enumerate(cells):
            if c.shape[0]:
                mec_c[i], mec_r[i] = reference_mec(c)
    cover = max(
        float(np.max(np.linalg.norm(c - p[i], axis=1))) for i, c in enumerate(cells) if c.shape[0]
    )
    nbrs = (
        _neighbors(cells, p, domain) if weights is None else _neighbors(cells, p, domain, weights)
    )
    offsets = np.zeros(n + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([c.shape[0] for c in cells])
    noff = np.zeros(n + 1, dtype=np.int64)
    noff[1:] = np.cumsum([x.size for x in nbrs])
    return Partition(
        points=p,
        t=float(t),
        vertices=np.concatenate(cells, axis=0) if n else np.zeros((0, 2)),
        offsets=offsets,
        mass=mass,
        centroid=centroid,
        cost_per_agent=cost,
        cost=float(np.sum(cost)),
        polar_moment=polar_c,
        cost_lower_bound=lower,
        gradient=grad,
        mass_rate=mrate,
        centroid_rate=crate,
        mec_center=mec_c,
        mec_radius=mec_r,
        covering_radius=cover,
        neighbor_index=np.concatenate(nbrs).astype(np.int64) if n else np.zeros(0, np.int64),
        neighbor_offsets=noff,
    )


def _outputs(p: _F, domain: ConvexPolygon) -> tuple[float, _F, _F, _F, _F, _F, _F]:
    """The reference edge of the fan quadrature (as the engine's) and the per-cell outputs
    to fill: mass, centroid (= p), cost, polar moment, mass rate, centroid rate (zeros)."""
    xmin, ymin, xmax, ymax = domain.bounds
    l_ref = 0.25 * float(np.hypot(xmax - xmin, ymax - ymin))
    n = p.shape[0]
    return l_ref, np.zeros(n), p.copy(), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, 2))


def _power_reference(
    p: _F, w: _F, domain: ConvexPolygon, dens: Density, t: float, s: int, compute_mec: bool,
    compute_rates: bool,
) -> Partition:  # fmt: skip
    """:func:`reference_partition` with unequal weights (f = d^2)."""
    cells = reference_cells(p, domain, weights=w)
    l_ref, mass, centroid, cost, polar_c, mrate, crate = _outputs(p, domain)
    for i, c in enumerate(cells):
        if c.shape[0] < 3:
            continue  # an empty cell: zero mass, centroid = generator
        if dens.is_uniform:
            value = float(dens(p[i : i + 1], t)[0])
            area, first, polar = polygon_moments(c, p[i])
            m = value * area
            if m > 0.0:
                off = value * first / m
                centroid[i] = p[i] + off
                polar_c[i] = max(0.0, value * polar - m * float(off @ off))
            cost[i] = value * polar - w[i] * m
        else:
            line = shapely.shortest_line(shapely.Polygon(c), shapely.Point(p[i]))
            root = np.array(line.coords[0])  # the cell's point nearest p_i
            m, first, polar, _, _, md, fd = fan_integrals(c, root, dens, t, s, 2.0, l_ref)
            if m > 0.0:
                off = first / m  # C - root
                centroid[i] = root + off
                polar_c[i] = max(0.0, polar - m * float(off @ off))
                g = centroid[i] - p[i]
                cost[i] = polar_c[i] + m * float(g @ g) - w[i] * m
                if compute_rates and not dens.is_static:
                    mrate[i] = md
                    crate[i] = (fd - md * off) / m
        mass[i] = m
    return _assemble(
        p, t, domain, cells, w, compute_mec, mass, centroid, cost, polar_c,
        float(np.sum(polar_c - w * mass)), 2.0 * mass[:, None] * (p - centroid), mrate, crate,
    )  # fmt: skip
