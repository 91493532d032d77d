"""Bounded Voronoi partitions of a convex polyhedron and their integrals (the 3-D engine).

:func:`coverage_env.geometry.partition` calls :func:`partition3d` for (n, 3) points and a
:class:`~coverage_env.polyhedron.ConvexPolyhedron`; the result is a :class:`Partition3D`,
a :class:`~coverage_env.geometry.types.Partition` with 3-D arrays where the 2-D one has two
columns (points, vertices, centroid, gradient, centroid_rate, mec_center: the minimum
enclosing *ball*) and the faces of each cell.

How it is computed:

1. Cells (:mod:`._k_cells3d`, compiled). Cell i starts as Q and is clipped by the bisector
   planes of its candidate neighbours, taken from a bucket grid in cubic shells around
   p_i, each shell nearest first, until every unvisited generator is provably farther than
   twice the cell radius max ||v - p_i|| (it cannot cut the cell). Everything is relative
   to p_i (exact at any offset). Faces are polygons, counter-clockwise seen from outside,
   labelled by their plane: j >= 0 for the bisector of p_j, -1 - f for face f of Q.
2. Integrals. A uniform density (f = d^2) has closed-form moments: the tetrahedral fan
   from p_i, each tetrahedron (p_i, a, b, c) contributing vol, vol (a + b + c) / 4 and
   vol (|a|^2 + |b|^2 + |c|^2 + |a + b + c|^2) / 20 about p_i (``integration_error`` 0).
   Any other density is integrated on the same fan with a tetrahedral rule: the conical
   product of Gauss-Jacobi rules, 4 x 4 x 4 = 64 nodes, exact for polynomials of degree
   7 (:func:`tet_rule`). The starting leaves are the fan tetrahedra, split by red
   refinement (8 children of equal volume) until their longest edge is at most a quarter
   of Q's diameter, and ``subdivisions`` further levels. Each leaf is integrated with
   the rule (Q) and with the rule on its 8 children (Q2); Q2 is the value returned and
   ``EST_FACTOR`` |Q - Q2| = |Q - Q2| / 16 its estimated error, an upper bound whenever Q2
   is at least 17 times more accurate than Q (for smooth densities the ratio is about
   2^8 = 256: the error of the degree-7 rule falls as h^8). At a jump of a discontinuous
   density Q2 is only a few times more accurate than Q, and the estimate is indicative
   only. A cell meets
   ``tol`` as in 2-D: err(M_i) <= tol M_i, err(F_i) <= tol M_i R_i (first moments about p_i,
   R_i the cell radius), err(H_i) <= tol H_i, with ``MASS_FLOOR`` = 1e-12 of the total
   mass in place of M_i for near-empty cells; while a cell misses it, its leaves with more
   than half their share of the bound are split, in rounds, within
   ``MAX_LEAVES_PER_CELL`` leaves per cell and ``MAX_LEAVES_TOTAL`` per call; past the
   budget an :class:`~coverage_env.geometry.engine.IntegrationWarning` (``strict``: a
   ValueError) names the cell and its estimated error. ``tol=math.inf``: the rule on the
   starting leaves, no estimate (``integration_error`` inf). A static
   :class:`~coverage_env.densities3d.Gaussian3D` or ``GaussianMixture3D`` is evaluated on
   the nodes inside compiled kernels (:mod:`._k_quad3d`; the same sums to rounding), any
   other density is called on arrays of nodes. Measured on Gaussians of
   standard deviation 0.1 .. 0.5 in the unit cube (``tests/coverage_env/geometry/test_partition3d.py``)
   the true error stays below the estimate and below tol.
3. Neighbours: cells sharing a face of area above ``NEIGHBOR_AREA`` = 1e-10 times the
   squared diameter of Q, nearest first (ties by index). Covering radius: the largest
   cell radius. Minimum enclosing balls: Welzl's algorithm on each cell's vertices.

Conventions as in 2-D: generators closer than 1e-9 diam(Q) are coincident (the lowest
index owns the cell, the others get empty cells with zero mass, centroid = generator, ball
= the generator with radius 0, and are nobody's neighbour); a zero-mass cell has centroid =
generator. Only f = d^2 and no power weights are supported in 3-D.

:func:`reference_partition3d` (``method="reference"``) is the slow oracle: each cell is
scipy's ``HalfspaceIntersection`` of Q's faces and all bisectors, its moments by the fan
from its vertex mean over qhull's triangulated facets.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from coverage_env._typing import F64 as _F
from coverage_env._typing import I64 as _I
from coverage_env.densities import Density, DensityFunction, Uniform
from coverage_env.polyhedron import ConvexPolyhedron

from .types import Partition

__all__ = [
    "Partition3D",
    "partition3d",
    "reference_partition3d",
    "tet_rule",
    "NEIGHBOR_AREA",
    "MAX_LEAVES_PER_CELL",
    "MAX_LEAVES_TOTAL",
]


NEIGHBOR_AREA = 1e-10  # times diam(Q)^2: the smallest shared face that makes neighbours
MASS_FLOOR = 1e-12
MAX_LEAVES_PER_CELL = 1 << 15
MAX_LEAVES_TOTAL = 1 << 17
MAX_LEVELS = 4  # subdivisions: at most this many starting levels of red refinement
EST_FACTOR = 1.0 / 16.0  # |Q - Q2| times this estimates the error of Q2 (see the docstring)
_CHUNK = 2048  # leaves per density evaluation (9 x 64 nodes each)
_INF = float("inf")


@dataclass(frozen=True, eq=False)
class Partition3D(Partition):
    """A 3-D partition: the fields of :class:`Partition` in 3-D, plus the cells' faces.

    Cell i is the vertices ``vertices[offsets[i]:offsets[i+1]]`` (unordered corners) and
    the faces ``face_offsets[i] .. face_offsets[i+1]``; face g's corners, counter-clockwise
    seen from outside, are ``vertices[face_vertex_index[face_vertex_offsets[g]:
    face_vertex_offsets[g+1]]]`` (indices into the flat ``vertices``), its plane's label
    ``face_label[g]`` (j >= 0: the bisector with p_j; -1 - f: face f of the domain) and its
    area ``face_area[g]``. ``mec_center`` / ``mec_radius`` are minimum enclosing balls.
    """

    face_offsets: _I | None = None
    face_vertex_offsets: _I | None = None
    face_vertex_index: _I | None = None
    face_label: _I | None = None
    face_area: _F | None = None

    def faces(self, i: int) -> list[_F]:
        """The faces of cell i, each a (d, 3) array of corners, CCW seen from outside."""
        fo, fvo, fvi = self.face_offsets, self.face_vertex_offsets, self.face_vertex_index
        assert fo is not None and fvo is not None and fvi is not None
        return [self.vertices[fvi[fvo[g] : fvo[g + 1]]] for g in range(fo[i], fo[i + 1])]


# ---------------------------------------------------------------------------- quadrature
def tet_rule(m: int = 4) -> tuple[_F, _F]:
    """The conical product rule on a tetrahedron: (barycentric nodes (m^3, 4), weights
    (m^3,) summing to 1), exact for polynomials of degree 2 m - 1 (Stroud: Gauss-Jacobi
    in the collapsed coordinates x = u, y = v (1 - u), z = w (1 - u) (1 - v))."""
    from scipy.special import roots_jacobi

    xu, wu = roots_jacobi(m, 2.0, 0.0)
    xv, wv = roots_jacobi(m, 1.0, 0.0)
    xw, ww = roots_jacobi(m, 0.0, 0.0)
    u, v, w = (1 + xu) / 2, (1 + xv) / 2, (1 + xw) / 2
    wu, wv, ww = wu / 8, wv / 4, ww / 2
    U, V, W = np.meshgrid(u, v, w, indexing="ij")
    WT = (wu[:, None, None] * wv[None, :, None] * ww[None, None, :]).ravel() * 6.0
    x = U.ravel()
    y = (V * (1 - U)).ravel()
    z = (W * (1 - U) * (1 - V)).ravel()
    bary = np.stack([1 - x - y - z, x, y, z], axis=1)
    return bary, WT / WT.sum()


_BARY, _W = tet_rule(4)

# red refinement: the 8 children of (x0, x1, x2, x3) over the 10 points x0..x3, x01, x02,
# x03, x12, x13, x23 (indices 4..9), the octahedron cut along x02 - x13
_MID = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
_CHILD = np.array(
    [
        [0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
        [4, 5, 6, 8], [4, 5, 7, 8], [5, 6, 8, 9], [5, 7, 8, 9],
    ]
)  # fmt: skip


def _refine(T: _F) -> _F:
    """The 8 children (8 L, 4, 3) of tetrahedra T (L, 4, 3), parent by parent."""
    mids = 0.5 * (T[:, _MID[:, 0]] + T[:, _MID[:, 1]])
    pts = np.concatenate([T, mids], axis=1)  # (L, 10, 3)
    return pts[:, _CHILD].reshape(-1, 4, 3)


def _volumes(T: _F) -> _F:
    a, b, c = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0], T[:, 3] - T[:, 0]
    return np.abs(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0


def _longest_edge(T: _F) -> _F:
    best = np.zeros(T.shape[0])
    for a in range(4):
        for b in range(a + 1, 4):
            d = T[:, a] - T[:, b]
            best = np.maximum(best, np.einsum("ij,ij->i", d, d))
    return np.sqrt(best)


# Raw sums per leaf: mass, first moments (3) about p_i, int ||q - p_i||^2 phi, mass rate,
# first-moment rates (3).
_NR = 9


def _leaf_sums(T: _F, base: _F, fn: Callable[[_F], tuple[_F, _F | None]]) -> _F:
    """The rule's raw sums (L, _NR) on tetrahedra T (L, 4, 3) relative to base (L, 3)."""
    L = T.shape[0]
    rel = np.matmul(_BARY, T)  # (L, K, 3)
    phi, dphi = fn((base[:, None, :] + rel).reshape(-1, 3))
    phi = phi.reshape(L, -1) * _W
    vol = _volumes(T)
    out = np.zeros((L, _NR))
    out[:, 0] = phi.sum(axis=1)
    out[:, 1:4] = np.matmul(phi[:, None, :], rel)[:, 0]
    r2 = rel[..., 0] ** 2 + rel[..., 1] ** 2 + rel[..., 2] ** 2
    out[:, 4] = np.sum(phi * r2, axis=1)
    if dphi is not None:
        dw = dphi.reshape(L, -1) * _W
        out[:, 5] = dw.sum(axis=1)
        out[:, 6:9] = np.matmul(dw[:, None, :], rel)[:, 0]
    return out * vol[:, None]


