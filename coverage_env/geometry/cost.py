"""The locational cost H(P, W) of an arbitrary partition W (the paper's eq. (1)).

The paper writes the cost of agents P serving the regions W = {W_1, ..., W_n} of Q as

    H(P, W) = sum_i integral over W_i of f(||q - p_i||) phi(q) dq,

and shows that for fixed P the Voronoi partition minimises it over all partitions (so that
H_V(P) = H(P, V(P)), eq. (3), is the cost to descend). :func:`cost_of_partition` evaluates
H(P, W) for any partition given as polygons (convex or not, a generator inside its region
or not), so that claim can be checked and alternative assignments compared.

A convex region that contains its agent is fanned from the agent as the engine fans a
Voronoi cell (so H(P, V(P)) equals the engine's H_V to rounding); other regions are
ear-clipped into triangles. Each triangle is integrated with the engine's
symmetric 16-point degree-8 rule, subdivided s x s as the engine does (a triangle longer
than a quarter of the diagonal of Q's bounding box gets proportionally more, at most 4 s).
For a uniform density and f = d^2 the rule is exact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry.engine import density_values
from coverage_env.geometry.performance import PerformanceLike, as_performance
from coverage_env.geometry.quadrature import check_subdivisions, fan_node_table

__all__ = ["cost_of_partition", "triangulate_polygon"]

_F = NDArray[np.float64]

PARTITION_TOLERANCE = 1e-9  # relative area mismatch accepted by the partition check
REFERENCE_EDGE_FRACTION = 0.25  # as in the engine


def _signed_area(v: _F) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def triangulate_polygon(vertices: ArrayLike) -> _F:
    """Triangles (k - 2, 3, 2), counter-clockwise, covering a simple polygon (ear clipping).

    Parameters
    ----------
    vertices : (k, 2) the polygon's vertices in order (either orientation), k >= 3, no
        repeated closing vertex. Collinear vertices are allowed.

    Raises
    ------
    ValueError
        If the array is not (k, 2) finite with k >= 3, the polygon has zero area, or no ear
        can be found (a self-intersecting polygon).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"a polygon needs (k, 2) vertices with k >= 3, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("polygon vertices must be finite")
    area = _signed_area(v)
    scale = float(np.ptp(v, axis=0).max())
    if not abs(area) > 1e-14 * scale * scale:
        raise ValueError(f"polygon has zero area: {v.tolist()}")
    if area < 0:
        v = v[::-1]
    idx = list(range(v.shape[0]))
    tris: list[tuple[int, int, int]] = []
    eps = 1e-14 * scale * scale

    def cross(a: int, b: int, c: int) -> float:
        return float(
            (v[b, 0] - v[a, 0]) * (v[c, 1] - v[a, 1]) - (v[b, 1] - v[a, 1]) * (v[c, 0] - v[a, 0])
        )

    while len(idx) > 3:
        m = len(idx)
        for k in range(m):
            a, b, c = idx[k - 1], idx[k], idx[(k + 1) % m]
            turn = cross(a, b, c)
            if abs(turn) <= eps:
                idx.pop(k)  # collinear (or a zero-area spike): dropping it loses no area
                break
            if turn < 0:
                continue  # reflex
            inside = False
            for j in idx:
                if j in (a, b, c):
                    continue
                if cross(a, b, j) >= -eps and cross(b, c, j) >= -eps and cross(c, a, j) >= -eps:
                    inside = True
                    break
            if not inside:
                tris.append((a, b, c))
                idx.pop(k)
                break
        else:
            raise ValueError(f"polygon is not simple (no ear found): {v.tolist()}")
    tris.append((idx[0], idx[1], idx[2]))
    out = v[np.array(tris)]
    keep = (
        np.abs(
            (out[:, 1, 0] - out[:, 0, 0]) * (out[:, 2, 1] - out[:, 0, 1])
            - (out[:, 1, 1] - out[:, 0, 1]) * (out[:, 2, 0] - out[:, 0, 0])
        )
        > eps
    )
    return np.ascontiguousarray(out[keep])


