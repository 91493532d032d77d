"""Moments of Gaussian densities over convex polygons in closed form (numba, cached).

The engine's mode for Gaussian compiled forms under error control (``MODE_GAUSS``:
Gaussians, mixtures, ``MovingTarget``). Each full-rank term amp exp(-(q - m)' P (q - m) / 2)
is whitened (:func:`._k_gauss_quad.whiten`: z = (xi, eta), E(z) = exp(-|z|^2 / 2)), and by
Green's theorem its mass, first and second moments over a cell are sums over the cell's
edges. Along an edge from A to B with unit direction t, distance h = cross(A, t) of its line
from the mean and arc parameter s (from s_0 = A . t to s_1 = B . t), z = h n + s t with
n = (t_y, -t_x), so E = exp(-h^2 / 2) exp(-s^2 / 2) and everything is erf and exp at the ends:

- with D_0 = int E ds = exp(-h^2/2) sqrt(pi/2) (erf(s_1/sqrt 2) - erf(s_0/sqrt 2)) (erfc
  differences where both ends lie on one side of the foot, so that a far end does not
  cancel) and D_1 = int s E ds = E(A) - E(B) (as E(A) (-expm1) of the difference of the
  exponents, exact for ends at nearly the same distance): the integrals of xi E, eta E,
  xi^2 E - E, eta^2 E - E, xi eta E are -t_y D_0, t_x D_0, -t_y (h t_y D_0 + t_x D_1),
  t_x (-h t_x D_0 + t_y D_1), -t_y (-h t_x D_0 + t_y D_1) summed over the edges;
- the mass is int (1 - E) d(theta) around the cell (polar coordinates about the mean):
  for an edge that comes within ``NEAR`` of the mean, the difference of the masses of the
  two right triangles (mean, foot, end) (:func:`._k_owen.fan`: atan(s / h) - 2 pi
  T(h, s / h) by Owen's series where h is small, so that a cell holding the mean sums terms
  of its own size); for the others the edge's angle minus its shadow int E d(theta) (the
  mass beyond it, the difference 2 pi (T(h, s_1 / h) - T(h, s_0 / h)),
  :func:`._k_owen.shadow`: for a short edge one 12-point Gauss-Legendre integral of the
  difference, which does not cancel; else Owen's T in the form that cancels least), and
  for a cell whose edges all stay that far from the mean, 2 pi (mean inside) or 0 less
  the sum of the shadows: a cell in a term's tail sums terms of about its own size.

The error is rounding, and each value carries a bound of it (``_ROUND`` times the sum of
the magnitudes it was formed from, times (1 + r^2) (1 + 1 / 2L), r the larger whitened
distance of the edge's ends and L its length: the rounding of the whitened coordinates,
which E(z) amplifies by r^2 and the edge's direction by r / L), carried to the cell's
mass, first moments and H_i as the engine measures them (``_accumulate``). Against mpmath
(``tests/coverage_env/geometry/test_gauss_kernels_closed_forms.py``): within 1e-12 in that measure on random
cells, cells holding the mean and cells 6 and 15 standard deviations out (the bounds are
10 to 1000 times the true errors). A cell whose bound exceeds ``tol`` (one tiny next to its
distance from the mean, where its moments about the mean cancel) is integrated again by
quadrature along its edges (:mod:`._k_gauss_quad`), and, if that misses too, by the
engine's 2-D rule. A form with a rank-1 term (``Line``) goes to the quadrature whole.

Terms of a mixture are taken in decreasing order of an upper bound of their mass in the
cell; the rest are dropped once their bounds add up to less than ``SKIP_FRACTION`` * tol of
the cell's mass (and of its H_i over R_i^2), and their bounds are added to the estimate.

Each Voronoi edge is an edge of two cells, and its whitened moments do not depend on the
cell: with ``SHARE_EDGES`` the lower cell of the pair computes them and keeps them, the
other takes them with the opposite sign (the twins from the clipper's edge labels,
:func:`._k_gauss_quad.label_twins`, or, for cells given from outside, from their endpoints).

``_k_moments._integrate`` calls :func:`gauss_cells`; numba's cache of those kernels does not
see edits of this file or of the modules it calls: clear the cache folder after changing
them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coverage_env.geometry import _k_gauss_quad as _gq
from coverage_env.geometry import _k_owen as _ow
from coverage_env.geometry._k_gauss_quad import (  # noqa: F401 (the module's public names)
    N_W,
    edge_twins,
    label_twins,
    supported,
    whiten,
)

NEAR = 1.0  # edges closer than this to a term's mean: the fan triangles for the mass
SKIP_FRACTION = 0.01  # terms of a mixture dropped while their bounds stay below this * tol
SHARE_EDGES = True  # the two sides of each Voronoi edge share its whitened moments
SHARE_MAX_TERMS = 64  # ... for forms of at most this many terms
_SHARE_MAX = 1 << 22  # edge sharing needs (edges x terms) slots: at most this many
_EPS = 2.220446049250313e-16
_ROUND = 16.0 * _EPS  # the bound's multiple of the rounding unit (measured errors: < 1/10)
_TINY = 1e-290  # masses below this are at the underflow limit: met absolutely
_SQRT_HALF = math.sqrt(0.5)
_SQRT_HALF_PI = math.sqrt(0.5 * math.pi)


@njit(cache=True, error_model="numpy", inline="always")
def _erf_pair(u):
    """(erf(|u|), erfc(|u|)), each to its own relative precision (one libm call)."""
    x = abs(u)
    if x < 0.5:
        e = math.erf(x)
        return e, 1.0 - e
    c = math.erfc(x)
    return 1.0 - c, c


@njit(cache=True, error_model="numpy")
def edge_moments(x0, y0, x1, y1, ea, eb, near, A, row):
    """The whitened moments of the edge (x0, y0) -> (x1, y1) into A[row, :6]: its part of the
    mass (near: int (1 - E) d(theta); else: the shadow int E d(theta)), then the line
    integrals whose sums give the integrals of xi E, eta E, xi^2 E - M, eta^2 E - M and
    xi eta E (M the mass); A[row + 1, :5]: bounds of the rounding of the first five.
    ea, eb: E at the two ends."""
    for c in range(6):
        A[row, c] = 0.0
        A[row + 1, c] = 0.0
    lx = x1 - x0
    ly = y1 - y0
    L2 = lx * lx + ly * ly
    if not L2 > 0.0:
        return
    L = math.sqrt(L2)
    iL = 1.0 / L
    tx = lx * iL
    ty = ly * iL
    h = x0 * ty - y0 * tx
    s0 = x0 * tx + y0 * ty
    s1 = x1 * tx + y1 * ty
    hh = abs(h)
    # sensitivity to the rounding of the whitened ends (E's to |z|^2, the direction's to
    # |z| / L <= (1 + |z|^2) / 2L, which moves the foot and the arc parameters of a short
    # edge)
    r2 = max(x0 * x0 + y0 * y0, x1 * x1 + y1 * y1)
    cond = (1.0 + r2) * (1.0 + 0.5 * iL)
    G = math.exp(-0.5 * h * h)
    e0, c0 = _erf_pair(s0 * _SQRT_HALF)
    e1, c1 = _erf_pair(s1 * _SQRT_HALF)
    if s0 >= 0.0:
        d0 = c0 - c1
        m0 = c0 + c1
    elif s1 <= 0.0:
        d0 = c1 - c0
        m0 = c0 + c1
    else:
        d0 = e0 + e1
        m0 = d0
    zE = G * _SQRT_HALF_PI * d0  # int E ds
    eE = _ROUND * cond * G * _SQRT_HALF_PI * m0
    dq = 0.5 * L * (s0 + s1)  # (|B|^2 - |A|^2) / 2
    if dq >= 0.0:
        zS = -ea * math.expm1(-dq)  # int s E ds = E(A) - E(B)
    else:
        zS = eb * math.expm1(dq)
    eS = _ROUND * cond * (ea + eb)
    # the mass part; erf(h / sqrt 2) only where a form needs it (an end beyond the foot's
    # 45 degree point, or the cones)
    a0 = abs(s0)
    a1 = abs(s1)
    short = not near and _ow.short_segment(hh, s0, s1)
    eh = 0.0
    ch = 1.0
    if not short and (
        max(a0, a1) > hh or (not near and s0 * s1 > 0.0 and min(hh, a0, a1) >= _ow._H_CONE)
    ):
        eh, ch = _erf_pair(hh * _SQRT_HALF)
    sg = 1.0 if h >= 0.0 else -1.0
    if short:  # the T difference as one integral (nothing cancels)
        v0 = sg * _ow.shadow_short(hh, s0, s1)
        em = _ROUND * cond * abs(v0)
    elif near:
        f1, g1 = _ow.fan(hh, a1, eh, e1)
        f0, g0 = _ow.fan(hh, a0, eh, e0)
        if s1 < 0.0:
            f1 = -f1
        if s0 < 0.0:
            f0 = -f0
        v0 = sg * (f1 - f0)
        em = _ROUND * cond * (g1 + g0)
    else:
        v0, g = _ow.shadow(hh, s0, s1, 0.5 * ch, eh, 0.5 * c0, 0.5 * c1, e0, e1)
        v0 *= sg
        em = _ROUND * cond * g
    a3 = h * ty * zE
    b3 = tx * zS
    a4 = -h * tx * zE
    b4 = ty * zS
    A[row, 0] = v0
    A[row, 1] = -ty * zE
    A[row, 2] = tx * zE
    A[row, 3] = -ty * (a3 + b3)
    A[row, 4] = tx * (a4 + b4)
    A[row, 5] = -ty * (a4 + b4)
    A[row + 1, 0] = em
    A[row + 1, 1] = abs(ty) * eE
    A[row + 1, 2] = abs(tx) * eE
    A[row + 1, 3] = abs(ty) * (hh * abs(ty) * eE + abs(tx) * eS + _ROUND * (abs(a3) + abs(b3)))
    A[row + 1, 4] = abs(tx) * (hh * abs(tx) * eE + abs(ty) * eS + _ROUND * (abs(a4) + abs(b4)))


@njit(cache=True, error_model="numpy")
def gauss_cells(points, vertices, offsets, form, rates, tol, raw, err, labels):
    """Raw sums (n, 10) (as ``_kernels.reduce_nodes``: mass, first moments about p_i, J, J,
    -2 first moments, mass rate, first-moment rates) of the Gaussian form (m, 8) over the
    convex CCW cells, and their relative error estimates err (n,) (the engine's measure:
    the largest of the mass, first-moment and J estimates over their scales, the mass
    floored at 1e-12 of the total). Returns the number of cells above tol.

    Full-rank forms in closed form (the module docstring); cells whose rounding bound
    exceeds tol again by quadrature (:func:`._k_gauss_quad.quad_cells`); a form with a rank-1
    term by quadrature whole. ``labels`` (V,): the clipper's edge labels (the twins of the
    Voronoi edges from them), or (0,) for cells given from outside (twins by endpoints)."""
    n = points.shape[0]
    nv = offsets[n]
    W, _ = whiten(form)
    m = W.shape[0]
    for j in range(m):
        if W[j, 6] == 0.0:
            return _gq.quad_cells(points, vertices, offsets, form, rates, tol, raw, err, labels)
    share = SHARE_EDGES and m <= SHARE_MAX_TERMS and m * nv <= _SHARE_MAX
    if share:
        if labels.shape[0] == nv:
            twin = label_twins(vertices, offsets, labels)
        else:
            twin = edge_twins(vertices, offsets)
    else:
        twin = np.zeros(0, dtype=np.int64)
    over = _closed_cells(points, vertices, offsets, W, rates, tol, raw, err, share, twin)
    if over > 0:
        over = _redo_by_quadrature(points, vertices, offsets, form, rates, tol, raw, err)
    return over


@njit(cache=True, error_model="numpy")
def gauss_cells_shared(points, vertices, offsets, form, rates, tol, raw, err, share):
    """:func:`gauss_cells` of cells without labels (a full-rank form), for comparisons:
    with ``share`` the two sides of each edge that two cells have in common
    (:func:`._k_gauss_quad.edge_twins`) share its whitened moments, without it every cell
    integrates all its edges; no quadrature redo. Returns the number of cells above tol."""
    W, _ = whiten(form)
    nv = offsets[points.shape[0]]
    share = share and W.shape[0] * nv <= _SHARE_MAX
    twin = edge_twins(vertices, offsets) if share else np.zeros(0, dtype=np.int64)
    return _closed_cells(points, vertices, offsets, W, rates, tol, raw, err, share, twin)


@njit(cache=True, error_model="numpy")
def _redo_by_quadrature(points, vertices, offsets, form, rates, tol, raw, err):
    """The cells above tol integrated again by quadrature along their edges (the others
    kept); returns how many are still above tol."""
    sel = np.flatnonzero(err > tol)
    ns = sel.shape[0]
    off = np.zeros(ns + 1, dtype=np.int64)
    for r in range(ns):
        i = sel[r]
        off[r + 1] = off[r] + offsets[i + 1] - offsets[i]
    sv = np.empty((off[ns], 2))
    sp = np.empty((ns, 2))
    for r in range(ns):
        i = sel[r]
        sp[r, 0] = points[i, 0]
        sp[r, 1] = points[i, 1]
        sv[off[r] : off[r + 1]] = vertices[offsets[i] : offsets[i + 1]]
    sraw = np.zeros((ns, raw.shape[1]))
    serr = np.zeros(ns)
    none = np.zeros(0, dtype=np.int64)
    _gq.quad_cells(sp, sv, off, form, rates, tol, sraw, serr, none)
    over = 0
    for r in range(ns):
        i = sel[r]
        if serr[r] < err[i]:
            raw[i] = sraw[r]
            err[i] = serr[r]
        if err[i] > tol:
            over += 1
    return over


@njit(cache=True, error_model="numpy")
def _closed_cells(points, vertices, offsets, W, rates, tol, raw, err, share, twin):
    """:func:`gauss_cells` of full-rank whitened terms W (m, N_W) in closed form (``share``:
    the twins ``twin`` (V,) of the edges share their moments)."""
    n = points.shape[0]
    m = W.shape[0]
    nv = offsets[n]
    kmax = 4
    for i in range(n):
        kmax = max(kmax, offsets[i + 1] - offsets[i])
    Zw = np.empty((m, 4, kmax))  # per term: whitened vertices, E there, edge near the mean
    td = np.empty((m, 5))  # per term: bound, dx, dy, inside, boundary distance^2
    order = np.empty(m, dtype=np.int64)
    ns = nv * m if share else 0
    SV = np.empty((ns, 11))  # kept edge moments per (edge, term) and their bounds, flag
    SF = np.zeros(ns, dtype=np.int8)  # 0: none, 1: near, 2: far
    acc = np.zeros((6, 7))  # rows: edge moments, bounds; the term's; the cell's about p
    CE = np.zeros((n, 5))  # per cell: estimates of mass, first moments, J; radius
    for i in range(n):
        for c in range(10):
            raw[i, c] = 0.0
        o = offsets[i]
        k = offsets[i + 1] - o
        if k < 3:
            continue
        px = points[i, 0]
        py = points[i, 1]
        area2 = 0.0
        r2 = 0.0
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            area2 += (vertices[o + a, 0] - px) * (vertices[o + b, 1] - py) - (
                vertices[o + b, 0] - px
            ) * (vertices[o + a, 1] - py)
            r2 = max(r2, (vertices[o + a, 0] - px) ** 2 + (vertices[o + a, 1] - py) ** 2)
        Ri = np.sqrt(r2)
        CE[i, 4] = Ri
        area = 0.5 * abs(area2)
        for j in range(m):  # per term: where the cell lies, and a bound of its mass
            dx = W[j, 0] - px
            dy = W[j, 1] - py
            u1x = W[j, 2]
            u1y = W[j, 3]
            u2x = W[j, 4]
            u2y = W[j, 5]
            for a in range(k):
                qx = vertices[o + a, 0] - px - dx
                qy = vertices[o + a, 1] - py - dy
                Zw[j, 0, a] = u1x * qx + u1y * qy
                Zw[j, 1, a] = u2x * qx + u2y * qy
            inside = True
            bd2 = np.inf
            for a in range(k):
                b = a + 1 if a + 1 < k else 0
                xa = Zw[j, 0, a]
                ya = Zw[j, 1, a]
                xb = Zw[j, 0, b]
                yb = Zw[j, 1, b]
                if (xb - xa) * ya - (yb - ya) * xa > 0.0:  # the mean right of the edge
                    inside = False
                d2 = _gq._seg_dist2(xa, ya, xb, yb)
                Zw[j, 3, a] = 1.0 if d2 < NEAR * NEAR else 0.0
                bd2 = min(bd2, d2)
            td[j, 1] = dx
            td[j, 2] = dy
            td[j, 3] = 1.0 if inside else 0.0
            td[j, 4] = bd2
            d2 = 0.0 if inside else bd2
            td[j, 0] = min(W[j, 14] * area * np.exp(-0.5 * d2), 2.0 * np.pi * W[j, 7])
        if m <= 32:  # terms by decreasing bound (insertion sort; argsort for many)
            for r in range(m):
                j = r
                while j > 0 and td[order[j - 1], 0] < td[r, 0]:
                    order[j] = order[j - 1]
                    j -= 1
                order[j] = r
        else:
            order[:] = np.argsort(-td[:, 0])
        rest = 0.0
        for j in range(m):
            rest += td[j, 0]
        for c in range(7):
            acc[4, c] = 0.0
            acc[5, c] = 0.0
        for r in range(m):
            j = order[r]
            msum = max(acc[4, 0], _TINY)
            jsum = max(acc[4, 3], _TINY)
            if rest <= SKIP_FRACTION * tol * msum and rest * r2 <= SKIP_FRACTION * tol * jsum:
                acc[5, 0] += rest
                acc[5, 1] += rest * Ri
                acc[5, 2] += rest * Ri
                acc[5, 3] += rest * r2
                break
            rest -= td[j, 0]
            for a in range(k):
                Zw[j, 2, a] = math.exp(-0.5 * (Zw[j, 0, a] ** 2 + Zw[j, 1, a] ** 2))
            tail = td[j, 4] >= NEAR * NEAR  # no edge near the mean
            mass = 2.0 * np.pi * td[j, 3] if tail else 0.0
            merr = _EPS * mass
            for c in range(6):
                acc[2, c] = 0.0
                acc[3, c] = 0.0
            for a in range(k):
                b = a + 1 if a + 1 < k else 0
                g = o + a
                fl = 0
                if share:
                    tg = twin[g]
                    if tg >= 0 and tg < o and SF[tg * m + j] != 0:  # the twin's, reversed
                        s = tg * m + j
                        fl = SF[s]
                        for c in range(6):
                            acc[0, c] = -SV[s, c]
                        for c in range(5):
                            acc[1, c] = SV[s, 6 + c]
                if fl == 0:
                    near = Zw[j, 3, a] != 0.0
                    fl = 1 if near else 2
                    edge_moments(Zw[j, 0, a], Zw[j, 1, a], Zw[j, 0, b], Zw[j, 1, b],
                                 Zw[j, 2, a], Zw[j, 2, b], near, acc, 0)  # fmt: skip
                    if share and twin[g] >= o + k:  # kept for the twin
                        s = g * m + j
                        SF[s] = fl
                        for c in range(6):
                            SV[s, c] = acc[0, c]
                        for c in range(5):
                            SV[s, 6 + c] = acc[1, c]
                if fl == 1:
                    mass += acc[0, 0]
                else:
                    mass -= acc[0, 0]
                    if not tail:
                        x0 = Zw[j, 0, a]
                        y0 = Zw[j, 1, a]
                        x1 = Zw[j, 0, b]
                        y1 = Zw[j, 1, b]
                        ang = np.arctan2(x0 * y1 - x1 * y0, x0 * x1 + y0 * y1)
                        mass += ang
                        merr += 2.0 * _EPS * abs(ang)
                merr += acc[1, 0]
                for c in range(1, 6):
                    acc[2, c] += acc[0, c]
                for c in range(1, 5):
                    acc[3, c] += acc[1, c]
            acc[2, 0] = mass
            acc[2, 3] += mass
            acc[2, 4] += mass
            acc[3, 0] = merr
            acc[3, 3] += merr
            acc[3, 4] += merr
            _gq._accumulate(W, j, td[j, 1], td[j, 2], rates, acc, 2, acc, 3, acc, 4, acc, 5)
        raw[i, 0] = acc[4, 0]
        raw[i, 1] = acc[4, 1]
        raw[i, 2] = acc[4, 2]
        raw[i, 3] = acc[4, 3]
        raw[i, 4] = acc[4, 3]
        raw[i, 5] = -2.0 * acc[4, 1]
        raw[i, 6] = -2.0 * acc[4, 2]
        if rates:
            raw[i, 7] = acc[4, 4]
            raw[i, 8] = acc[4, 5]
            raw[i, 9] = acc[4, 6]
        for c in range(4):
            CE[i, c] = acc[5, c]
    total = 0.0
    for i in range(n):
        total += max(raw[i, 0], 0.0)
    floor = max(1e-12 * total, 1e-300)
    over = 0
    for i in range(n):
        err[i] = 0.0
        if offsets[i + 1] - offsets[i] < 3:
            continue
        msc = max(raw[i, 0], floor)
        Ri = CE[i, 4]
        e = max(CE[i, 0] / msc, CE[i, 1] / (msc * Ri), CE[i, 2] / (msc * Ri))
        err[i] = max(e, CE[i, 3] / max(raw[i, 3], floor * Ri * Ri))
        if err[i] > tol:
            over += 1
    return over