def _leaf_pairs(T: _F, base: _F, fn: Callable[[_F], tuple[_F, _F | None]]) -> tuple[_F, _F]:
    """(Q2, |Q - Q2| for mass, first moments (norm), second moment) of each leaf."""
    Q2 = np.empty((T.shape[0], _NR))
    E = np.empty((T.shape[0], 3))
    for s in range(0, T.shape[0], _CHUNK):
        t = T[s : s + _CHUNK]
        b = base[s : s + _CHUNK]
        q = _leaf_sums(t, b, fn)
        q2 = _leaf_sums(_refine(t), np.repeat(b, 8, axis=0), fn).reshape(-1, 8, _NR).sum(axis=1)
        Q2[s : s + _CHUNK] = q2
        d = np.abs(q - q2) * EST_FACTOR
        E[s : s + _CHUNK, 0] = d[:, 0]
        E[s : s + _CHUNK, 1] = np.sqrt(np.sum(d[:, 1:4] ** 2, axis=1))
        E[s : s + _CHUNK, 2] = d[:, 4]
    return Q2, E


def _density_fn(dens: Any, t: float, rates: bool) -> Callable[[_F], tuple[_F, _F | None]]:
    """phi (and d phi / dt when ``rates``) on (m, 3) points, validated."""
    if isinstance(dens, DensityFunction):
        # the wrapped callable itself, on (m, 3) points, with the wrapper's checks
        def call(q: _F) -> tuple[_F, _F | None]:
            phi = dens._check(dens._eval(dens.fn, q, t), q, "density")
            if not rates:
                return phi, None
            if dens.derivative is not None:
                d = dens._check(dens._eval(dens.derivative, q, t), q, "density derivative", True)
            else:
                h = dens.eps
                d = (
                    dens._check(dens._eval(dens.fn, q, t + h), q, "density")
                    - dens._check(dens._eval(dens.fn, q, t - h), q, "density")
                ) / (2 * h)
            return phi, d

        return call

    def call2(q: _F) -> tuple[_F, _F | None]:
        phi = np.asarray(dens(q, t), dtype=np.float64)
        if phi.shape != (q.shape[0],):
            raise ValueError(f"density returned shape {phi.shape}, expected ({q.shape[0]},)")
        bad = ~(np.isfinite(phi) & (phi >= 0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"density returned an invalid value {float(phi[k])!r} at q[{k}] = "
                f"{q[k].tolist()} (densities must be finite and non-negative)"
            )
        if not rates:
            return phi, None
        return phi, np.asarray(dens.time_derivative(q, t), dtype=np.float64)

    return call2


def _as_density3(density: Any) -> Density:
    if density is None:
        return Uniform()
    if isinstance(density, Density):
        if type(density).__module__ == "coverage_env.densities" and not isinstance(
            density, (Uniform, DensityFunction)
        ):
            raise ValueError(
                f"{type(density).__name__} is a 2-D density; in 3-D use Uniform, "
                "coverage_env.densities3d (Gaussian3D, GaussianMixture3D), a DensityFunction "
                "or a callable of (m, 3) points"
            )
        return density
    if callable(density):
        return DensityFunction(density)
    raise ValueError(f"not a density: {density!r}")


# ---------------------------------------------------------------------------- domain
_DomainEntry = tuple[ConvexPolyhedron, _F, _I, _I, _F, _F]
_domain_cache: dict[int, _DomainEntry] = {}


def _domain_entry(domain: ConvexPolyhedron) -> _DomainEntry:
    """(domain, local vertices, padded faces, degrees, normals, local offsets), cached."""
    hit = _domain_cache.get(id(domain))
    if hit is not None and hit[0] is domain:
        return hit
    faces = domain.faces
    deg = np.array([f.size for f in faces], dtype=np.int64)
    pad = np.zeros((len(faces), int(deg.max())), dtype=np.int64)
    for k, f in enumerate(faces):
        pad[k, : f.size] = f
    entry = (
        domain,
        np.array(domain.local_vertices, dtype=np.float64, order="C"),
        pad,
        deg,
        np.array(domain.face_normals, dtype=np.float64, order="C"),
        np.array(domain.local_face_offsets, dtype=np.float64, order="C"),
    )
    if len(_domain_cache) > 16:
        _domain_cache.clear()
    _domain_cache[id(domain)] = entry
    return entry


def _cells(p_local: _F, domain: ConvexPolyhedron) -> tuple[Any, ...]:
    from coverage_env.geometry import _k_cells3d as K

    _, dv, dfv, dfd, dn, db = _domain_entry(domain)
    n = p_local.shape[0]
    maxv = max(128, 2 * dv.shape[0] + 64)
    maxf = max(64, dfv.shape[0] + 48)
    maxd = max(32, dfv.shape[1] + 24)
    cap_v, cap_f, cap_fv = 40 * n + 4 * dv.shape[0], 24 * n + 2 * dfv.shape[0], 140 * n
    cap_fv += 4 * int(dfd.sum())
    slack = 1e-9 * float(domain.diameter) + domain._slack  # as domain.validate_points
    for _ in range(12):
        st, bad, *out = K.cells3d(
            p_local, dv, dfv, dfd, dn, db, float(domain.diameter), slack, maxv, maxf, maxd,
            cap_v, cap_f, cap_fv,
        )  # fmt: skip
        if st == K.ST_OK:
            return bad, *out
        if st == K.ST_OVERFLOW:
            maxv, maxf, maxd = 2 * maxv, 2 * maxf, 2 * maxd
        else:
            cap_v, cap_f, cap_fv = 2 * cap_v, 2 * cap_f, 2 * cap_fv
    raise RuntimeError("3-D cells: buffers kept overflowing")  # pragma: no cover


def _check_args(performance: Any, weights: Any, t: Any) -> float:
    if weights is not None:
        raise ValueError("weights (power partitions) are not supported in 3-D")
    if performance != "d2":
        raise ValueError(f"3-D partitions support performance='d2' only, got {performance!r}")
    tt = float(t)
    if not math.isfinite(tt):
        raise ValueError(f"t must be finite, got {t!r}")
    return tt


def _levels(dens: Density, subdivisions: int | None) -> int:
    s = dens.subdivisions if subdivisions is None else subdivisions
    if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 1 <= s <= 16:
        raise ValueError(f"subdivisions must be an integer in 1 .. 16, got {subdivisions!r}")
    return min(MAX_LEVELS, int(math.ceil(math.log2(int(s))))) if s > 1 else 0


def _fan(p_rel_verts: _F, FO: _I, FVO: _I, FVI: _I, n: int) -> tuple[_F, _I]:
    """The fan tetrahedra (T, 4, 3) of every cell, relative to its generator (apex 0), and
    their cells."""
    deg = np.diff(FVO)
    ntri = np.maximum(deg - 2, 0)
    face = np.repeat(np.arange(deg.size), ntri)
    k = np.arange(face.size) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    a = FVI[FVO[face]]
    b = FVI[FVO[face] + k]
    c = FVI[FVO[face] + k + 1]
    cell_of_face = np.repeat(np.arange(n), np.diff(FO))
    T = np.zeros((face.size, 4, 3))
    T[:, 1], T[:, 2], T[:, 3] = p_rel_verts[a], p_rel_verts[b], p_rel_verts[c]
    return T, cell_of_face[face]


def _gauss_form(dens: Density) -> _F | None:
    """The terms (m, 10) of a Gaussian3D or GaussianMixture3D whose values are the built-in
    ones (rows: mean (3), precision p00, p01, p02, p11, p12, p22, amplitude), else None."""
    from coverage_env.densities3d import Gaussian3D, GaussianMixture3D

    def row(g: Gaussian3D) -> list[float]:
        P = g._prec
        return [*g.mean, P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2], g.amplitude]

    if isinstance(dens, Gaussian3D) and type(dens).__call__ is Gaussian3D.__call__:
        return np.array([row(dens)], dtype=np.float64)
    if isinstance(dens, GaussianMixture3D) and type(dens).__call__ is GaussianMixture3D.__call__:
        if all(type(g).__call__ is Gaussian3D.__call__ for g in dens.components):
            return np.array([row(g) for g in dens.components], dtype=np.float64)
    return None