def _fan_from_generator(cell: _F, p: _F) -> _F | None:
    """The triangles (p, v_k, v_k+1) of a convex cell that contains p (the engine's fan, so
    a Voronoi cell gets exactly the engine's quadrature), or None for any other cell."""
    v = cell if _signed_area(cell) > 0 else cell[::-1]
    w = np.roll(v, -1, axis=0)
    e = w - v
    scale = float(np.ptp(v, axis=0).max())
    tol = 1e-12 * scale * scale
    turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    side = e[:, 0] * (p[1] - v[:, 1]) - e[:, 1] * (p[0] - v[:, 0])
    if np.any(turn < -tol) or np.any(side < -tol):
        return None
    tris = np.stack([np.broadcast_to(p, v.shape), v, w], axis=1)
    keep = np.abs(side) > tol  # drop the flat triangles of a generator on an edge
    return np.ascontiguousarray(tris[keep])


def _check_partition(cells: list[_F], domain: ConvexPolygon) -> None:
    """Raise unless the non-empty cells are simple polygons inside Q that tile it."""
    import shapely

    q = shapely.Polygon(domain.vertices)
    tol = PARTITION_TOLERANCE * domain.diameter
    polys = []
    kept = []
    for i, c in enumerate(cells):
        if c.shape[0] == 0:
            continue
        poly = shapely.Polygon(c)
        if not poly.is_valid:
            raise ValueError(f"cells[{i}] is not a simple polygon: {c.tolist()}")
        if not q.buffer(tol).covers(poly):
            raise ValueError(f"cells[{i}] is not inside the domain: {c.tolist()}")
        polys.append(poly)
        kept.append(i)
    areas = np.array([p.area for p in polys])
    total = float(areas.sum())
    rel = PARTITION_TOLERANCE * 10.0
    if len(polys) > 1:
        # pairwise overlaps (the union of many adjacent polygons is not robust in GEOS:
        # it can drop a polygon that shares near-coincident edges with its neighbours)
        arr = np.array(polys, dtype=object)
        a, b = shapely.STRtree(arr).query(arr, predicate="intersects")
        pair = a < b
        overlap = shapely.area(shapely.intersection(arr[a[pair]], arr[b[pair]]))
        if overlap.size and float(overlap.sum()) > rel * domain.area:
            k = int(np.argmax(overlap))
            raise ValueError(
                f"cells overlap: cells {kept[a[pair][k]]} and {kept[b[pair][k]]} share an area "
                f"of {float(overlap[k])!r} (total overlap {float(overlap.sum())!r})"
            )
    if abs(total - domain.area) > rel * domain.area:
        raise ValueError(
            f"cells do not cover the domain: their areas sum to {total!r}, the domain's area "
            f"is {domain.area!r}"
        )


