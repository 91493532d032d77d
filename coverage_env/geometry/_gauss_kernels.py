"""Moments of Gaussian densities over convex polygons by Green's theorem (numba, cached).

A term ``amp * exp(-(q - m)' P (q - m) / 2)`` of a compiled Gaussian form
(``coverage_env.densities.KIND_GAUSSIANS``: Gaussians, mixtures, ``Line``, ``MovingTarget``)
is whitened: with P = l_1 e_1 e_1' + l_2 e_2 e_2' (l_1 > 0, e_2 = e_1 turned by +90 degrees,
so orientations are kept), xi = sqrt(l_1) e_1 . (q - m), eta = sqrt(l_2) e_2 . (q - m), the
term is amp E(z) with E = exp(-|z|^2 / 2) and dq = dz / sqrt(l_1 l_2). By Green's theorem
its moments over a polygon are integrals along the edges of closed forms:

- first and second moments need only E: the integrals of xi E, eta E, xi eta E are the
  closed line integrals of -E d(eta), E d(xi), -eta E d(eta), and those of xi^2 E and
  eta^2 E are -xi E d(eta) and eta E d(xi) plus the mass;
- the mass, in polar coordinates about the mean, is the sum over the edges (A, B) of
  cross(A, B - A) times the integral along the edge of (1 - E) / |z|^2, for edges that come
  within ``NEAR`` (whitened units) of the mean. For the others the edge's angle
  atan2(cross(A, B), A . B) minus the integral of E / |z|^2, and when no edge comes that
  near, 2 pi (mean inside) or 0 (outside) minus the sum of the integrals of E / |z|^2 over
  the edges: a cell far from the mean sums small terms of its own size, without the
  cancellation of values near 2 pi.

A rank-1 term (``Line``: exp(-xi^2 / 2) with eta = e_2 . (q - m) unscaled, the density
constant along e_2) uses the antiderivative in xi instead: the moment xi^a eta^b is the
closed line integral of -t^(a+1) eta^b T_a(t xi) d(eta), with the tails
T_0(x) = sqrt(pi / 2) erfc(x / sqrt 2), T_1(x) = exp(-x^2 / 2), T_2(x) = x T_1(x) + T_0(x),
taken from the side away from the line (t = +1 when the cell's vertices lie on average at
xi >= 0, else -1), and its mean is first moved along the line to the projection of p_i.

Each edge is cut into pieces at most ``PIECE_LENGTH`` whitened units long (pieces where
the integrand underflows are dropped), each integrated with the 15-point Gauss-Kronrod
rule: the 7-point Gauss value is used, |K15 - G7| is its error estimate (the Kronrod value is
far more accurate, so the estimate is close to the true error and bounds it), as the 2-D
rule returns its coarse value with the estimate from the finer one. A cell's estimates are propagated to
its mass M_i, first moments about p_i and H_i = integral of |q - p_i|^2 phi and held to the
engine's criteria (see ``coverage_env.geometry.engine``); while the cell misses ``tol``
its pieces whose estimate exceeds tol / (2 N) of the bounds are bisected, within
``MAX_PIECES_PER_CELL``. A mixture's terms are taken in decreasing order of an upper bound of
their mass in the cell (amp * area * exp(-d^2 / 2), d the whitened distance of the cell
from the term's mean); the remaining terms are dropped once their bounds add up to less
than ``SKIP_FRACTION`` * tol of the cell's mass (and of its H_i over R_i^2), and their bounds
are added to the estimate. Moments about p_i follow from the whitened ones,
q - p_i = (m - p_i) + a_1 xi + a_2 eta with a_k = e_k / sqrt(l_k).

``_kernels._integrate`` calls :func:`gauss_cells` (mode 4); numba's cache of those kernels
does not see edits of this file: clear the cache folder after changing it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coverage_env.geometry import _kernels as _K  # its vectorised exp (resolved on compile)

PIECE_LENGTH = 5.0  # longest piece of an edge, in whitened units (standard deviations)
NEAR = 1.0  # edges closer than this to a term's mean integrate (1 - E) / |z|^2 for the mass
MAX_PIECES_PER_CELL = 8192  # refinement budget per cell (pieces of all terms)
SKIP_FRACTION = 0.01  # terms of a mixture dropped while their bounds stay below this * tol
_TINY = 1e-290  # masses below this are at the underflow limit: met absolutely
_XI_MAX = 38.6  # erfc(x / sqrt 2) and exp(-x^2 / 2) underflow beyond this
_R2_MAX = 1490.0  # exp(-r^2 / 2) underflows beyond this r^2
_SQRT_HALF_PI = math.sqrt(0.5 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)
N_W = 15  # columns of a whitened term, see whiten

# 15-point Gauss-Kronrod rule on [-1, 1] (nodes >= 0; the 7-point Gauss rule uses the odd
# ones: 0.949.., 0.741.., 0.405.., 0)
_XK = np.array(
    [
        0.991455371120812639206854697526329,
        0.949107912342758524526189684047851,
        0.864864423359769072789712788640926,
        0.741531185599394439863864773280788,
        0.586087235467691130294144838258730,
        0.405845151377397166906606412076961,
        0.207784955007898467600689403773245,
        0.0,
    ]
)
_WK = np.array(
    [
        0.022935322010529224963732008058970,
        0.063092092629978553290700663189204,
        0.104790010322250183839876322541518,
        0.140653259715525918745189590510238,
        0.169004726639267902826583426598550,
        0.190350578064785409913256402421014,
        0.204432940075298892414161999234649,
        0.209482141084727828012999174891714,
    ]
)
_WG = np.array(
    [
        0.0,
        0.129484966168869693270611432679082,
        0.0,
        0.279705391489276667901467771423780,
        0.0,
        0.381830050505118944950369775488975,
        0.0,
        0.417959183673469387755102040816327,
    ]
)
# the 15 nodes and weights on [-1, 1], in order
_X15 = np.concatenate([-_XK[:7], _XK[::-1]])
_K15 = np.concatenate([_WK[:7], _WK[::-1]])
_G15 = np.concatenate([_WG[:7], _WG[::-1]])


@njit(cache=True, error_model="numpy")
def whiten(form):
    """The whitened terms (m, N_W) of a Gaussian compiled form (m, 8) (rows mx, my, p00,
    p01, p11, amp, vx, vy; see ``coverage_env.densities.KIND_GAUSSIANS``), and whether every
    term is supported (P positive semi-definite of rank >= 1, all finite).

    Columns: 0-1 mean, 2-3 u_1 = sqrt(l_1) e_1 (xi = u_1 . (q - m)), 4-5 u_2 (eta), 6 g
    (1, or 0 for rank 1), 7 amp / (sqrt(l_1) sqrt(l_2)) (the Jacobian folded in), 8-9 the
    rate vector w (d(phi)/dt = phi (w_1 xi + w_2 eta)), 10-11 a_1 = e_1 / sqrt(l_1),
    12-13 a_2, 14 amp."""
    m = form.shape[0]
    W = np.zeros((m, N_W))
    ok = True
    for r in range(m):
        a = form[r, 2]
        b = form[r, 3]
        c = form[r, 4]
        amp = form[r, 5]
        if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(c) and np.isfinite(amp)):
            ok = False
            continue
        half = 0.5 * (a - c)
        disc = np.sqrt(half * half + b * b)
        l1 = 0.5 * (a + c) + disc
        if not l1 > 0.0:
            ok = False
            continue
        l2 = (a * c - b * b) / l1
        if l2 < -1e-12 * l1:
            ok = False
            continue
        rank1 = l2 <= 1e-12 * l1
        if b != 0.0:
            v0x = l1 - c
            v0y = b
            v1x = b
            v1y = l1 - a
            if v0x * v0x + v0y * v0y >= v1x * v1x + v1y * v1y:
                ex, ey = v0x, v0y
            else:
                ex, ey = v1x, v1y
            nn = np.sqrt(ex * ex + ey * ey)
            ex /= nn
            ey /= nn
        elif a >= c:
            ex, ey = 1.0, 0.0
        else:
            ex, ey = 0.0, 1.0
        fx = -ey  # e_2: e_1 turned by +90 degrees
        fy = ex
        s1 = np.sqrt(l1)
        s2 = 1.0 if rank1 else np.sqrt(l2)
        W[r, 0] = form[r, 0]
        W[r, 1] = form[r, 1]
        W[r, 2] = s1 * ex
        W[r, 3] = s1 * ey
        W[r, 4] = s2 * fx
        W[r, 5] = s2 * fy
        W[r, 6] = 0.0 if rank1 else 1.0
        W[r, 7] = amp / (s1 * s2)
        vx = form[r, 6]
        vy = form[r, 7]
        W[r, 8] = s1 * (ex * vx + ey * vy)
        W[r, 9] = 0.0 if rank1 else s2 * (fx * vx + fy * vy)
        W[r, 10] = ex / s1
        W[r, 11] = ey / s1
        W[r, 12] = fx / s2
        W[r, 13] = fy / s2
        W[r, 14] = amp
        if not (np.isfinite(form[r, 0]) and np.isfinite(form[r, 1])):
            ok = False
    return W, ok


@njit(cache=True, error_model="numpy")
def supported(form):
    """Whether every term of the Gaussian form (m, 8) can be integrated here."""
    _, ok = whiten(form)
    return ok


@njit(cache=True, error_model="numpy")
def _accumulate(W, j, dx, dy, rates, z, e, out, eo):
    """Add whitened moments z (6,) = (mass, xi, eta, xi^2, eta^2, xi eta) of term j, with
    estimates e (5,) of the first five, as sums about p to out (7,) (mass, first moments,
    J, rates) and eo (4,) (estimates of the first four). (dx, dy) = m - p."""
    aj = W[j, 7]
    a1x = W[j, 10]
    a1y = W[j, 11]
    a2x = W[j, 12]
    a2y = W[j, 13]
    n1 = a1x * a1x + a1y * a1y
    n2 = a2x * a2x + a2y * a2y
    da1 = dx * a1x + dy * a1y
    da2 = dx * a2x + dy * a2y
    dd = dx * dx + dy * dy
    out[0] += aj * z[0]
    out[1] += aj * (dx * z[0] + a1x * z[1] + a2x * z[2])
    out[2] += aj * (dy * z[0] + a1y * z[1] + a2y * z[2])
    out[3] += aj * (dd * z[0] + 2.0 * (da1 * z[1] + da2 * z[2]) + n1 * z[3] + n2 * z[4])
    eo[0] += aj * e[0]
    eo[1] += aj * (abs(dx) * e[0] + abs(a1x) * e[1] + abs(a2x) * e[2])
    eo[2] += aj * (abs(dy) * e[0] + abs(a1y) * e[1] + abs(a2y) * e[2])
    eo[3] += aj * (dd * e[0] + 2.0 * (abs(da1) * e[1] + abs(da2) * e[2]) + n1 * e[3] + n2 * e[4])
    if rates:  # d(phi)/dt = phi (w_1 xi + w_2 eta)
        w1 = W[j, 8]
        w2 = W[j, 9]
        r0 = w1 * z[1] + w2 * z[2]
        rx = w1 * z[3] + w2 * z[5]
        ry = w1 * z[5] + w2 * z[4]
        out[4] += aj * r0
        out[5] += aj * (dx * r0 + a1x * rx + a2x * ry)
        out[6] += aj * (dy * r0 + a1y * rx + a2y * ry)


@njit(cache=True, error_model="numpy", inline="always")
def _gk_error(k, g, ab):
    """The error estimate of a Gauss value g: |k - g| against the Kronrod value k (far more
    accurate), at least 4 eps times the Kronrod sum of |f| ab (rounding)."""
    return max(abs(k - g), 4.0 * 2.220446049250313e-16 * ab)


@njit(cache=True, error_model="numpy")
def _sums_full(xs, ys, ea, rr, m0, near, hx, hy, cx, cy, z, e):
    """Whitened moments z (6,) and estimates e (5,) of a full-rank piece from its 15 nodes
    xs, ys, E = ea, |z|^2 = rr at m0 .. m0 + 15 (see the module docstring)."""
    kE = kX = kY = kM = 0.0
    gE = gX = gY = gM = 0.0
    for q in range(15):
        E = ea[m0 + q]
        r2 = rr[m0 + q]
        if near:
            x = 0.5 * r2
            ser = 1.0 / 87178291200.0  # (1 - exp(-x)) / x = sum of (-x)^k / (k + 1)!
            ser = 1.0 / 6227020800.0 - x * ser
            ser = 1.0 / 479001600.0 - x * ser
            ser = 1.0 / 39916800.0 - x * ser
            ser = 1.0 / 3628800.0 - x * ser
            ser = 1.0 / 362880.0 - x * ser
            ser = 1.0 / 40320.0 - x * ser
            ser = 1.0 / 5040.0 - x * ser
            ser = 1.0 / 720.0 - x * ser
            ser = 1.0 / 120.0 - x * ser
            ser = 1.0 / 24.0 - x * ser
            ser = 1.0 / 6.0 - x * ser
            ser = 0.5 - x * ser
            ser = 1.0 - x * ser
            f = 0.5 * ser if x < 0.5 else (1.0 - E) / r2
        else:
            f = E / r2
        rr[m0 + q] = abs(f)  # for the rounding bound
        wk = _K15[q]
        wg = _G15[q]
        kE += wk * E
        kX += wk * (xs[m0 + q] * E)
        kY += wk * (ys[m0 + q] * E)
        kM += wk * f
        gE += wg * E
        gX += wg * (xs[m0 + q] * E)
        gY += wg * (ys[m0 + q] * E)
        gM += wg * f
    bE = bX = bY = bM = 0.0
    for q in range(15):
        wk = _K15[q]
        E = ea[m0 + q]
        bE += wk * E
        bX += wk * abs(xs[m0 + q] * E)
        bY += wk * abs(ys[m0 + q] * E)
        bM += wk * rr[m0 + q]
    cr = cx * hy - cy * hx  # cross(z, dz / du), constant along the piece
    sm = cr if near else -cr
    z[0] = sm * gM
    z[1] = -hy * gE
    z[2] = hx * gE
    z[3] = z[0] - hy * gX
    z[4] = z[0] + hx * gY
    z[5] = -hy * gY
    eE = _gk_error(kE, gE, bE)
    e[0] = abs(cr) * _gk_error(kM, gM, bM)
    e[1] = abs(hy) * eE
    e[2] = abs(hx) * eE
    e[3] = e[0] + abs(hy) * _gk_error(kX, gX, bX)
    e[4] = e[0] + abs(hx) * _gk_error(kY, gY, bY)


@njit(cache=True, error_model="numpy")
def _piece_rank1(t, hx, hy, cx, cy, z, e, fv):
    """Whitened moments z (6,) and estimates e (5,) of a piece of a rank-1 term (tail t);
    fv (15, 6): scratch."""
    for c in range(6):
        z[c] = 0.0
    for c in range(5):
        e[c] = 0.0
    if hy == 0.0:
        return
    for q in range(15):
        u = _X15[q]
        X = t * (cx + u * hx)
        eta = cy + u * hy
        E = np.exp(-0.5 * X * X)
        C = _SQRT_HALF_PI * math.erfc(X * _INV_SQRT2)
        fv[q, 0] = C
        fv[q, 1] = E
        fv[q, 2] = eta * C
        fv[q, 3] = X * E + C
        fv[q, 4] = eta * eta * C
        fv[q, 5] = eta * E
    s0 = -t * hy  # F_ab = -t^(a+1) eta^b T_a(t xi), times d(eta) = hy du
    sign = (s0, -hy, s0, s0, s0, -hy)
    for c in range(6):
        kk = 0.0
        gg = 0.0
        for q in range(15):
            kk += _K15[q] * fv[q, c]
            gg += _G15[q] * fv[q, c]
        z[c] = sign[c] * gg
        if c < 5:
            bb = 0.0
            for q in range(15):
                bb += _K15[q] * abs(fv[q, c])
            e[c] = abs(hy) * _gk_error(kk, gg, bb)


_CHUNK = 64  # pieces evaluated per vectorised pass


@njit(cache=True, error_model="numpy")
def _eval_pieces(W, PJ, PT, PZ, todo, nt, td, rates, PC, PE, xs, ys, ea, rr, bits, z, e, fv):
    """PC, PE of the pieces todo[:nt]: the nodes of up to ``_CHUNK`` full-rank pieces at a
    time, their exponentials in one vectorised pass, then the sums piece by piece."""
    c0 = 0
    while c0 < nt:
        c1 = min(nt, c0 + _CHUNK)
        m = 0
        for r in range(c0, c1):
            p = todo[r]
            if W[PJ[p], 6] == 0.0:
                continue
            hx = 0.5 * (PZ[p, 2] - PZ[p, 0])
            hy = 0.5 * (PZ[p, 3] - PZ[p, 1])
            cx = 0.5 * (PZ[p, 0] + PZ[p, 2])
            cy = 0.5 * (PZ[p, 1] + PZ[p, 3])
            for q in range(15):
                u = _X15[q]
                xi = cx + u * hx
                eta = cy + u * hy
                r2 = xi * xi + eta * eta
                xs[m] = xi
                ys[m] = eta
                rr[m] = r2
                ea[m] = -0.5 * r2
                m += 1
        _K._exp_inplace(ea, bits, m)
        m = 0
        for r in range(c0, c1):
            p = todo[r]
            j = PJ[p]
            hx = 0.5 * (PZ[p, 2] - PZ[p, 0])
            hy = 0.5 * (PZ[p, 3] - PZ[p, 1])
            cx = 0.5 * (PZ[p, 0] + PZ[p, 2])
            cy = 0.5 * (PZ[p, 1] + PZ[p, 3])
            if W[j, 6] == 0.0:
                _piece_rank1(PT[p], hx, hy, cx, cy, z, e, fv)
            else:
                _sums_full(xs, ys, ea, rr, m, PT[p] != 0.0, hx, hy, cx, cy, z, e)
                m += 15
            PC[p, :] = 0.0
            PE[p, :] = 0.0
            _accumulate(W, j, td[j, 1], td[j, 2], rates, z, e, PC[p], PE[p])
        c0 = c1


@njit(cache=True, error_model="numpy", inline="always")
def _seg_dist2(x0, y0, x1, y1):
    """Squared distance from the origin to the segment (x0, y0) - (x1, y1)."""
    ex = x1 - x0
    ey = y1 - y0
    ll = ex * ex + ey * ey
    s = 0.0
    if ll > 0.0:
        s = min(1.0, max(0.0, -(x0 * ex + y0 * ey) / ll))
    px = x0 + s * ex
    py = y0 + s * ey
    return px * px + py * py


@njit(cache=True, error_model="numpy", inline="always")
def _negligible(g, flag, x0, y0, x1, y1):
    """True when the integrand underflows on the whole piece (far pieces only)."""
    if g == 0.0:
        return min(flag * x0, flag * x1) > _XI_MAX
    if flag != 0.0:
        return False
    return _seg_dist2(x0, y0, x1, y1) > _R2_MAX


@njit(cache=True, error_model="numpy")
def _grow(PJ, PT, PZ, PC, PE, npc, cap):
    """The piece arrays with room for ``cap`` pieces (the first npc kept)."""
    PJ2 = np.empty(cap, dtype=np.int64)
    PT2 = np.empty(cap)
    PZ2 = np.empty((cap, 4))
    PC2 = np.zeros((cap, 7))
    PE2 = np.zeros((cap, 4))
    PJ2[:npc] = PJ[:npc]
    PT2[:npc] = PT[:npc]
    PZ2[:npc] = PZ[:npc]
    PC2[:npc] = PC[:npc]
    PE2[:npc] = PE[:npc]
    return PJ2, PT2, PZ2, PC2, PE2


@njit(cache=True, error_model="numpy")
def _to_whitened(W, j, vertices, o, k, px, py, dx, dy, zx, zy):
    """The cell's vertices in the whitened coordinates of term j (mean at p + (dx, dy))."""
    for a in range(k):
        qx = vertices[o + a, 0] - px - dx
        qy = vertices[o + a, 1] - py - dy
        zx[a] = W[j, 2] * qx + W[j, 3] * qy
        zy[a] = W[j, 4] * qx + W[j, 5] * qy