_LeafSums = Callable[[_F, _F], _F]
_LeafPairs = Callable[[_F, _F], tuple[_F, _F]]


def _rule_on(dens: Density, t: float, rates: bool) -> tuple[_LeafSums, _LeafPairs]:
    """The rule's sums and pairs on leaves (T, base) for ``dens``: compiled for Gaussian
    forms (:mod:`._k_quad3d`), else on node arrays through the density's call."""
    form = None if rates else _gauss_form(dens)
    if form is not None:
        from coverage_env.geometry import _k_quad3d as KQ

        def sums(T: _F, b: _F) -> _F:
            return KQ.gauss_leaf_sums(
                np.ascontiguousarray(T), np.ascontiguousarray(b), form, _BARY, _W
            )

        def pairs(T: _F, b: _F) -> tuple[_F, _F]:
            return KQ.gauss_leaf_pairs(
                np.ascontiguousarray(T), np.ascontiguousarray(b), form, _BARY, _W, _MID, _CHILD,
                EST_FACTOR,
            )  # fmt: skip

        return sums, pairs
    fn = _density_fn(dens, t, rates)
    return (lambda T, b: _leaf_sums(T, b, fn)), (lambda T, b: _leaf_pairs(T, b, fn))


def _integrate(
    T: _F, cell: _I, p: _F, R: _F, dens: Density, t: float, rates: bool, tol: float,
    levels: int, l_ref: float, strict: bool,
) -> tuple[_F, _F]:  # fmt: skip
    """Raw sums (n, _NR) of every cell and their estimated relative errors (n,)."""
    n = p.shape[0]
    leaf_sums, leaf_pairs = _rule_on(dens, t, rates)
    for _ in range(3):  # long fan tetrahedra first
        long = _longest_edge(T) > l_ref
        if not long.any():
            break
        kids = _refine(T[long])
        T = np.concatenate([T[~long], kids])
        cell = np.concatenate([cell[~long], np.repeat(cell[long], 8)])
    for _ in range(levels):
        T = _refine(T)
        cell = np.repeat(cell, 8)
    if tol == _INF:
        sums = np.zeros((n, _NR))
        for s in range(0, T.shape[0], _CHUNK):
            q = leaf_sums(T[s : s + _CHUNK], p[cell[s : s + _CHUNK]])
            np.add.at(sums, cell[s : s + _CHUNK], q)
        return sums, np.full(n, _INF)
    Q2, E = leaf_pairs(T, p[cell])
    total = 0
    while True:
        sums = np.zeros((n, _NR))
        np.add.at(sums, cell, Q2)
        err = np.zeros((n, 3))
        np.add.at(err, cell, E)
        floor = MASS_FLOOR * max(float(np.sum(sums[:, 0])), 0.0)
        mref = np.maximum(sums[:, 0], floor)
        bound = np.stack(
            [mref, mref * R, np.maximum(sums[:, 4], floor * R * R)], axis=1
        )  # absolute error allowed / tol
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(bound > 0, err / bound, np.where(err > 0, _INF, 0.0))
        rel = ratio.max(axis=1)
        bad = rel > tol
        count = np.bincount(cell, minlength=n)
        if not bad.any():
            break
        # the leaves of failing cells with more than half their share of the bound
        share = tol * bound[cell] / (2.0 * count[cell][:, None])
        split = bad[cell] & np.any(E > share, axis=1) & (count[cell] * 8 <= MAX_LEAVES_PER_CELL)
        total += int(split.sum()) * 8
        if not split.any() or T.shape[0] + 7 * int(split.sum()) > MAX_LEAVES_TOTAL:
            _warn(rel, tol, dens, strict)
            break
        kids = _refine(T[split])
        kc = np.repeat(cell[split], 8)
        q2, e = leaf_pairs(kids, p[kc])
        keep = ~split
        T = np.concatenate([T[keep], kids])
        cell = np.concatenate([cell[keep], kc])
        Q2 = np.concatenate([Q2[keep], q2])
        E = np.concatenate([E[keep], e])
    return sums, rel