def cost_of_partition(
    points: ArrayLike,
    cells: Sequence[ArrayLike],
    domain: ConvexPolygon,
    density: Density | None = None,
    t: float = 0.0,
    *,
    performance: PerformanceLike = "d2",
    subdivisions: int | None = None,
    per_agent: bool = False,
    check: bool = True,
) -> float | _F:
    """H(P, W) = sum_i integral over W_i of f(||q - p_i||) phi(q, t) dq for any partition W.

    Parameters
    ----------
    points : (n, 2) the agents p_i (anywhere in the plane; their regions need not contain
        them).
    cells : n polygons W_i, each (k_i, 2) vertices in order (either orientation, convex or
        not, simple), or (0, 2) for an agent that serves nothing.
    domain : Q, the region the cells must tile (when ``check``).
    density : phi (None: uniform 1); t : its time.
    performance : "d2", ("power", alpha) or a Performance: f(d) = d^alpha.
    subdivisions : quadrature subdivision s (default ``density.subdivisions``).
    per_agent : return the n terms H_i instead of their sum.
    check : verify that W is a partition of Q: simple polygons inside Q, pairwise overlaps
        and the gap between their total area and area(Q) below 1e-8 area(Q) (inside Q
        without overlaps and of total area area(Q), they cover Q up to a null set).

    Returns
    -------
    float H(P, W), or (n,) per-agent terms if ``per_agent``. With W the Voronoi partition
    of P this is ``partition(P, Q, phi, t).cost`` (H_V of eq. (3)): to rounding with
    ``tol=math.inf`` and the same ``subdivisions`` (the same fixed rule), else to the
    accuracy of that rule.

    Raises
    ------
    ValueError
        For a bad shape, non-finite input, a number of cells different from n, a polygon
        that is not simple, or (with ``check``) cells that do not tile Q.

    Examples
    --------
    >>> from coverage_env import ConvexPolygon
    >>> sq = ConvexPolygon.unit_square()
    >>> left, right = [[0, 0], [0.5, 0], [0.5, 1], [0, 1]], [[0.5, 0], [1, 0], [1, 1], [0.5, 1]]
    >>> round(cost_of_partition([[0.25, 0.5], [0.75, 0.5]], [left, right], sq), 12)
    0.104166666667
    """
    if not isinstance(domain, ConvexPolygon):
        raise ValueError(f"domain must be a ConvexPolygon, got {domain!r}")
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
        raise ValueError(f"points must have shape (n, 2) with n >= 1, got {p.shape}")
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
    if bad.size:
        raise ValueError(f"points[{int(bad[0])}] is not finite: {p[bad[0]].tolist()}")
    n = p.shape[0]
    if len(cells) != n:
        raise ValueError(f"need one cell per point: {n} points, {len(cells)} cells")
    polys: list[_F] = []
    for i, c in enumerate(cells):
        a = np.asarray(c, dtype=np.float64)
        if a.size == 0:
            polys.append(np.zeros((0, 2)))
            continue
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 3:
            raise ValueError(f"cells[{i}] must be (k, 2) with k >= 3 or empty, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"cells[{i}] has non-finite vertices")
        if a.shape[0] > 3 and np.allclose(a[0], a[-1]):
            a = a[:-1]  # a closed ring
        polys.append(a)
    dens = as_density(density)
    perf = as_performance(performance)
    tt = float(t)
    if not math.isfinite(tt):
        raise ValueError(f"t must be finite, got {t!r}")
    s = dens.subdivisions if subdivisions is None else subdivisions
    if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
        raise ValueError(f"subdivisions must be a positive integer, got {subdivisions!r}")
    s = check_subdivisions(s)  # at most MAX_SUBDIVISIONS: long triangles get up to 4 s
    if check:
        _check_partition(polys, domain)

    owners, tris = [], []
    for i, c in enumerate(polys):
        if c.shape[0] == 0:
            continue
        tr = _fan_from_generator(c, p[i])
        if tr is None:
            try:
                tr = triangulate_polygon(c)
            except ValueError as e:
                raise ValueError(f"cells[{i}]: {e}") from None
        tris.append(tr)
        owners.append(np.full(tr.shape[0], i, dtype=np.int64))
    out = np.zeros(n)
    if not tris:
        return out if per_agent else 0.0
    T = np.concatenate(tris)  # (m, 3, 2)
    owner = np.concatenate(owners)
    xmin, ymin, xmax, ymax = domain.bounds
    l_ref = REFERENCE_EDGE_FRACTION * math.hypot(xmax - xmin, ymax - ymin)
    sides = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 1], T[:, 0] - T[:, 2]], axis=1)
    longest = np.linalg.norm(sides, axis=2).max(axis=1)
    sub = np.clip(np.ceil(s * longest / l_ref), s, 4 * s).astype(np.int64)
    area = 0.5 * np.abs(
        (T[:, 1, 0] - T[:, 0, 0]) * (T[:, 2, 1] - T[:, 0, 1])
        - (T[:, 1, 1] - T[:, 0, 1]) * (T[:, 2, 0] - T[:, 0, 0])
    )
    for level in np.unique(sub):
        sel = np.flatnonzero(sub == level)
        tab = fan_node_table(int(level))  # (K, 3): la, lb, weight
        a = T[sel, 1] - T[sel, 0]
        b = T[sel, 2] - T[sel, 0]
        q = (
            T[sel, 0][:, None, :]
            + tab[None, :, 0, None] * a[:, None, :]
            + tab[None, :, 1, None] * b[:, None, :]
        )  # (m, K, 2)
        phi = density_values(dens, q.reshape(-1, 2), tt).reshape(q.shape[:2])
        d = np.linalg.norm(q - p[owner[sel]][:, None, :], axis=2)
        f = d * d if perf.is_d2 else perf(d)
        contrib = area[sel] * ((f * phi) @ tab[:, 2])
        out += np.bincount(owner[sel], weights=contrib, minlength=n)
    return out if per_agent else float(out.sum())
