"""Moments of Gaussian densities over convex polygons by Green's theorem (numba, cached).

A term ``amp * exp(-(q - m)' P (q - m) / 2)`` of a compiled Gaussian form
(``coverage_env.densities.KIND_GAUSSIANS``: Gaussians, mixtures, ``Line``, ``MovingTarget``)
is whitened: with P = lambda_1 e_1 e_1' + lambda_2 e_2 e_2' (lambda_1 > 0, e_2 = e_1 turned
by +90 degrees, so orientations are kept),

    xi = sqrt(lambda_1) e_1 . (q - m),   eta = sqrt(lambda_2) e_2 . (q - m)

(for a rank-1 P, ``Line``, eta = e_2 . (q - m) unscaled and the density does not depend on
it), phi = amp exp(-(xi^2 + g eta^2) / 2) (g = 1, or 0 for rank 1) and
dq = d(xi) d(eta) / (sqrt(lambda_1) sqrt(lambda_2)). The moments xi^a eta^b (a + b <= 2)
of the whitened polygon are, by Green's theorem, integrals along its edges,

    integral over P of xi^a eta^b phi = closed line integral of F_ab d(eta),
    F_ab = -t^(a+1) eta^b exp(-g eta^2 / 2) T_a(t xi),

with the tails T_0(x) = sqrt(pi / 2) erfc(x / sqrt 2), T_1(x) = exp(-x^2 / 2),
T_2(x) = x exp(-x^2 / 2) + T_0(x) (the integrals of s^a exp(-s^2 / 2) from x to infinity).
The antiderivative is taken from the side of the cell away from the mean (t = +1 when the
cell's vertices lie on average at xi >= 0, else -1), so a cell far from the mean sums small
edge terms of its own size (no cancellation of two values near sqrt(2 pi)). Edges parallel
to the xi axis contribute nothing.

Each edge is cut into pieces at most ``PIECE_LENGTH`` whitened units long (pieces where the
integrand underflows are dropped) and each piece integrated with the 15-point
Gauss-Kronrod rule; |K15 - G7| of each moment estimates its error (it bounds the error of
the 7-point Gauss rule, and K15, the value used, is far more accurate). A cell's estimates
are propagated to its mass M_i, first moments about p_i and H_i = integral of
|q - p_i|^2 phi with the engine's criteria (see ``coverage_env.geometry.engine``); while
the cell misses ``tol`` the pieces whose estimate exceeds tol / (2 N) of the bounds are
bisected, within ``MAX_PIECES_PER_CELL``. A mixture's terms are taken in decreasing order
of an upper bound of their mass in the cell (amp * area * exp(-d^2 / 2), d the whitened
distance of the cell from the term's mean); the remaining terms are dropped once their
bounds add up to less than ``SKIP_FRACTION`` * tol of the cell's mass (and of its H_i over
R_i^2), and their bounds are added to the estimate.

Moments about p_i come from the whitened ones: q - p_i = (m - p_i) + a_1 xi + a_2 eta with
a_k = e_k / sqrt(lambda_k); for a rank-1 term m is first moved along its line to the
projection of p_i (the density is constant along e_2), so the shift stays small.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PIECE_LENGTH = 3.0  # longest piece of an edge, in whitened units (standard deviations)
MAX_PIECES_PER_CELL = 8192  # refinement budget per cell (pieces of all terms)
SKIP_FRACTION = 0.01  # terms of a mixture dropped while their bounds stay below this * tol
_TINY = 1e-290  # masses below this are at the underflow limit: met absolutely
_XI_MAX = 38.6  # erfc(x / sqrt 2) and exp(-x^2 / 2) underflow beyond this
_ETA2_MAX = 1490.0  # exp(-eta^2 / 2) underflows beyond this eta^2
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
def _piece(W, j, t, x0, y0, x1, y1, dx, dy, rates, out, eo):
    """Contributions of the edge piece (x0, y0) -> (x1, y1) (whitened coordinates of term
    j, tail t) to the cell's sums about p: out (7,) += mass, first moments (2), J, and the
    rates (mass, first moments); eo (4,) += the error estimates of the first four. (dx, dy)
    = m - p (the term's mean, moved along its line for rank 1)."""
    hy = 0.5 * (y1 - y0)
    if hy == 0.0:
        return
    hx = 0.5 * (x1 - x0)
    cx = 0.5 * (x0 + x1)
    cy = 0.5 * (y0 + y1)
    g = W[j, 6]
    k00 = k01 = k02 = k10 = k11 = k20 = 0.0
    g00 = g01 = g02 = g10 = g20 = 0.0
    for q in range(15):
        u = _X15[q]
        xi = cx + u * hx
        eta = cy + u * hy
        X = t * xi
        G = np.exp(-0.5 * g * eta * eta)
        E = np.exp(-0.5 * X * X)
        C = _SQRT_HALF_PI * math.erfc(X * _INV_SQRT2)
        GC = G * C
        GE = G * E
        f20 = G * (X * E + C)
        wk = _K15[q]
        k00 += wk * GC
        k01 += wk * (eta * GC)
        k02 += wk * (eta * eta * GC)
        k10 += wk * GE
        k11 += wk * (eta * GE)
        k20 += wk * f20
        wg = _G15[q]
        if wg != 0.0:
            g00 += wg * GC
            g01 += wg * (eta * GC)
            g02 += wg * (eta * eta * GC)
            g10 += wg * GE
            g20 += wg * f20
    # F_ab = -t^(a+1) eta^b G T_a(t xi), times d(eta) = hy du
    s0 = -t * hy
    s1 = -hy
    z00 = s0 * k00
    z01 = s0 * k01
    z02 = s0 * k02
    z10 = s1 * k10
    z20 = s0 * k20
    ahy = abs(hy)
    e00 = ahy * abs(k00 - g00)
    e01 = ahy * abs(k01 - g01)
    e02 = ahy * abs(k02 - g02)
    e10 = ahy * abs(k10 - g10)
    e20 = ahy * abs(k20 - g20)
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
    out[0] += aj * z00
    out[1] += aj * (dx * z00 + a1x * z10 + a2x * z01)
    out[2] += aj * (dy * z00 + a1y * z10 + a2y * z01)
    out[3] += aj * (dd * z00 + 2.0 * (da1 * z10 + da2 * z01) + n1 * z20 + n2 * z02)
    eo[0] += aj * e00
    eo[1] += aj * (abs(dx) * e00 + abs(a1x) * e10 + abs(a2x) * e01)
    eo[2] += aj * (abs(dy) * e00 + abs(a1y) * e10 + abs(a2y) * e01)
    eo[3] += aj * (dd * e00 + 2.0 * (abs(da1) * e10 + abs(da2) * e01) + n1 * e20 + n2 * e02)
    if rates:
        z11 = s1 * k11
        w1 = W[j, 8]
        w2 = W[j, 9]
        r0 = w1 * z10 + w2 * z01
        rxx = w1 * z20 + w2 * z11  # integral of xi (w . z) phi
        ryy = w1 * z11 + w2 * z02  # integral of eta (w . z) phi
        out[4] += aj * r0
        out[5] += aj * (dx * r0 + a1x * rxx + a2x * ryy)
        out[6] += aj * (dy * r0 + a1y * rxx + a2y * ryy)


@njit(cache=True, error_model="numpy", inline="always")
def _negligible(g, t, x0, y0, x1, y1):
    """True when the integrand underflows on the whole piece."""
    xmin = min(t * x0, t * x1)
    if xmin > _XI_MAX:
        return True
    if g == 0.0 or (y0 <= 0.0 <= y1) or (y1 <= 0.0 <= y0):
        return False
    ymin = min(abs(y0), abs(y1))
    return ymin * ymin > _ETA2_MAX


@njit(cache=True, error_model="numpy")
def _distance2(zx, zy, k, g):
    """Squared whitened distance from the term's mean (the origin) to the convex CCW polygon
    (zx, zy)[:k] (g = 0: only the xi distance counts)."""
    if g == 0.0:
        lo = zx[0]
        hi = zx[0]
        for a in range(1, k):
            lo = min(lo, zx[a])
            hi = max(hi, zx[a])
        if lo <= 0.0 <= hi:
            return 0.0
        return min(lo * lo, hi * hi)
    inside = True
    best = np.inf
    for a in range(k):
        b = a + 1 if a + 1 < k else 0
        ex = zx[b] - zx[a]
        ey = zy[b] - zy[a]
        if ex * (-zy[a]) - ey * (-zx[a]) < 0.0:
            inside = False
        ll = ex * ex + ey * ey
        s = 0.0
        if ll > 0.0:
            s = min(1.0, max(0.0, -(zx[a] * ex + zy[a] * ey) / ll))
        px = zx[a] + s * ex
        py = zy[a] + s * ey
        best = min(best, px * px + py * py)
    return 0.0 if inside else best


@njit(cache=True, error_model="numpy")
def gauss_cells(points, vertices, offsets, form, rates, tol, raw, err):
    """Raw sums (n, 10) (as ``_kernels.reduce_nodes``: mass, first moments about p_i, J, J,
    -2 first moments, mass rate, first-moment rates) of the Gaussian form (m, 8) over the
    convex CCW cells, and their relative error estimates err (n,) (the engine's measure:
    the largest of the mass, first-moment and J estimates over their scales, the mass
    floored at ``MASS_FLOOR`` of the total). Returns the number of cells above tol."""
    n = points.shape[0]
    W, _ = whiten(form)
    m = W.shape[0]
    cap = 256
    PJ = np.empty(cap, dtype=np.int64)  # piece: term, its tail, ends (whitened)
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
    td = np.empty((m, 3))  # per term: tail, dx, dy
    cell_err = np.zeros((n, 4))
    R = np.zeros(n)
    tot = np.zeros(7)
    etot = np.zeros(4)
    sc = np.empty(4)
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
        for j in range(m):
            dx = W[j, 0] - px
            dy = W[j, 1] - py
            if W[j, 6] == 0.0:  # rank 1: move the mean along the line next to p
                ex = W[j, 12] * (W[j, 4] * W[j, 4] + W[j, 5] * W[j, 5])  # e_2 (|u_2| = 1)
                ey = W[j, 13] * (W[j, 4] * W[j, 4] + W[j, 5] * W[j, 5])
                s = dx * ex + dy * ey
                dx -= s * ex
                dy -= s * ey
            sx = 0.0
            for a in range(k):
                qx = vertices[o + a, 0] - px - dx
                qy = vertices[o + a, 1] - py - dy
                zx[a] = W[j, 2] * qx + W[j, 3] * qy
                zy[a] = W[j, 4] * qx + W[j, 5] * qy
                sx += zx[a]
            td[j, 0] = 1.0 if sx >= 0.0 else -1.0
            td[j, 1] = dx
            td[j, 2] = dy
            d2 = _distance2(zx, zy, k, W[j, 6])
            bound = W[j, 14] * area * np.exp(-0.5 * d2)
            if W[j, 6] != 0.0:
                bound = min(bound, 2.0 * np.pi * W[j, 7])
            ub[j] = bound
        order = np.argsort(-ub)
        rest = 0.0
        for j in range(m):
            rest += ub[j]
        for c in range(7):
            tot[c] = 0.0
        for c in range(4):
            etot[c] = 0.0
        npc = 0
        for r in range(m):
            j = order[r]
            msum = max(tot[0], _TINY)
            jsum = max(tot[3], _TINY)
            if rest <= SKIP_FRACTION * tol * msum and rest * r2 <= SKIP_FRACTION * tol * jsum:
                etot[0] += rest
                etot[1] += rest * Ri
                etot[2] += rest * Ri
                etot[3] += rest * r2
                break
            rest -= ub[j]
            t = td[j, 0]
            dx = td[j, 1]
            dy = td[j, 2]
            g = W[j, 6]
            for a in range(k):
                qx = vertices[o + a, 0] - px - dx
                qy = vertices[o + a, 1] - py - dy
                zx[a] = W[j, 2] * qx + W[j, 3] * qy
                zy[a] = W[j, 4] * qx + W[j, 5] * qy
            for a in range(k):
                b = a + 1 if a + 1 < k else 0
                x0 = zx[a]
                y0 = zy[a]
                x1 = zx[b]
                y1 = zy[b]
                if y1 == y0:
                    continue
                lx = x1 - x0
                ly = y1 - y0
                length = abs(lx) if g == 0.0 else np.sqrt(lx * lx + ly * ly)
                npieces = max(1, int(np.ceil(length / PIECE_LENGTH)))
                npieces = min(npieces, MAX_PIECES_PER_CELL // 4)
                for h in range(npieces):
                    u0 = h / npieces
                    u1 = (h + 1) / npieces
                    a0x = x0 + u0 * lx
                    a0y = y0 + u0 * ly
                    a1x = x0 + u1 * lx if h + 1 < npieces else x1
                    a1y = y0 + u1 * ly if h + 1 < npieces else y1
                    if _negligible(g, t, a0x, a0y, a1x, a1y):
                        continue
                    if npc == cap:
                        cap *= 2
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
                        PJ, PT, PZ, PC, PE = PJ2, PT2, PZ2, PC2, PE2
                    PJ[npc] = j
                    PT[npc] = t
                    PZ[npc, 0] = a0x
                    PZ[npc, 1] = a0y
                    PZ[npc, 2] = a1x
                    PZ[npc, 3] = a1y
                    for c in range(7):
                        PC[npc, c] = 0.0
                    for c in range(4):
                        PE[npc, c] = 0.0
                    _piece(W, j, t, a0x, a0y, a1x, a1y, dx, dy, rates, PC[npc], PE[npc])
                    for c in range(7):
                        tot[c] += PC[npc, c]
                    npc += 1
        fixed0 = etot[0]
        fixed1 = etot[1]
        fixed2 = etot[2]
        fixed3 = etot[3]
        while True:
            for c in range(7):
                tot[c] = 0.0
            etot[0] = fixed0
            etot[1] = fixed1
            etot[2] = fixed2
            etot[3] = fixed3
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
            for e in range(n0):
                pe = 0.0
                for c in range(4):
                    pe = max(pe, PE[e, c] / sc[c])
                if not pe > thr or npc >= MAX_PIECES_PER_CELL:
                    continue
                if npc == cap:
                    cap *= 2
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
                    PJ, PT, PZ, PC, PE = PJ2, PT2, PZ2, PC2, PE2
                j = PJ[e]
                t = PT[e]
                x0 = PZ[e, 0]
                y0 = PZ[e, 1]
                x1 = PZ[e, 2]
                y1 = PZ[e, 3]
                xm = 0.5 * (x0 + x1)
                ym = 0.5 * (y0 + y1)
                dx = td[j, 1]
                dy = td[j, 2]
                PJ[npc] = j
                PT[npc] = t
                PZ[npc, 0] = xm
                PZ[npc, 1] = ym
                PZ[npc, 2] = x1
                PZ[npc, 3] = y1
                PZ[e, 2] = xm
                PZ[e, 3] = ym
                for c in range(7):
                    PC[e, c] = 0.0
                    PC[npc, c] = 0.0
                for c in range(4):
                    PE[e, c] = 0.0
                    PE[npc, c] = 0.0
                _piece(W, j, t, x0, y0, xm, ym, dx, dy, rates, PC[e], PE[e])
                _piece(W, j, t, xm, ym, x1, y1, dx, dy, rates, PC[npc], PE[npc])
                npc += 1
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
        msc = max(raw[i, 0], floor)
        e = max(cell_err[i, 0] / msc, cell_err[i, 1] / (msc * R[i]), cell_err[i, 2] / (msc * R[i]))
        e = max(e, cell_err[i, 3] / max(raw[i, 3], floor * R[i] * R[i]))
        if offsets[i + 1] - offsets[i] < 3:
            e = 0.0
        err[i] = e
        if e > tol:
            over += 1
    return over