def _warn(rel: _F, tol: float, dens: Density, strict: bool) -> None:
    from coverage_env.geometry.engine import IntegrationWarning

    over = np.flatnonzero(rel > tol)
    i = int(over[np.argmax(rel[over])])
    msg = (
        f"density {dens!r}: cell {i} has an estimated relative integration error of "
        f"{float(rel[i]):.3g}, above tol = {tol:g} ({over.size} of {rel.size} cells above tol); "
        f"the refinement budget ({MAX_LEAVES_PER_CELL} tetrahedra per cell, "
        f"{MAX_LEAVES_TOTAL} per call) ran out (a discontinuous density, or features far "
        "below the cell size)"
    )
    if strict:
        raise ValueError(msg)
    warnings.warn(msg, IntegrationWarning, stacklevel=4)


def _as_points3(points: ArrayLike, domain: ConvexPolyhedron, check: bool = True) -> _F:
    """An own C-contiguous (n, 3) copy; ``check=False``: the shape and finiteness only (the
    kernel tests containment and raises through ``domain.validate_points``)."""
    if not check and type(points) is np.ndarray and points.dtype == np.float64:
        if points.ndim == 2 and points.shape[1] == 3 and points.shape[0] > 0:
            if np.isfinite(points).all():
                return np.array(points, order="C", copy=True)
    p = domain.validate_points(points)
    if p.shape[0] == 0:
        raise ValueError("points must hold at least one generator, got shape (0, 3)")
    return np.array(p, dtype=np.float64, order="C", copy=True)