@njit(cache=True, error_model="numpy")
def gauss_cells(points, vertices, offsets, form, rates, tol, raw, err):
    """Raw sums (n, 10) (as ``_kernels.reduce_nodes``: mass, first moments about p_i, J, J,
    -2 first moments, mass rate, first-moment rates) of the Gaussian form (m, 8) over the
    convex CCW cells, and their relative error estimates err (n,) (the engine's measure:
    the largest of the mass, first-moment and J estimates over their scales, the mass
    floored at 1e-12 of the total). Returns the number of cells above tol."""
    n = points.shape[0]
    W, _ = whiten(form)
    m = W.shape[0]
    cap = 256
    PJ = np.empty(cap, dtype=np.int64)  # piece: term, flag (see _piece), ends (whitened)
    PT = np.empty(cap)
    PZ = np.empty((cap, 4))
    PC = np.zeros((cap, 7))
    PE = np.zeros((cap, 4))
    kmax = 4
    for i in range(n):
        kmax = max(kmax, offsets[i + 1] - offsets[i])
    zx = np.empty(kmax)
    zy = np.empty(kmax)
    ub = np.empty(m)
    td = np.empty((m, 5))  # per term: tail t (rank 1), dx, dy, inside, boundary distance^2
    cell_err = np.zeros((n, 4))
    R = np.zeros(n)
    tot = np.zeros(7)
    etot = np.zeros(4)
    fix = np.zeros(7)
    efix = np.zeros(4)
    sc = np.empty(4)
    xs = np.empty(15 * _CHUNK)
    ys = np.empty(15 * _CHUNK)
    ea = np.empty(15 * _CHUNK)
    rr = np.empty(15 * _CHUNK)
    bits = np.empty(15 * _CHUNK, dtype=np.int64)
    fv = np.empty((15, 6))
    todo = np.empty(cap, dtype=np.int64)
    zb = np.zeros(6)
    eb = np.zeros(5)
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
        R[i] = Ri
        area = 0.5 * abs(area2)
        for j in range(m):  # per term: where the cell lies, and a bound of its mass
            dx = W[j, 0] - px
            dy = W[j, 1] - py
            g = W[j, 6]
            if g == 0.0:  # rank 1: move the mean along the line next to p
                ex = W[j, 12] * (W[j, 4] * W[j, 4] + W[j, 5] * W[j, 5])
                ey = W[j, 13] * (W[j, 4] * W[j, 4] + W[j, 5] * W[j, 5])
                s = dx * ex + dy * ey
                dx -= s * ex
                dy -= s * ey
            _to_whitened(W, j, vertices, o, k, px, py, dx, dy, zx, zy)
            sx = 0.0
            lo = np.inf
            hi = -np.inf
            inside = True
            bd2 = np.inf
            for a in range(k):
                b = a + 1 if a + 1 < k else 0
                sx += zx[a]
                lo = min(lo, zx[a])
                hi = max(hi, zx[a])
                if (zx[b] - zx[a]) * zy[a] - (zy[b] - zy[a]) * zx[a] > 0.0:  # mean right of it
                    inside = False
                bd2 = min(bd2, _seg_dist2(zx[a], zy[a], zx[b], zy[b]))
            td[j, 0] = 1.0 if sx >= 0.0 else -1.0
            td[j, 1] = dx
            td[j, 2] = dy
            td[j, 3] = 1.0 if inside else 0.0
            td[j, 4] = bd2
            if g == 0.0:
                d2 = 0.0 if lo <= 0.0 <= hi else min(lo * lo, hi * hi)
                ub[j] = W[j, 14] * area * np.exp(-0.5 * d2)
            else:
                d2 = 0.0 if inside else bd2
                ub[j] = min(W[j, 14] * area * np.exp(-0.5 * d2), 2.0 * np.pi * W[j, 7])
        order = np.argsort(-ub)
        rest = 0.0
        for j in range(m):
            rest += ub[j]
        for c in range(7):
            tot[c] = 0.0
            fix[c] = 0.0
        for c in range(4):
            efix[c] = 0.0
        npc = 0
        for r in range(m):
            j = order[r]
            msum = max(tot[0], _TINY)
            jsum = max(tot[3], _TINY)
            if rest <= SKIP_FRACTION * tol * msum and rest * r2 <= SKIP_FRACTION * tol * jsum:
                efix[0] += rest
                efix[1] += rest * Ri
                efix[2] += rest * Ri
                efix[3] += rest * r2
                break
            rest -= ub[j]
            dx = td[j, 1]
            dy = td[j, 2]
            g = W[j, 6]
            _to_whitened(W, j, vertices, o, k, px, py, dx, dy, zx, zy)
            first = npc
            tail = g != 0.0 and td[j, 4] >= NEAR * NEAR  # no edge near the mean
            const = 0.0
            if tail:
                const = 2.0 * np.pi * td[j, 3]
            for a in range(k):
                b = a + 1 if a + 1 < k else 0
                x0 = zx[a]
                y0 = zy[a]
                x1 = zx[b]
                y1 = zy[b]
                lx = x1 - x0
                ly = y1 - y0
                if g == 0.0:
                    flag = td[j, 0]
                    if ly == 0.0:
                        continue
                    length = abs(lx)
                else:
                    flag = 0.0
                    if not tail:
                        if _seg_dist2(x0, y0, x1, y1) < NEAR * NEAR:
                            flag = 1.0
                        else:
                            const += np.arctan2(x0 * y1 - x1 * y0, x0 * x1 + y0 * y1)
                    length = np.sqrt(lx * lx + ly * ly)
                npieces = max(1, int(np.ceil(length / PIECE_LENGTH)))
                npieces = min(npieces, MAX_PIECES_PER_CELL // 4)
                for h in range(npieces):
                    a0x = x0 + (h / npieces) * lx
                    a0y = y0 + (h / npieces) * ly
                    a1x = x0 + ((h + 1) / npieces) * lx if h + 1 < npieces else x1
                    a1y = y0 + ((h + 1) / npieces) * ly if h + 1 < npieces else y1
                    if _negligible(g, flag, a0x, a0y, a1x, a1y):
                        continue
                    if npc == cap:
                        cap *= 2
                        PJ, PT, PZ, PC, PE = _grow(PJ, PT, PZ, PC, PE, npc, cap)
                    PJ[npc] = j
                    PT[npc] = flag
                    PZ[npc, 0] = a0x
                    PZ[npc, 1] = a0y
                    PZ[npc, 2] = a1x
                    PZ[npc, 3] = a1y
                    npc += 1
            if todo.shape[0] < npc:
                todo = np.empty(cap, dtype=np.int64)
            nt = npc - first
            for r in range(nt):
                todo[r] = first + r
            _eval_pieces(W, PJ, PT, PZ, todo, nt, td, rates, PC, PE, xs, ys, ea, rr, bits, zb,
                         eb, fv)  # fmt: skip
            for e in range(first, npc):
                for c in range(7):
                    tot[c] += PC[e, c]
            if const != 0.0:  # the angles: mass, and its share of xi^2 and eta^2
                zb[:] = 0.0
                eb[:] = 0.0
                zb[0] = const
                zb[3] = const
                zb[4] = const
                _accumulate(W, j, dx, dy, rates, zb, eb, fix, efix)
                _accumulate(W, j, dx, dy, rates, zb, eb, tot, etot)
        while True:
            for c in range(7):
                tot[c] = fix[c]
            for c in range(4):
                etot[c] = efix[c]
            for e in range(npc):
                for c in range(7):
                    tot[c] += PC[e, c]
                for c in range(4):
                    etot[c] += PE[e, c]
            msc = max(tot[0], _TINY)
            sc[0] = msc
            sc[1] = msc * Ri
            sc[2] = msc * Ri
            sc[3] = max(tot[3], _TINY * r2)
            worst = 0.0
            for c in range(4):
                worst = max(worst, etot[c] / sc[c])
            if not worst > tol or npc >= MAX_PIECES_PER_CELL:
                break
            thr = tol / (2.0 * npc)
            n0 = npc
            nt = 0
            if todo.shape[0] < 2 * n0:
                todo = np.empty(2 * n0, dtype=np.int64)
            for e in range(n0):
                pe = 0.0
                for c in range(4):
                    pe = max(pe, PE[e, c] / sc[c])
                if not pe > thr or npc >= MAX_PIECES_PER_CELL:
                    continue
                if npc == cap:
                    cap *= 2
                    PJ, PT, PZ, PC, PE = _grow(PJ, PT, PZ, PC, PE, npc, cap)
                j = PJ[e]
                flag = PT[e]
                x0 = PZ[e, 0]
                y0 = PZ[e, 1]
                x1 = PZ[e, 2]
                y1 = PZ[e, 3]
                xm = 0.5 * (x0 + x1)
                ym = 0.5 * (y0 + y1)
                PJ[npc] = j
                PT[npc] = flag
                PZ[npc, 0] = xm
                PZ[npc, 1] = ym
                PZ[npc, 2] = x1
                PZ[npc, 3] = y1
                PZ[e, 2] = xm
                PZ[e, 3] = ym
                todo[nt] = e
                todo[nt + 1] = npc
                nt += 2
                npc += 1
            _eval_pieces(W, PJ, PT, PZ, todo, nt, td, rates, PC, PE, xs, ys, ea, rr, bits, zb,
                         eb, fv)  # fmt: skip
        raw[i, 0] = tot[0]
        raw[i, 1] = tot[1]
        raw[i, 2] = tot[2]
        raw[i, 3] = tot[3]
        raw[i, 4] = tot[3]
        raw[i, 5] = -2.0 * tot[1]
        raw[i, 6] = -2.0 * tot[2]
        if rates:
            raw[i, 7] = tot[4]
            raw[i, 8] = tot[5]
            raw[i, 9] = tot[6]
        for c in range(4):
            cell_err[i, c] = etot[c]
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
        e = max(cell_err[i, 0] / msc, cell_err[i, 1] / (msc * R[i]), cell_err[i, 2] / (msc * R[i]))
        err[i] = max(e, cell_err[i, 3] / max(raw[i, 3], floor * R[i] * R[i]))
        if err[i] > tol:
            over += 1
    return over
