"""The environment Q: a convex polygon.

Everything in the suite happens inside a :class:`ConvexPolygon`. Vertices are
validated on construction (finite, at least three, positive area, convex,
simple) and stored counter-clockwise without repeated or collinear vertices.

Q works anywhere in the plane and at any scale (a field in UTM or lon/lat
coordinates, a micrometre chip): every derived quantity (area, centroid, polar
moment, diameter) and every query (containment, projection, sampling) is
computed relative to a local origin near Q, and every tolerance is relative to
Q's own size, plus a few units in the last place of its coordinates (the
precision that coordinates of that magnitude carry). Results are the same after
moving Q anywhere and scaling it, to the precision its coordinates allow.

Example
-------
>>> from coverage_env import ConvexPolygon
>>> Q = ConvexPolygon.box(0, 0, 1, 1)
>>> float(Q.area)
1.0
>>> R = ConvexPolygon.box(500000.0, 4100000.0, 500020.0, 4100010.0)  # 20 m x 10 m in UTM
>>> R.centroid.tolist(), float(R.area)
([500010.0, 4100005.0], 200.0)
"""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env._convex import ConvexBody, as_points, check_vertices
from coverage_env._convex import count as _count
from coverage_env._convex import real as _real

__all__ = ["ConvexPolygon"]

_FloatArray = NDArray[np.float64]

_EPS = float(np.finfo(np.float64).eps)
# Coordinates of magnitude M carry about eps * M of rounding: lengths below ULP_FACTOR * eps * M
# are not resolvable there (duplicate vertices, zero width, the boundary slack of queries).
_ULP_FACTOR = 16.0
# Relative tolerances (times Q's extent): vertices closer than this are one vertex, polygons
# thinner than this have zero area, turns flatter than this are collinear.
_REL_TOL = 1e-12
# Supported half-sizes of Q: squares and fourth powers (area, polar moment, costs) stay
# finite, normal floats.
_MIN_EXTENT = 1e-60
_MAX_EXTENT = 1e60
# Q within this many extents of (0, 0) is computed about (0, 0) itself.
_NEAR_ORIGIN = 4.0
# project() works on blocks of at most this many (point, edge) pairs (bounded memory).
_PROJECT_BLOCK = 1 << 18

# Vertices of the convex polygon used for the paper's Figure 1 (and Figure 4).
# The paper does not list its vertices; this is an irregular convex heptagon of
# about the same proportions, spanning roughly [-1, 1.2] x [-0.9, 1.1].
_PAPER_FIG1_VERTICES = (
    (-0.90, -0.90),
    (0.75, -0.85),
    (1.20, -0.20),
    (1.05, 0.75),
    (0.30, 1.10),
    (-0.55, 0.95),
    (-1.00, 0.15),
)