def partition3d(
    points: ArrayLike,
    domain: ConvexPolyhedron,
    density: Any = None,
    t: float = 0.0,
    *,
    weights: ArrayLike | None = None,
    performance: Any = "d2",
    subdivisions: int | None = None,
    compute_mec: bool = True,
    compute_rates: bool = True,
    tol: float | None = None,
    strict: bool = False,
) -> Partition3D:
    """The bounded Voronoi partition of the polyhedron ``domain`` by ``points`` (n, 3) and
    its integrals; see the module docstring and :func:`coverage_env.geometry.partition`
    (same arguments; ``weights`` and performances other than "d2" are not supported in
    3-D).

    Raises
    ------
    ValueError
        If a point is not finite or lies outside the domain (naming its index), an
        argument is invalid, or (``strict``) a cell misses ``tol``.
    """
    from coverage_env.geometry.engine import check_tol

    t = _check_args(performance, weights, t)
    tol_ = check_tol(tol)
    dens = _as_density3(density)
    levels = _levels(dens, subdivisions)
    p = _as_points3(points, domain, check=False)
    n = p.shape[0]
    origin = np.asarray(domain.local_origin)
    p_local = np.ascontiguousarray(p - origin)
    bad, VO, OV, FO, FVO, FVI, FLAB, FA, MOM, RAD = _cells(p_local, domain)
    if bad >= 0:
        domain.validate_points(p)
        raise ValueError(f"points[{bad}] = {p[bad].tolist()} is not valid")  # pragma: no cover
    cell_of_v = np.repeat(np.arange(n), np.diff(VO))
    verts = p[cell_of_v] + OV  # relative to the generator, then absolute
    rates = bool(compute_rates) and not dens.is_static
    if dens.is_uniform:
        rho = float(dens.value) if isinstance(dens, Uniform) else float(dens(p[:1], t)[0])
        sums = np.zeros((n, _NR))
        sums[:, :5] = rho * MOM
        err = np.zeros(n)
    else:
        fvi = FVI + VO[:-1][_face_cells(FO, FVO)]  # into the flat OV
        T, tcell = _fan(OV, FO, FVO, fvi, n)
        sums, err = _integrate(
            T, tcell, p, RAD, dens, t, rates, tol_, levels, 0.25 * domain.diameter, strict
        )
    return _assemble(
        p, t, verts, VO, FO, FVO, FVI, FLAB, FA, sums, err, RAD, domain, bool(compute_mec),
        rates,
    )  # fmt: skip


