"""The environment Q: a convex polygon.

Everything in the suite happens inside a :class:`ConvexPolygon`. Vertices are
validated on construction (finite, at least three, positive area, convex,
simple) and stored counter-clockwise without repeated or collinear vertices.

Example
-------
>>> from coverage_env import ConvexPolygon
>>> Q = ConvexPolygon.box(0, 0, 1, 1)
>>> float(Q.area)
1.0
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ConvexPolygon"]

_FloatArray = NDArray[np.float64]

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


def _as_points(points: ArrayLike, name: str = "points") -> _FloatArray:
    q = np.asarray(points, dtype=np.float64)
    if q.ndim == 1 and q.shape[0] == 2:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"{name} must have shape (m, 2), got {np.shape(points)}")
    return q


class ConvexPolygon:
    """A convex polygon Q in the plane.

    Parameters
    ----------
    vertices : array_like, shape (k, 2)
        The corners in either orientation. Repeated and collinear vertices are
        dropped; the result is stored counter-clockwise.

    Raises
    ------
    ValueError
        If there are fewer than three distinct vertices, any coordinate is not
        finite, the area is not positive, or the polygon is not convex (which
        includes self-intersecting vertex orders).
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
    )

    def __init__(self, vertices: ArrayLike) -> None:
        v = np.asarray(vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2:
            raise ValueError(f"vertices must have shape (k, 2), got {v.shape}")
        if v.shape[0] < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {v.shape[0]}")
        bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
        if bad.size:
            raise ValueError(f"vertex {int(bad[0])} is not finite: {v[bad[0]].tolist()}")
        scale = float(np.max(np.abs(v))) or 1.0
        tol = 1e-12 * scale
        # drop consecutive duplicates (including last == first)
        keep = np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1) > tol
        v = v[keep]
        if v.shape[0] < 3:
            raise ValueError("a polygon needs at least 3 distinct vertices")
        x, y = v[:, 0], v[:, 1]
        signed = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if abs(signed) <= tol * scale:
            raise ValueError(f"the polygon has zero area (signed area {signed:g})")
        if signed < 0:
            v = v[::-1].copy()
        # drop collinear vertices, then check strict convexity
        for _ in range(v.shape[0]):
            e_in = v - np.roll(v, 1, axis=0)
            e_out = np.roll(v, -1, axis=0) - v
            cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
            lens = np.linalg.norm(e_in, axis=1) * np.linalg.norm(e_out, axis=1)
            coll = np.abs(cross) <= 1e-12 * lens
            if not coll.any():
                break
            v = v[~coll]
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

        self.vertices: _FloatArray = np.ascontiguousarray(v)  # (k, 2), CCW
        self.vertices.setflags(write=False)
        edges = np.roll(v, -1, axis=0) - v
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward for CCW
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        self.edge_normals: _FloatArray = normals  # (k, 2) outward unit normals
        self.edge_offsets: _FloatArray = np.einsum("ij,ij->i", normals, v)  # (k,)
        x, y = v[:, 0], v[:, 1]
        x1, y1 = np.roll(x, -1), np.roll(y, -1)
        cr = x * y1 - x1 * y
        self.area = float(0.5 * np.sum(cr))
        cx = float(np.sum((x + x1) * cr) / (6.0 * self.area))
        cy = float(np.sum((y + y1) * cr) / (6.0 * self.area))
        self.centroid: _FloatArray = np.array([cx, cy])
        # polar moment about the origin, then moved to the centroid
        jo = float(np.sum(cr * (x * x + x * x1 + x1 * x1 + y * y + y * y1 + y1 * y1)) / 12.0)
        self.polar_moment = jo - self.area * (cx * cx + cy * cy)
        d = v[:, None, :] - v[None, :, :]
        self.diameter = float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", d, d))))
        self.bounds = (float(x.min()), float(y.min()), float(x.max()), float(y.max()))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def box(cls, xmin: float, ymin: float, xmax: float, ymax: float) -> ConvexPolygon:
        """Axis-aligned rectangle [xmin, xmax] x [ymin, ymax]."""
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(
                f"box needs xmax > xmin and ymax > ymin, got {(xmin, ymin, xmax, ymax)}"
            )
        return cls([(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)])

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
        if int(k) != k or k < 3:
            raise ValueError(f"a regular polygon needs an integer k >= 3, got {k!r}")
        if not radius > 0:
            raise ValueError(f"radius must be positive, got {radius!r}")
        a = phase + 2 * np.pi * np.arange(int(k)) / int(k)
        return cls(np.c_[center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)])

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

    def contains(self, points: ArrayLike, tol: float = 1e-12) -> NDArray[np.bool_]:
        """Boolean mask (m,) of points inside Q or on its boundary (within ``tol``)."""
        q = _as_points(points)
        s = q @ self.edge_normals.T - self.edge_offsets  # (m, k) signed distances
        return np.all(s <= tol * max(1.0, self.diameter), axis=1)

    def signed_distance(self, points: ArrayLike) -> _FloatArray:
        """Largest signed distance to the edge lines (m,): <= 0 inside. Exact inside,
        a lower bound of the Euclidean distance outside."""
        q = _as_points(points)
        return np.max(q @ self.edge_normals.T - self.edge_offsets, axis=1)

    def project(self, points: ArrayLike) -> _FloatArray:
        """Nearest point of Q for each point (m, 2); points inside are returned unchanged."""
        q = _as_points(points).copy()
        inside = self.contains(q, tol=0.0)
        if inside.all():
            return q
        out = q[~inside]
        a = self.vertices
        b = np.roll(a, -1, axis=0)
        ab = b - a  # (k, 2)
        ap = out[:, None, :] - a[None, :, :]  # (m, k, 2)
        t = np.clip(np.einsum("mkj,kj->mk", ap, ab) / np.einsum("kj,kj->k", ab, ab), 0.0, 1.0)
        proj = a[None] + t[..., None] * ab[None]  # (m, k, 2)
        d2 = np.einsum("mkj,mkj->mk", proj - out[:, None], proj - out[:, None])
        best = np.argmin(d2, axis=1)
        q[~inside] = proj[np.arange(out.shape[0]), best]
        return q

    def sample_uniform(self, rng: np.random.Generator, n: int) -> _FloatArray:
        """n points (n, 2) uniformly distributed in Q, drawn from ``rng`` only."""
        if int(n) != n or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        n = int(n)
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

    def validate_points(
        self, points: ArrayLike, name: str = "points", tol: float = 1e-9
    ) -> _FloatArray:
        """Return points as a float (n, 2) array; raise ``ValueError`` naming the first index
        that is not finite or lies outside Q (by more than ``tol`` times the diameter)."""
        p = _as_points(points, name)
        bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{name}[{i}] is not finite: {p[i].tolist()}")
        s = self.signed_distance(p)
        out = np.flatnonzero(s > tol * self.diameter)
        if out.size:
            i = int(out[0])
            raise ValueError(
                f"{name}[{i}] = {p[i].tolist()} lies outside the domain (by {s[i]:.3g})"
            )
        return p

    def __repr__(self) -> str:
        return f"ConvexPolygon({self.vertices.tolist()!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ConvexPolygon) and np.array_equal(self.vertices, other.vertices)

    def __hash__(self) -> int:
        return hash(self.vertices.tobytes())

    def __reduce__(self):  # picklable despite __slots__ / read-only arrays
        return (ConvexPolygon, (np.array(self.vertices),))