def _alternate(flag: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Every other entry of each cyclic run of True in ``flag`` (the first of each run, the
    third, ...), so that no two neighbours are chosen; about half of each run."""
    k = flag.size
    idx = np.arange(k)
    if flag.all():
        return (idx % 2 == 0) & (idx < k - (k % 2))
    shift = int(np.flatnonzero(~flag)[0])  # rotate so that no run wraps around the end
    f = np.roll(flag, -shift)
    start = f & ~np.roll(f, 1)
    pos = idx - np.maximum.accumulate(np.where(start, idx, -1))
    return np.roll(f & (pos % 2 == 0), shift)


def _calipers_diameter(r: _FloatArray) -> float:
    """Diameter of the strictly convex CCW polygon r (k, 2) by rotating calipers, O(k).

    The farthest vertex from the line of edge e runs monotonically around the polygon;
    the vertices from the farthest of edge e - 1 to the farthest of edge e are antipodal
    to vertex e. Each range is widened by one vertex on either side, so that rounding in
    the area comparisons cannot miss the true pair (the pair count stays O(k)).
    """
    k = r.shape[0]
    if k <= 8:
        d = r[:, None, :] - r[None, :, :]
        return float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", d, d))))
    e = np.roll(r, -1, axis=0) - r  # edge e runs from vertex e to e + 1
    # twice the area of (r_e, r_e+1, r_j), a unimodal function of j for fixed e: the
    # farthest vertex from edge e is the first j where the next vertex is no farther
    far = np.empty(k, dtype=np.int64)
    j = 1
    x, y = r[:, 0].tolist(), r[:, 1].tolist()
    ex, ey = e[:, 0].tolist(), e[:, 1].tolist()
    for i in range(k):
        xi, yi, exi, eyi = x[i], y[i], ex[i], ey[i]
        steps = 0
        while steps < k:
            jn = j + 1 if j + 1 < k else 0
            a = exi * (y[j] - yi) - eyi * (x[j] - xi)
            b = exi * (y[jn] - yi) - eyi * (x[jn] - xi)
            if b > a:
                j = jn
                steps += 1
            else:
                break
        far[i] = j
    prev = np.roll(far, 1)  # the farthest vertex of edge i - 1
    span = (far - prev) % k + 3  # prev - 1 .. far + 1
    span = np.minimum(span, k)
    starts = (prev - 1) % k
    owner = np.repeat(np.arange(k), span)
    off = np.arange(owner.size) - np.repeat(np.cumsum(span) - span, span)
    other = (np.repeat(starts, span) + off) % k
    d = r[owner] - r[other]
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))))


class ConvexPolygon(ConvexBody):
    """A convex polygon Q in the plane.

    Parameters
    ----------
    vertices : array_like, shape (k, 2)
        The corners in either orientation. Repeated and collinear vertices are
        dropped; the result is stored counter-clockwise.

    Attributes
    ----------
    vertices : (k, 2) read-only array, counter-clockwise.
    edge_normals : (k, 2) outward unit normals; edge e runs from vertex e to e + 1.
    edge_offsets : (k,) n_e . v_e, so that Q = {q : n_e . q <= edge_offsets[e]}; far from
        (0, 0) use :attr:`local_origin` and :attr:`local_edge_offsets` instead.
    area, centroid (2,), polar_moment (about the centroid), diameter, bounds
    (xmin, ymin, xmax, ymax).

    Tolerances are relative to the extent of Q (never absolute), plus a few units in
    the last place of its coordinates; see the module docstring.

    Raises
    ------
    ValueError
        If the vertices are not a (k, 2) array of real numbers, there are fewer than
        three distinct vertices, any coordinate is not finite, the area is not
        positive (or below the resolution of the coordinates), or the polygon is not
        convex (which includes self-intersecting vertex orders).
    """

    __slots__ = (
        "vertices",
        "edge_normals",
        "edge_offsets",
        "area",
        "centroid",
        "diameter",
        "bounds",
        "polar_moment",
        "_origin",
        "_local_vertices",
        "_local_offsets",
        "_slack",
    )

    def __init__(self, vertices: ArrayLike) -> None:
        v = check_vertices(vertices, 2, 3, "polygon")
        # Local origin, all arithmetic below is relative to it: the centre of the bounding
        # box, or (0, 0) itself when Q lies within a few of its sizes of it (nothing cancels
        # then, and the numbers are those of earlier releases, bit for bit).
        lo, hi = v.min(axis=0), v.max(axis=0)
        origin = 0.5 * lo + 0.5 * hi
        r = v - origin
        extent = float(np.max(np.abs(r)))  # half the larger side of the bounding box
        magnitude = float(np.max(np.abs(v)))
        if magnitude <= _NEAR_ORIGIN * extent:
            origin = np.zeros(2)
            r = v.copy()
        ulp = _ULP_FACTOR * _EPS * magnitude  # unresolvable length at these coordinates
        if not extent > ulp:
            raise ValueError(
                "a polygon needs at least 3 distinct vertices (all vertices coincide "
                f"up to rounding: {v[0].tolist()})"
            )
        if not _MIN_EXTENT <= extent <= _MAX_EXTENT:
            raise ValueError(
                f"the polygon is {2 * extent:g} wide, outside the supported sizes "
                f"{2 * _MIN_EXTENT:g} .. {2 * _MAX_EXTENT:g} (its moments, ~ size^4, must be "
                "finite floats): rescale the coordinates"
            )
        tol = max(_REL_TOL * extent, ulp)
        # drop consecutive duplicates (including last == first)
        keep = np.linalg.norm(r - np.roll(r, 1, axis=0), axis=1) > tol
        v, r = v[keep], r[keep]
        if v.shape[0] < 3:
            raise ValueError("a polygon needs at least 3 distinct vertices")
        _, first, inverse = np.unique(v, axis=0, return_index=True, return_inverse=True)
        if first.size < v.shape[0]:
            j = int(np.flatnonzero(first[inverse.ravel()] != np.arange(v.shape[0]))[0])
            i = int(first[inverse.ravel()[j]])
            raise ValueError(
                f"vertex {j} {v[j].tolist()} repeats vertex {i} (not its neighbour): a simple "
                "polygon visits each corner once"
            )
        x, y = r[:, 0], r[:, 1]
        signed = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if abs(signed) <= tol * extent:
            raise ValueError(
                f"the polygon has zero area (signed area {signed:g} for an extent of "
                f"{2 * extent:g}: thinner than {tol:g}, the resolution of its coordinates; "
                "collinear vertices, or a self-intersecting order whose parts cancel)"
            )
        if signed < 0:
            v, r = v[::-1].copy(), r[::-1].copy()
        # drop collinear vertices (turns flatter than the relative tolerance, or than the
        # rounding of the coordinates), then check strict convexity
        for _ in range(v.shape[0]):
            e_in = r - np.roll(r, 1, axis=0)
            e_out = np.roll(r, -1, axis=0) - r
            cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
            l_in = np.linalg.norm(e_in, axis=1)
            l_out = np.linalg.norm(e_out, axis=1)
            coll = np.abs(cross) <= _REL_TOL * l_in * l_out + 2.0 * ulp * (l_in + l_out)
            if not coll.any():
                break
            drop = _alternate(coll)  # never two neighbours at once: a fine curve stays
            v, r = v[~drop], r[~drop]
            if v.shape[0] < 3:
                raise ValueError("the polygon has zero area (all vertices collinear)")
        if np.any(cross < 0):
            i = int(np.flatnonzero(cross < 0)[0])
            raise ValueError(
                f"the polygon is not convex: the turn at vertex {i} {v[i].tolist()} is reflex"
            )
        # convex turns everywhere but winding more than once means self-intersection
        ang = np.arctan2(e_out[:, 1], e_out[:, 0]) - np.arctan2(e_in[:, 1], e_in[:, 0])
        ang = (ang + np.pi) % (2 * np.pi) - np.pi
        if abs(float(np.sum(ang)) - 2 * np.pi) > 1e-6:
            raise ValueError("the polygon is self-intersecting (its boundary winds more than once)")

        self.vertices: _FloatArray = np.ascontiguousarray(v)  # (k, 2), CCW, as given
        self.vertices.setflags(write=False)
        edges = np.roll(v, -1, axis=0) - v  # (k, 2): differences of the given coordinates
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward for CCW
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        self.edge_normals: _FloatArray = normals  # (k, 2) outward unit normals
        self.edge_offsets: _FloatArray = np.einsum("ij,ij->i", normals, v)  # (k,)
        # moments about the local origin, then about the centroid (no cancellation)
        x, y = r[:, 0], r[:, 1]
        x1, y1 = np.roll(x, -1), np.roll(y, -1)
        cr = x * y1 - x1 * y
        self.area = float(0.5 * np.sum(cr))
        c_local = np.array(
            [np.sum((x + x1) * cr) / (6.0 * self.area), np.sum((y + y1) * cr) / (6.0 * self.area)]
        )
        self.centroid: _FloatArray = origin + c_local
        u = r - c_local
        ux, uy = u[:, 0], u[:, 1]
        ux1, uy1 = np.roll(ux, -1), np.roll(uy, -1)
        cu = ux * uy1 - ux1 * uy
        self.polar_moment = float(
            np.sum(cu * (ux * ux + ux * ux1 + ux1 * ux1 + uy * uy + uy * uy1 + uy1 * uy1)) / 12.0
        )
        self.diameter = _calipers_diameter(r)
        vx, vy = v[:, 0], v[:, 1]
        self.bounds = (float(vx.min()), float(vy.min()), float(vx.max()), float(vy.max()))
        self._origin: _FloatArray = origin
        self._local_vertices: _FloatArray = r
        self._local_offsets: _FloatArray = np.einsum("ij,ij->i", normals, r)
        self._slack = ulp

    # ------------------------------------------------------------------ constructors
    @classmethod
    def box(cls, xmin: float, ymin: float, xmax: float, ymax: float) -> ConvexPolygon:
        """Axis-aligned rectangle [xmin, xmax] x [ymin, ymax]."""
        x0, y0 = _real(xmin, "xmin"), _real(ymin, "ymin")
        x1, y1 = _real(xmax, "xmax"), _real(ymax, "ymax")
        if not (x1 > x0 and y1 > y0):
            raise ValueError(
                f"box needs xmax > xmin and ymax > ymin, got {(xmin, ymin, xmax, ymax)}"
            )
        return cls([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])

    @classmethod
    def unit_square(cls) -> ConvexPolygon:
        """The unit square [0, 1]^2."""
        return cls.box(0.0, 0.0, 1.0, 1.0)

    @classmethod
    def regular(
        cls,
        k: int,
        radius: float = 1.0,
        center: tuple[float, float] = (0.0, 0.0),
        phase: float = 0.0,
    ) -> ConvexPolygon:
        """Regular k-gon inscribed in the circle of ``radius`` around ``center``."""
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, numbers.Real) or k < 3:
            raise ValueError(f"a regular polygon needs an integer k >= 3, got {k!r}")
        if not (np.isfinite(float(k)) and int(k) == k):
            raise ValueError(f"a regular polygon needs an integer k >= 3, got {k!r}")
        rad = _real(radius, "radius")
        if not rad > 0:
            raise ValueError(f"radius must be positive, got {radius!r}")
        c = np.asarray(center)
        if c.shape != (2,) or c.dtype.kind not in "fiu" or not np.isfinite(c).all():
            raise ValueError(f"center must be two finite numbers, got {center!r}")
        ph = _real(phase, "phase")
        a = ph + 2 * np.pi * np.arange(int(k)) / int(k)
        cx, cy = float(c[0]), float(c[1])
        return cls(np.c_[cx + rad * np.cos(a), cy + rad * np.sin(a)])

    @classmethod
    def paper_fig1(cls) -> ConvexPolygon:
        """The irregular convex heptagon used for the paper's Figures 1 and 4.

        The paper does not give its vertices; this polygon has the same
        character (irregular, about 2.2 x 2.0) and is fixed so that results are
        comparable across versions.
        """
        return cls(_PAPER_FIG1_VERTICES)

    # ------------------------------------------------------------------ queries
    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def local_origin(self) -> _FloatArray:
        """(2,) the point near Q about which its quantities are computed: (0, 0) for Q
        within a few of its sizes of it, else the centre of its bounding box. Code that
        tests points against the edges far from (0, 0) should subtract it first (see
        :attr:`local_edge_offsets`)."""
        out = self._origin.copy()
        out.setflags(write=False)
        return out

    @property
    def local_edge_offsets(self) -> _FloatArray:
        """(k,) n_e . (v_e - local_origin): Q = {q : n_e . (q - local_origin) <= offset_e}
        with no cancellation far from (0, 0) (``edge_offsets`` is the same about (0, 0))."""
        out = self._local_offsets.copy()
        out.setflags(write=False)
        return out

    def _signed(self, q: _FloatArray) -> _FloatArray:
        """Signed distances (m, k) of points q (m, 2) to the edge lines, relative to the
        local origin (no cancellation far from (0, 0))."""
        return (q - self._origin) @ self.edge_normals.T - self._local_offsets

    def contains(self, points: ArrayLike, tol: float = 1e-12) -> NDArray[np.bool_]:
        """Boolean mask (m,) of points inside Q or on its boundary.

        A point counts as inside when it lies within ``tol * diameter`` of Q, plus the
        rounding slack of Q's coordinates (a few units in their last place). Points that
        are not finite are outside.
        """
        q = as_points(points, dim=2)
        with np.errstate(invalid="ignore", over="ignore"):
            s = self._signed(q)  # (m, k) signed distances
            return np.all(s <= tol * self.diameter + self._slack, axis=1)

    def signed_distance(self, points: ArrayLike) -> _FloatArray:
        """Largest signed distance to the edge lines (m,): <= 0 inside. Exact inside,
        a lower bound of the Euclidean distance outside."""
        q = as_points(points, dim=2)
        return np.max(self._signed(q), axis=1)

    def project(self, points: ArrayLike) -> _FloatArray:
        """Nearest point of Q for each point (m, 2); points inside are returned unchanged.

        Works for points at any distance (the distances are compared in units of each
        point's own distance, so nothing overflows) and in bounded memory.

        Raises
        ------
        ValueError
            If a point is not finite (the message names its index).
        """
        q = as_points(points, dim=2).copy()
        bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"points[{i}] is not finite: {q[i].tolist()}")
        inside = self.contains(q, tol=0.0)
        if inside.all():
            return q
        idx = np.flatnonzero(~inside)
        a = self._local_vertices  # (k, 2)
        ab = np.roll(a, -1, axis=0) - a  # (k, 2)
        ab2 = np.einsum("kj,kj->k", ab, ab)
        k = a.shape[0]
        block = max(1, _PROJECT_BLOCK // k)
        for s0 in range(0, idx.size, block):
            rows = idx[s0 : s0 + block]
            out = q[rows] - self._origin  # (m, 2) local
            # each point in units of its own distance (at least the extent of Q)
            unit = np.maximum(np.max(np.abs(out), axis=1), self.diameter)[:, None, None]
            ap = (out[:, None, :] - a[None, :, :]) / unit  # (m, k, 2)
            with np.errstate(over="ignore"):
                t = np.einsum("mkj,kj->mk", ap, ab) * (unit[:, :, 0] / ab2)  # unclipped
            # the nearest feature of a convex polygon, decided by signs (exact for far
            # points, whose distances to all features agree to every digit): edge e when
            # the foot of q lies inside it and q beyond its line; vertex e when q lies past
            # the end of edge e - 1 and before the start of edge e
            beyond = np.einsum("mkj,kj->mk", ap, self.edge_normals) > 0.0
            feature = ((t > 0.0) & (t < 1.0) & beyond) | (
                (np.roll(t, 1, axis=1) >= 1.0) & (t <= 0.0)
            )
            t = np.clip(t, 0.0, 1.0)
            gap = t[..., None] * (ab[None] / unit) - ap  # (projection - point) / unit
            d2 = np.einsum("mkj,mkj->mk", gap, gap)
            d2 = np.where(feature.any(axis=1, keepdims=True) & ~feature, np.inf, d2)
            best = np.argmin(d2, axis=1)
            tb = t[np.arange(rows.size), best][:, None]
            # the vertex as given plus a fraction of its edge: exact to rounding of Q
            q[rows] = self.vertices[best] + tb * ab[best]
        return q

    def sample_uniform(self, rng: np.random.Generator, n: int) -> _FloatArray:
        """n points (n, 2) uniformly distributed in Q, drawn from ``rng`` only.

        Raises
        ------
        ValueError
            If ``rng`` is not a ``numpy.random.Generator`` or ``n`` is not a
            non-negative integer (e.g. the two arguments swapped).
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(
                "sample_uniform(rng, n) needs a numpy.random.Generator as its first argument, "
                f"got {rng!r} (use np.random.default_rng(seed))"
            )
        n = _count(n, "n")
        v = self.vertices
        tri_a = np.repeat(v[:1], v.shape[0] - 2, axis=0)
        tri_b, tri_c = v[1:-1], v[2:]
        areas = 0.5 * np.abs(
            (tri_b[:, 0] - tri_a[:, 0]) * (tri_c[:, 1] - tri_a[:, 1])
            - (tri_b[:, 1] - tri_a[:, 1]) * (tri_c[:, 0] - tri_a[:, 0])
        )
        idx = rng.choice(areas.size, size=n, p=areas / areas.sum())
        r1, r2 = rng.random(n), rng.random(n)
        flip = r1 + r2 > 1
        r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
        return (
            tri_a[idx]
            + r1[:, None] * (tri_b[idx] - tri_a[idx])
            + r2[:, None] * (tri_c[idx] - tri_a[idx])
        )