def _face_cells(FO: _I, FVO: _I) -> _I:
    """The cell of each face-vertex entry."""
    cell_of_face = np.repeat(np.arange(FO.size - 1), np.diff(FO))
    return np.repeat(cell_of_face, np.diff(FVO))


def _assemble(
    p: _F, t: float, verts: _F, VO: _I, FO: _I, FVO: _I, FVI_local: _I, FLAB: _I, FA: _F,
    sums: _F, err: _F, RAD: _F, domain: ConvexPolyhedron, compute_mec: bool, rates: bool,
) -> Partition3D:  # fmt: skip
    n = p.shape[0]
    fvi = FVI_local + VO[:-1][_face_cells(FO, FVO)]
    mass = sums[:, 0].copy()
    first = sums[:, 1:4]
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(mass[:, None] > 0, first / mass[:, None], 0.0)
    centroid = p + off
    cost = sums[:, 4].copy()
    polar = np.maximum(0.0, cost - np.einsum("ij,ij->i", off, first))
    grad = -2.0 * first
    mrate = np.zeros(n)
    crate = np.zeros((n, 3))
    if rates:
        mrate = sums[:, 5].copy()
        with np.errstate(divide="ignore", invalid="ignore"):
            crate = np.where(
                mass[:, None] > 0,
                (sums[:, 6:9] - off * mrate[:, None]) / mass[:, None],
                0.0,
            )
    from coverage_env.geometry import _k_cells3d as K

    nb_idx, nb_off = K.neighbors3(p, FO, FLAB, FA, NEIGHBOR_AREA * domain.diameter**2)
    if compute_mec:
        rel = verts - p[np.repeat(np.arange(n), np.diff(VO))]
        c_rel, mec_r = K.meb_cells(np.ascontiguousarray(rel), VO)
        mec_c = p + c_rel
    else:
        mec_c, mec_r = p.copy(), np.zeros(n)
    return Partition3D(
        points=p,
        t=t,
        vertices=verts,
        offsets=VO,
        mass=mass,
        centroid=centroid,
        cost_per_agent=cost,
        cost=float(np.sum(cost)),
        polar_moment=polar,
        cost_lower_bound=float(np.sum(polar)),
        gradient=grad,
        mass_rate=mrate,
        centroid_rate=crate,
        mec_center=mec_c,
        mec_radius=mec_r,
        covering_radius=float(RAD.max(initial=0.0)),
        neighbor_index=nb_idx,
        neighbor_offsets=nb_off,
        integration_error=err,
        face_offsets=FO,
        face_vertex_offsets=FVO,
        face_vertex_index=fvi,
        face_label=FLAB,
        face_area=FA,
    )


