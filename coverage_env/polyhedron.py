"""A convex polyhedron Q in three dimensions: the 3-D counterpart of :class:`ConvexPolygon`.

A :class:`ConvexPolyhedron` is built from points (its corners are their convex hull, by
qhull) or from half-spaces ``A x <= b``. Its faces are stored as polygons (coplanar hull
triangles merged), counter-clockwise seen from outside, with outward unit normals.

As in :mod:`coverage_env.domain`, every derived quantity (volume, centroid, polar moment,
diameter) and every query (containment, projection, sampling) is computed relative to a
local origin near Q, and every tolerance is relative to Q's own size plus a few units in
the last place of its coordinates: results are the same after moving Q anywhere and
scaling it, to the precision its coordinates allow.

Example
-------
>>> from coverage_env import ConvexPolyhedron
>>> Q = ConvexPolyhedron.box((0, 0, 0), (1, 2, 3))
>>> float(Q.volume), Q.centroid.tolist()
(6.0, [0.5, 1.0, 1.5])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env._convex import ConvexBody, as_points, check_vertices
from coverage_env._convex import count as _count
from coverage_env._convex import real as _real

__all__ = ["ConvexPolyhedron"]

_FloatArray = NDArray[np.float64]
_IntArray = NDArray[np.int64]

_EPS = float(np.finfo(np.float64).eps)
_ULP_FACTOR = 16.0  # lengths below this many eps times the coordinates' magnitude: rounding
_REL_TOL = 1e-12  # relative (times Q's extent): vertices closer are one, planes closer merge
_MIN_EXTENT = 1e-60
_MAX_EXTENT = 1e60
_NEAR_ORIGIN = 4.0  # Q within this many extents of the origin is computed about the origin
_PROJECT_BLOCK = 1 << 18  # (point, feature) pairs per block of project()
_SOLIDS = ("tetrahedron", "cube", "octahedron", "dodecahedron", "icosahedron")


def _vector3(value: object, name: str) -> _FloatArray:
    c = np.asarray(value)
    if c.shape != (3,) or c.dtype.kind not in "fiu" or not np.isfinite(c.astype(float)).all():
        raise ValueError(f"{name} must be three finite numbers, got {value!r}")
    return c.astype(np.float64)


def _fan_moments(r: _FloatArray, faces: list[_IntArray]) -> tuple[float, _FloatArray, float]:
    """Volume, first moment and int ||q||^2 of the polyhedron with local vertices r and
    outward CCW faces, by the tetrahedral fan from the local origin."""
    vol = 0.0
    first = np.zeros(3)
    second = 0.0
    for f in faces:
        a = r[f[0]]
        b, c = r[f[1:-1]], r[f[2:]]
        det = np.einsum("j,ij->i", a, np.cross(b, c)) / 6.0
        s = a + b + c
        vol += float(det.sum())
        first += (det[:, None] * s).sum(axis=0) / 4.0
        sq = (a @ a) + np.einsum("ij,ij->i", b, b) + np.einsum("ij,ij->i", c, c)
        second += float(np.sum(det * (sq + np.einsum("ij,ij->i", s, s)))) / 20.0
    return vol, first, second


class ConvexPolyhedron(ConvexBody):
    """A convex polyhedron Q in R^3.

    Parameters
    ----------
    vertices : array_like, shape (k, 3)
        Points whose convex hull is Q (k >= 4). Points inside the hull, or on its faces and
        edges without being corners, are dropped.

    Attributes
    ----------
    vertices : (k, 3) read-only array, the corners.
    faces : tuple of (d_f,) int64 arrays, the corners of each face counter-clockwise seen
        from outside (indices into ``vertices``).
    face_normals : (F, 3) outward unit normals; face_offsets : (F,) so that
        Q = {q : face_normals @ q <= face_offsets}; far from the origin use
        :attr:`local_origin` and :attr:`local_face_offsets`.
    edges : (E, 2) int64 corner pairs, each edge once.
    volume, centroid (3,), polar_moment (int ||q - centroid||^2 over Q), diameter,
    bounds (xmin, ymin, zmin, xmax, ymax, zmax).

    Raises
    ------
    ValueError
        If the vertices are not a (k, 3) array of finite real numbers, fewer than 4 are
        distinct, they span no volume (coplanar up to the resolution of the coordinates),
        or Q's size is outside 1e-60 .. 1e60.
    """

    DIM = 3
    __slots__ = (
        "vertices",
        "faces",
        "face_normals",
        "face_offsets",
        "edges",
        "volume",
        "centroid",
        "polar_moment",
        "diameter",
        "bounds",
        "_origin",
        "_local_vertices",
        "_local_offsets",
        "_slack",
    )

    def __init__(self, vertices: ArrayLike) -> None:
        v = check_vertices(vertices, 3, 4, "polyhedron")
        lo, hi = v.min(axis=0), v.max(axis=0)
        origin = 0.5 * lo + 0.5 * hi
        r = v - origin
        extent = float(np.max(np.abs(r)))
        magnitude = float(np.max(np.abs(v)))
        if magnitude <= _NEAR_ORIGIN * extent:
            origin = np.zeros(3)
            r = v.copy()
        ulp = _ULP_FACTOR * _EPS * magnitude
        if not extent > ulp:
            raise ValueError(
                "a polyhedron needs at least 4 distinct vertices (all vertices coincide up "
                f"to rounding: {v[0].tolist()})"
            )
        if not _MIN_EXTENT <= extent <= _MAX_EXTENT:
            raise ValueError(
                f"the polyhedron is {2 * extent:g} wide, outside the supported sizes "
                f"{2 * _MIN_EXTENT:g} .. {2 * _MAX_EXTENT:g}: rescale the coordinates"
            )
        tol = max(_REL_TOL * extent, ulp)
        from scipy.spatial import ConvexHull, QhullError

        try:
            hull = ConvexHull(r / extent)
        except QhullError:
            raise ValueError(
                "the polyhedron has zero volume (all vertices coplanar or collinear up to "
                f"the resolution {tol:g} of their coordinates)"
            ) from None
        if hull.volume * extent**3 <= tol * (2 * extent) ** 2:
            raise ValueError(
                f"the polyhedron has zero volume ({hull.volume * extent**3:g} for an extent of "
                f"{2 * extent:g}: thinner than {tol:g}, the resolution of its coordinates)"
            )
        # merge coplanar hull triangles into polygonal faces
        eq = hull.equations  # (T, 4): n . x + e <= 0 inside, in units of the extent
        tri = hull.simplices
        label = -np.ones(eq.shape[0], dtype=np.int64)
        ptol = tol / extent
        planes: list[int] = []
        for t in range(eq.shape[0]):
            for f in planes:
                if eq[t, :3] @ eq[f, :3] > 1.0 - 1e-12 and abs(eq[t, 3] - eq[f, 3]) <= ptol:
                    label[t] = f
                    break
            else:
                label[t] = t
                planes.append(t)
        used = np.unique(tri)
        remap = -np.ones(r.shape[0], dtype=np.int64)
        faces: list[_IntArray] = []
        normals = []
        for f in planes:
            corner_ids = np.unique(tri[label == f])
            n = eq[f, :3] / np.linalg.norm(eq[f, :3])
            pts = r[corner_ids]
            c = pts.mean(axis=0)
            e1 = pts[np.argmax(np.linalg.norm(pts - c, axis=1))] - c
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(n, e1)
            ang = np.arctan2((pts - c) @ e2, (pts - c) @ e1)
            ring = corner_ids[np.argsort(ang, kind="stable")]
            # drop corners on a straight run of the face's boundary (not corners of Q)
            for _ in range(ring.size):
                a, b, cc = r[np.roll(ring, 1)], r[ring], r[np.roll(ring, -1)]
                turn = np.einsum("ij,j->i", np.cross(b - a, cc - b), n)
                la, lb = np.linalg.norm(b - a, axis=1), np.linalg.norm(cc - b, axis=1)
                flat = turn <= _REL_TOL * la * lb + 2.0 * ulp * (la + lb)
                if not flat.any() or ring.size <= 3:
                    break
                ring = ring[~(flat & (np.arange(ring.size) == int(np.flatnonzero(flat)[0])))]
            faces.append(ring)
            normals.append(n)
        keep = np.unique(np.concatenate(faces))
        del used
        remap[keep] = np.arange(keep.size)
        v, r = v[keep], r[keep]
        faces = [remap[f] for f in faces]
        self.vertices: _FloatArray = np.ascontiguousarray(v)
        self.vertices.setflags(write=False)
        self.faces: tuple[_IntArray, ...] = tuple(f.astype(np.int64) for f in faces)
        for ring in self.faces:
            ring.setflags(write=False)
        nrm = np.array(normals)
        self.face_normals: _FloatArray = nrm
        self.face_normals.setflags(write=False)
        local_off = np.array([nrm[i] @ r[f].mean(axis=0) for i, f in enumerate(faces)])
        self._local_offsets: _FloatArray = local_off
        self.face_offsets: _FloatArray = local_off + nrm @ origin
        self.face_offsets.setflags(write=False)
        pairs = np.concatenate([np.stack([f, np.roll(f, -1)], axis=1) for f in faces])
        self.edges: _IntArray = np.unique(np.sort(pairs, axis=1), axis=0)
        self.edges.setflags(write=False)
        # moments: fan from the vertex mean (inside Q), then about the centroid
        m = r.mean(axis=0)
        vol, first, _ = _fan_moments(r - m, faces)
        c_local = m + first / vol
        _, _, second = _fan_moments(r - c_local, faces)
        self.volume = float(vol)
        self.centroid: _FloatArray = origin + c_local
        self.polar_moment = float(second)
        self.diameter = self._pairwise_max(r)
        self.bounds = tuple(float(x) for x in (*v.min(axis=0), *v.max(axis=0)))
        self._origin: _FloatArray = origin
        self._local_vertices: _FloatArray = r
        self._slack = ulp

    @staticmethod
    def _pairwise_max(r: _FloatArray) -> float:
        best = 0.0
        block = max(1, (1 << 20) // max(1, r.shape[0]))
        for s in range(0, r.shape[0], block):
            d = r[s : s + block, None, :] - r[None, :, :]
            best = max(best, float(np.max(np.einsum("ijk,ijk->ij", d, d))))
        return float(np.sqrt(best))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def box(cls, lo: ArrayLike, hi: ArrayLike) -> ConvexPolyhedron:
        """The axis-aligned box [lo_x, hi_x] x [lo_y, hi_y] x [lo_z, hi_z]."""
        a, b = _vector3(lo, "lo"), _vector3(hi, "hi")
        if not np.all(b > a):
            raise ValueError(f"box needs hi > lo in every coordinate, got lo={lo!r}, hi={hi!r}")
        corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
        return cls(np.where(corners > 0, b, a))

    @classmethod
    def unit_cube(cls) -> ConvexPolyhedron:
        """The unit cube [0, 1]^3."""
        return cls.box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))

    @classmethod
    def regular(
        cls, kind: str, radius: float = 1.0, center: ArrayLike = (0.0, 0.0, 0.0)
    ) -> ConvexPolyhedron:
        """A Platonic solid inscribed in the sphere of ``radius`` about ``center``: ``kind``
        one of "tetrahedron", "cube", "octahedron", "dodecahedron", "icosahedron"."""
        if kind not in _SOLIDS:
            raise ValueError(f"kind must be one of {_SOLIDS}, got {kind!r}")
        rad = _real(radius, "radius")
        if not rad > 0:
            raise ValueError(f"radius must be positive, got {radius!r}")
        c = _vector3(center, "center")
        g = (1.0 + 5.0**0.5) / 2.0
        if kind == "tetrahedron":
            u = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
        elif kind == "cube":
            u = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        elif kind == "octahedron":
            u = np.vstack([np.eye(3), -np.eye(3)])
        elif kind == "icosahedron":
            u = np.array(
                [p for a in (-1, 1) for b in (-g, g) for p in ([0, a, b], [a, b, 0], [b, 0, a])],
                float,
            )
        else:
            cube = [[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]
            rest = [
                p
                for a in (-1 / g, 1 / g)
                for b in (-g, g)
                for p in ([0, a, b], [a, b, 0], [b, 0, a])
            ]
            u = np.array(cube + rest, float)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return cls(c + rad * u)

    @classmethod
    def tetrahedron(cls, radius: float = 1.0, center: ArrayLike = (0.0, 0.0, 0.0)):
        """The regular tetrahedron inscribed in the sphere of ``radius`` about ``center``."""
        return cls.regular("tetrahedron", radius, center)

    @classmethod
    def octahedron(cls, radius: float = 1.0, center: ArrayLike = (0.0, 0.0, 0.0)):
        """The regular octahedron inscribed in the sphere of ``radius`` about ``center``."""
        return cls.regular("octahedron", radius, center)

    @classmethod
    def from_halfspaces(cls, A: ArrayLike, b: ArrayLike) -> ConvexPolyhedron:
        """Q = {x : A x <= b} for A (m, 3) and b (m,).

        Raises
        ------
        ValueError
            If A or b has the wrong shape or a non-finite entry, a row of A is zero, or the
            set is empty, flat (no interior) or unbounded.
        """
        a = np.asarray(A, dtype=np.float64)
        c = np.asarray(b, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 4:
            raise ValueError(f"A must have shape (m, 3) with m >= 4, got {np.shape(A)}")
        if c.shape != (a.shape[0],):
            raise ValueError(f"b must have shape ({a.shape[0]},), got {np.shape(b)}")
        bad = np.flatnonzero(~(np.isfinite(a).all(axis=1) & np.isfinite(c)))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"half-space {i} is not finite: A[{i}] = {a[i].tolist()}, b = {c[i]}")
        norm = np.linalg.norm(a, axis=1)
        zero = np.flatnonzero(norm == 0)
        if zero.size:
            raise ValueError(f"A[{int(zero[0])}] is zero (no half-space)")
        a, c = a / norm[:, None], c / norm
        from scipy.optimize import linprog
        from scipy.spatial import HalfspaceIntersection, QhullError

        box = []
        for k in range(3):
            for sgn in (1.0, -1.0):
                obj = np.zeros(3)
                obj[k] = -sgn
                res = linprog(obj, A_ub=a, b_ub=c, bounds=[(None, None)] * 3, method="highs")
                if res.status == 2:
                    raise ValueError("the half-spaces A x <= b have no common point")
                if res.status == 3:
                    raise ValueError("the half-spaces A x <= b do not bound a polyhedron")
                box.append(res.x[k])
        lo, hi = np.array(box[1::2]), np.array(box[0::2])
        centre = 0.5 * (lo + hi)
        size = float(np.max(hi - lo))
        # Chebyshev centre, relative to the box centre: the interior point qhull needs
        obj = np.zeros(4)
        obj[3] = -1.0
        aa = np.hstack([a, np.ones((a.shape[0], 1))])
        res = linprog(obj, A_ub=aa, b_ub=c - a @ centre, bounds=[(None, None)] * 3 + [(0, size)])
        if res.status != 0 or res.x[3] <= _REL_TOL * size + _ULP_FACTOR * _EPS * np.abs(centre).max(
            initial=0.0
        ):
            raise ValueError("the half-spaces A x <= b enclose no volume (a flat or empty set)")
        inner = res.x[:3]
        try:
            hs = HalfspaceIntersection(np.hstack([a, -(c - a @ centre)[:, None]]), inner)
        except QhullError as err:  # pragma: no cover - guarded by the programs above
            raise ValueError(f"qhull could not intersect the half-spaces: {err}") from None
        return cls(hs.intersections + centre)

    # ------------------------------------------------------------------ queries
    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def local_origin(self) -> _FloatArray:
        """(3,) the point near Q about which its quantities are computed."""
        out = self._origin.copy()
        out.setflags(write=False)
        return out

    @property
    def local_face_offsets(self) -> _FloatArray:
        """(F,) offsets about :attr:`local_origin`: Q = {q : n_f . (q - local_origin) <=
        offset_f}."""
        out = self._local_offsets.copy()
        out.setflags(write=False)
        return out

    @property
    def local_vertices(self) -> _FloatArray:
        """(k, 3) the corners minus :attr:`local_origin`."""
        out = self._local_vertices.copy()
        out.setflags(write=False)
        return out

    def _signed(self, q: _FloatArray) -> _FloatArray:
        return (q - self._origin) @ self.face_normals.T - self._local_offsets

    def contains(self, points: ArrayLike, tol: float = 1e-12) -> NDArray[np.bool_]:
        """Boolean mask (m,) of points inside Q or on its boundary (within ``tol`` times
        the diameter plus the rounding slack of Q's coordinates). Non-finite points are
        outside."""
        q = as_points(points, dim=3)
        with np.errstate(invalid="ignore", over="ignore"):
            s = self._signed(q)
            return np.all(s <= tol * self.diameter + self._slack, axis=1)

    def signed_distance(self, points: ArrayLike) -> _FloatArray:
        """Largest signed distance to the face planes (m,): <= 0 inside; exact inside, a
        lower bound of the Euclidean distance outside."""
        return np.max(self._signed(as_points(points, dim=3)), axis=1)

    def project(self, points: ArrayLike) -> _FloatArray:
        """Nearest point of Q for each point (m, 3); points inside are returned unchanged.

        Exact to rounding: the nearest point of a point outside lies on a face (its foot
        inside that face), an edge or a corner; every such candidate is computed and the
        nearest kept, in units of each point's own distance (nothing overflows), in
        bounded memory.

        Raises
        ------
        ValueError
            If a point is not finite (the message names its index).
        """
        q = as_points(points, dim=3).copy()
        bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"points[{i}] is not finite: {q[i].tolist()}")
        inside = self.contains(q, tol=0.0)
        if inside.all():
            return q
        idx = np.flatnonzero(~inside)
        r = self._local_vertices
        nrm = self.face_normals
        # in-plane edge normals of each face, padded: the foot is inside face f when it is
        # behind all of them
        dmax = max(f.size for f in self.faces)
        F = len(self.faces)
        en = np.zeros((F, dmax, 3))
        eo = np.full((F, dmax), np.inf)
        for k, f in enumerate(self.faces):
            a, b = r[f], r[np.roll(f, -1)]
            u = np.cross(b - a, nrm[k])
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            en[k, : f.size] = u
            eo[k, : f.size] = np.einsum("ij,ij->i", u, a)
        E = self.edges
        ea, eb = r[E[:, 0]], r[E[:, 1]]
        ed = eb - ea
        ed2 = np.einsum("ij,ij->i", ed, ed)
        # each edge's in-plane outward normals in its two faces
        em = np.zeros((E.shape[0], 2, 3))
        seen = np.zeros(E.shape[0], dtype=np.int64)
        key = {(int(a), int(b)): k for k, (a, b) in enumerate(E)}
        for k, f in enumerate(self.faces):
            for e, (a, b) in enumerate(zip(f, np.roll(f, -1))):
                j = key[(int(min(a, b)), int(max(a, b)))]
                em[j, min(seen[j], 1)] = en[k, e]
                seen[j] += 1
        nv = r.shape[0]
        inc_a = np.zeros((E.shape[0], nv))
        inc_a[np.arange(E.shape[0]), E[:, 0]] = 1.0
        inc_b = np.zeros((E.shape[0], nv))
        inc_b[np.arange(E.shape[0]), E[:, 1]] = 1.0
        block = max(1, _PROJECT_BLOCK // (F * dmax + 3 * E.shape[0] + nv))
        for s0 in range(0, idx.size, block):
            rows = idx[s0 : s0 + block]
            x = q[rows] - self._origin
            unit = np.maximum(np.max(np.abs(x), axis=1), self.diameter)[:, None]
            xs = x / unit
            m = np.arange(rows.size)
            # the nearest feature of a convex polyhedron, decided by signs (exact for far
            # points, whose distances to all features agree to every digit): face f when
            # the foot lies inside it and the point beyond its plane; edge e when the foot
            # on its line lies inside it and the point beyond both its faces' edge planes;
            # a corner when the point lies behind the normal plane of each of its edges
            h = xs @ nrm.T - self._local_offsets[None, :] / unit  # (m, F) signed, scaled
            foot = xs[:, None, :] - h[:, :, None] * nrm[None]  # (m, F, 3)
            inner = np.einsum("mfj,fdj->mfd", foot, en) - eo[None] / unit[:, :, None]
            on_face = (h > 0) & np.all(inner <= 0.0, axis=2)
            ap = xs[:, None, :] - ea[None] / unit[:, :, None]  # (m, E, 3)
            with np.errstate(over="ignore"):
                t = np.einsum("mej,ej->me", ap, ed) * (unit / ed2[None])
            side = np.einsum("mej,ekj->mek", ap, em)
            on_edge = (t > 0.0) & (t < 1.0) & np.all(side > 0.0, axis=2)
            past = (t > 0.0).astype(float) @ inc_a + (t < 1.0).astype(float) @ inc_b
            on_vertex = past == 0.0  # (m, V)
            dface = np.where(on_face, h * h, np.inf)
            tc = np.clip(t, 0.0, 1.0)
            gap = ap - tc[:, :, None] * (ed[None] / unit[:, :, None])
            dedge = np.einsum("mej,mej->me", gap, gap)
            flagged = on_edge.any(axis=1) | on_vertex.any(axis=1) | on_face.any(axis=1)
            dedge = np.where(flagged[:, None] & ~on_edge, np.inf, dedge)
            gv = xs[:, None, :] - r[None] / unit[:, :, None]
            dvert = np.where(on_vertex, np.einsum("mvj,mvj->mv", gv, gv), np.inf)
            dvert = np.where(flagged[:, None], dvert, np.inf)
            bf, be, bv = (
                np.argmin(dface, axis=1),
                np.argmin(dedge, axis=1),
                np.argmin(dvert, axis=1),
            )
            df, de, dv = dface[m, bf], dedge[m, be], dvert[m, bv]
            out_e = self.vertices[E[be, 0]] + tc[m, be][:, None] * ed[be]
            out_f = q[rows] - (h[m, bf] * unit[:, 0])[:, None] * nrm[bf]
            out_v = self.vertices[bv]
            best = np.where(df <= np.minimum(de, dv), 0, np.where(de <= dv, 1, 2))
            q[rows] = np.where(
                (best == 0)[:, None], out_f, np.where((best == 1)[:, None], out_e, out_v)
            )
        return q

    def sample_uniform(self, rng: np.random.Generator | int, n: int | np.random.Generator):
        """n points (n, 3) uniformly distributed in Q, drawn from ``rng`` only.

        Called as ``sample_uniform(rng, n)`` like :meth:`ConvexPolygon.sample_uniform`;
        ``sample_uniform(n, rng)`` is accepted too (the generator tells them apart).

        Raises
        ------
        ValueError
            If neither argument is a ``numpy.random.Generator`` or ``n`` is not a
            non-negative integer.
        """
        if isinstance(n, np.random.Generator) and not isinstance(rng, np.random.Generator):
            rng, n = n, rng
        if not isinstance(rng, np.random.Generator):
            raise ValueError(
                "sample_uniform(rng, n) needs a numpy.random.Generator, got "
                f"{rng!r} (use np.random.default_rng(seed))"
            )
        m = _count(n, "n")
        r = self._local_vertices
        c = r.mean(axis=0)
        tets = []
        for f in self.faces:
            for k in range(1, f.size - 1):
                tets.append((f[0], f[k], f[k + 1]))
        tt = np.array(tets)
        a, b, d = r[tt[:, 0]] - c, r[tt[:, 1]] - c, r[tt[:, 2]] - c
        vol = np.abs(np.einsum("ij,ij->i", a, np.cross(b, d)))
        pick = rng.choice(vol.size, size=m, p=vol / vol.sum())
        w = rng.exponential(size=(m, 4))
        w /= w.sum(axis=1, keepdims=True)
        local = c + w[:, 1:2] * a[pick] + w[:, 2:3] * b[pick] + w[:, 3:4] * d[pick]
        return self._origin + local