# ---------------------------------------------------------------------------- reference
def _chebyshev(A: _F, b: _F) -> tuple[_F, float]:
    from scipy.optimize import linprog

    nrm = np.linalg.norm(A, axis=1)
    obj = np.zeros(4)
    obj[3] = -1.0
    res = linprog(
        obj, A_ub=np.hstack([A, nrm[:, None]]), b_ub=b, bounds=[(None, None)] * 3 + [(0, None)]
    )
    return res.x[:3], float(res.x[3])


def reference_partition3d(
    points: ArrayLike,
    domain: ConvexPolyhedron,
    density: Any = None,
    t: float = 0.0,
    *,
    weights: ArrayLike | None = None,
    performance: Any = "d2",
    subdivisions: int | None = None,
    compute_mec: bool = True,
    compute_rates: bool = True,
    levels: int | None = None,
) -> Partition3D:
    """The 3-D partition computed the slow, obvious way with qhull (the test oracle).

    Cell i: scipy's ``HalfspaceIntersection`` of Q's faces and the bisectors with every
    other non-coincident generator, about the cell's Chebyshev centre (a linear program),
    then ``ConvexHull`` of its corners; the moments by the fan from the corners' mean over
    the hull's triangles (a tetrahedron (v_0, .., v_3) relative to p_i contributes
    vol / 20 (sum v_k v_k^T + s s^T), s = sum v_k); a face of the cell lies on the plane that
    all three corners of a hull triangle satisfy to 1e-9 diam. Other densities: the 64-node
    rule on the fan, refined ``levels`` times (default: ``subdivisions`` as in the fast
    engine, plus 2), no error control. Minimum enclosing balls: a convex program
    (SLSQP) on the corners.
    """
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    t = _check_args(performance, weights, t)
    dens = _as_density3(density)
    p = _as_points3(points, domain)
    n = p.shape[0]
    lev = _levels(dens, subdivisions) + 2 if levels is None else int(levels)
    origin = np.asarray(domain.local_origin)
    x = p - origin
    diam = float(domain.diameter)
    An = np.asarray(domain.face_normals)
    bn = np.asarray(domain.local_face_offsets)
    ctol = 1e-9 * diam
    dd = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2))
    owner = np.ones(n, dtype=bool)
    for i in range(n):
        if np.any(dd[i, :i] <= ctol):
            owner[i] = False
    cutters = np.flatnonzero(owner)
    rates = bool(compute_rates) and not dens.is_static
    fn = None if dens.is_uniform else _density_fn(dens, t, rates)
    rho = float(dens.value) if isinstance(dens, Uniform) else 1.0
    verts_l, VO = [], [0]
    FO, FVO, FVI, FLAB, FA = [0], [0], [], [], []
    sums = np.zeros((n, _NR))
    RAD = np.zeros(n)
    for i in range(n):
        if not owner[i]:
            VO.append(VO[-1])
            FO.append(FO[-1])
            continue
        js = cutters[dd[i, cutters] > ctol]
        u = x[js] - x[i]
        A = np.vstack([An, u])
        b = np.concatenate([bn - An @ x[i], 0.5 * np.einsum("ij,ij->i", u, u)])  # about p_i
        labels = np.concatenate([-1 - np.arange(An.shape[0]), js])
        c, r = _chebyshev(A, b)
        if r <= 1e-12 * diam:
            VO.append(VO[-1])
            FO.append(FO[-1])
            continue
        hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), c)
        hull = ConvexHull(hs.intersections)
        V = hull.points[hull.vertices]
        remap = -np.ones(hull.points.shape[0], dtype=np.int64)
        remap[hull.vertices] = np.arange(V.shape[0])
        RAD[i] = float(np.sqrt(np.max(np.einsum("ij,ij->i", V, V))))
        # faces: hull triangles grouped by the plane they lie on
        tri = hull.simplices
        P3 = hull.points[tri]  # (T, 3, 3)
        res = np.abs(np.einsum("kj,tvj->tkv", A / np.linalg.norm(A, axis=1)[:, None], P3)
                     - (b / np.linalg.norm(A, axis=1))[None, :, None]).max(axis=2)  # fmt: skip
        lab = np.argmin(res, axis=1)
        area = 0.5 * np.linalg.norm(np.cross(P3[:, 1] - P3[:, 0], P3[:, 2] - P3[:, 0]), axis=1)
        for k in np.unique(lab):
            sel = lab == k
            FLAB.append(int(labels[k]))
            FA.append(float(area[sel].sum()))
            ids = np.unique(remap[tri[sel]])
            w = V[ids] - V[ids].mean(axis=0)
            nrm = A[k] / np.linalg.norm(A[k])
            e1 = w[np.argmax(np.einsum("ij,ij->i", w, w))]
            e1 = e1 / np.linalg.norm(e1)
            ids = ids[np.argsort(np.arctan2(w @ np.cross(nrm, e1), w @ e1))]
            FVI.extend((ids + VO[-1]).tolist())
            FVO.append(FVO[-1] + ids.size)
        FO.append(FO[-1] + np.unique(lab).size)
        m = V.mean(axis=0)
        Tt = np.concatenate([np.repeat(m[None, None], tri.shape[0], axis=0), P3], axis=1)
        if fn is None:
            vol = _volumes(Tt)
            s = Tt.sum(axis=1)
            sq = np.einsum("tvj,tvj->t", Tt, Tt) + np.einsum("tj,tj->t", s, s)
            sums[i, 0] = rho * vol.sum()
            sums[i, 1:4] = rho * (vol[:, None] * s).sum(axis=0) / 4.0
            sums[i, 4] = rho * float(np.sum(vol * sq)) / 20.0
        else:
            for _ in range(lev):
                Tt = _refine(Tt)
            base = np.repeat(p[i : i + 1], Tt.shape[0], axis=0)
            for s0 in range(0, Tt.shape[0], _CHUNK):
                sums[i] += _leaf_sums(Tt[s0 : s0 + _CHUNK], base[s0 : s0 + _CHUNK], fn).sum(axis=0)
        verts_l.append(V + p[i])
        VO.append(VO[-1] + V.shape[0])
    verts = np.concatenate(verts_l) if verts_l else np.zeros((0, 3))
    VOa = np.array(VO, dtype=np.int64)
    FOa = np.array(FO, dtype=np.int64)
    FVOa = np.array(FVO, dtype=np.int64)
    FVIa = np.array(FVI, dtype=np.int64)
    # faces index the flat vertices already; _assemble adds the cell offsets to local ones
    local = FVIa - VOa[:-1][_face_cells(FOa, FVOa)] if FVIa.size else FVIa
    P = _assemble(
        p, t, verts, VOa, FOa, FVOa, local, np.array(FLAB, dtype=np.int64),
        np.array(FA), sums, np.zeros(n) if fn is None else np.full(n, _INF), RAD, domain,
        False, rates,
    )  # fmt: skip
    if compute_mec:
        cen, rad = _reference_balls(P, n)
        P = dataclasses.replace(P, mec_center=cen, mec_radius=rad)
    return P


def _ball_gap(z: _F, X: _F) -> _F:
    return z[3] - np.einsum("ij,ij->i", X - z[:3], X - z[:3])


def _ball_jac(z: _F, X: _F) -> _F:
    return np.hstack([2 * (X - z[:3]), np.ones((X.shape[0], 1))])


def _reference_balls(P: Partition3D, n: int) -> tuple[_F, _F]:
    from scipy.optimize import minimize

    cen = P.points.copy()
    rad = np.zeros(n)
    for i in range(n):
        V = P.cell(i)
        if V.shape[0] == 0:
            continue
        base = V.mean(axis=0)
        X = V - base
        scale = float(np.max(np.linalg.norm(X, axis=1)))
        X = X / scale
        z0 = np.concatenate([np.zeros(3), [1.0]])
        res = minimize(
            lambda z: z[3], z0, method="SLSQP", jac=lambda z: np.array([0.0, 0.0, 0.0, 1.0]),
            constraints=[{"type": "ineq", "fun": _ball_gap, "jac": _ball_jac, "args": (X,)}],
            options={"ftol": 1e-15, "maxiter": 500},
        )  # fmt: skip
        c = res.x[:3]
        cen[i] = base + scale * c
        rad[i] = scale * float(np.sqrt(np.max(np.einsum("ij,ij->i", X - c, X - c))))
    return cen, rad


def dispatch(
    points: ArrayLike, domain: Any, density: Any, t: float, *, method: str, **kw: Any
) -> Partition3D:
    """:func:`coverage_env.geometry.partition` for a domain that is not a ConvexPolygon:
    ``method`` "fast" (:func:`partition3d`) or "reference" (:func:`reference_partition3d`,
    without ``tol`` / ``strict``)."""
    if not isinstance(domain, ConvexPolyhedron):
        raise ValueError(
            f"domain must be a ConvexPolygon (2-D) or a ConvexPolyhedron (3-D), got {domain!r}"
        )
    if method == "reference":
        kw.pop("tol", None)
        kw.pop("strict", None)
        return reference_partition3d(points, domain, density, t, **kw)
    if method != "fast":
        raise ValueError(f"method must be 'fast' or 'reference', got {method!r}")
    return partition3d(points, domain, density, t, **kw)
