"""Moments of Gaussian densities over convex polygons by Green's theorem, by quadrature
along the edges (numba, cached): the path of forms with a rank-1 term (``Line``) and of
cells whose closed-form bound in :mod:`._gauss_kernels` exceeds the tolerance (cells tiny
next to their distance from a mean, where moments about the mean cancel). This module also
holds what both share: the whitening of a form's terms (:func:`whiten`), the carrying of
whitened moments to sums about the cell's point (:func:`_accumulate`) and the pairing of
the two sides of each Voronoi edge (:func:`label_twins`, :func:`edge_twins`).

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

The nodes' exponentials and the mass integrand are computed for up to ``_CHUNK`` pieces at a
time in branch-free loops that the compiler vectorises; the per-cell work runs inside one
loop (:func:`_cells`) whose arrays are never reassigned, so that numba counts no references
per piece or per cell.

Each Voronoi edge is an edge of two cells, and its whitened moments about a full-rank
term's mean do not depend on the cell: the engine passes the clipper's edge labels (the
agent whose bisector carries each edge), :func:`label_twins` pairs the two sides of each
edge from them (a scan of the neighbour's few edges, no sort), and the second cell reuses
the first one's pieces with the opposite sign (refining them further where its own
tolerance asks for it). The sums equal the unshared ones to rounding (~1e-13) where both
refine alike, and within their estimates otherwise; sharing saves about a tenth of the
edge integrals' time at n = 16 for one Gaussian, and mixtures do not share
(``SHARE_MAX_TERMS``: lpac's 32 terms were slower shared). Cells given without labels
(``cell_integrals``) are paired by their endpoints (:func:`edge_twins`: the same pairs,
found by a sort that costs about what sharing saves), so that they get a partition's sums
exactly; :func:`gauss_cells_shared` chooses either way (comparisons).

:func:`quad_cells` is the entry (:func:`._gauss_kernels.gauss_cells`, mode 4, calls it);
numba's cache of those kernels does not see edits of this file: clear the cache folder
after changing it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coverage_env.geometry import _k_forms as _K  # its vectorised exp (resolved on compile)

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


@njit(cache=True, error_model="numpy", inline="always")
def _accumulate(W, j, dx, dy, rates, Z, zr, Q, qr, out, orow, eo, erow):
    """Add whitened moments Z[zr] (6,) = (mass, xi, eta, xi^2, eta^2, xi eta) of term j,
    with estimates Q[qr] (5,) of the first five, as sums about p to out[orow] (7,) (mass,
    first moments, J, rates) and eo[erow] (4,) (estimates of the first four).
    (dx, dy) = m - p. (Rows of 2-D arrays, not views: no reference counting per piece.)"""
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
    z0 = Z[zr, 0]
    z1 = Z[zr, 1]
    z2 = Z[zr, 2]
    e0 = Q[qr, 0]
    e1 = Q[qr, 1]
    e2 = Q[qr, 2]
    out[orow, 0] += aj * z0
    out[orow, 1] += aj * (dx * z0 + a1x * z1 + a2x * z2)
    out[orow, 2] += aj * (dy * z0 + a1y * z1 + a2y * z2)
    out[orow, 3] += aj * (dd * z0 + 2.0 * (da1 * z1 + da2 * z2) + n1 * Z[zr, 3] + n2 * Z[zr, 4])
    eo[erow, 0] += aj * e0
    eo[erow, 1] += aj * (abs(dx) * e0 + abs(a1x) * e1 + abs(a2x) * e2)
    eo[erow, 2] += aj * (abs(dy) * e0 + abs(a1y) * e1 + abs(a2y) * e2)
    eo[erow, 3] += aj * (
        dd * e0 + 2.0 * (abs(da1) * e1 + abs(da2) * e2) + n1 * Q[qr, 3] + n2 * Q[qr, 4]
    )
    if rates:  # d(phi)/dt = phi (w_1 xi + w_2 eta)
        w1 = W[j, 8]
        w2 = W[j, 9]
        r0 = w1 * z1 + w2 * z2
        rx = w1 * Z[zr, 3] + w2 * Z[zr, 5]
        ry = w1 * Z[zr, 5] + w2 * Z[zr, 4]
        out[orow, 4] += aj * r0
        out[orow, 5] += aj * (dx * r0 + a1x * rx + a2x * ry)
        out[orow, 6] += aj * (dy * r0 + a1y * rx + a2y * ry)


@njit(cache=True, error_model="numpy", inline="always")
def _gk_error(k, g, ab):
    """The error estimate of a Gauss value g: |k - g| against the Kronrod value k (far more
    accurate), at least 4 eps times the Kronrod sum of |f| ab (rounding)."""
    return max(abs(k - g), 4.0 * 2.220446049250313e-16 * ab)


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _mass_integrand(ea, rr, nf, m):
    """rr[:m] <- the mass integrand at the nodes, from E = ea and |z|^2 = rr: (1 - E) / |z|^2
    where nf is 1 (near pieces; by its series (1 - exp(-x)) / x = sum of (-x)^k / (k + 1)!,
    x = |z|^2 / 2, below x = 0.5), else E / |z|^2. Branch-free, so that the compiler
    vectorises it (only FMA contraction allowed, as in ``_kernels._exp_inplace``)."""
    for q in range(m):
        E = ea[q]
        r2 = rr[q]
        x = 0.5 * r2
        ser = 1.0 / 87178291200.0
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
        inv = 1.0 / max(r2, 1e-300)
        near = 0.5 * ser if x < 0.5 else (1.0 - E) * inv
        rr[q] = near if nf[q] != 0.0 else E * inv


@njit(cache=True, error_model="numpy", inline="always")
def _sums_full(xs, ys, ea, fm, m0, near, hx, hy, cx, cy, z, e, p):
    """Whitened moments z[p] (6,) and estimates e[p] (5,) of a full-rank piece from its 15
    nodes xs, ys, E = ea and the mass integrand fm (:func:`_mass_integrand`) at m0 .. m0 +
    15 (see the module docstring)."""
    kE = kX = kY = kM = 0.0
    gE = gX = gY = gM = 0.0
    for q in range(15):
        E = ea[m0 + q]
        f = fm[m0 + q]
        X = xs[m0 + q] * E
        Y = ys[m0 + q] * E
        wk = _K15[q]
        wg = _G15[q]
        kE += wk * E
        kX += wk * X
        kY += wk * Y
        kM += wk * f
        gE += wg * E
        gX += wg * X
        gY += wg * Y
        gM += wg * f
    # rounding floors: E and f are >= 0, and |xi| <= |cx| + |hx| on the piece
    bX = (abs(cx) + abs(hx)) * kE
    bY = (abs(cy) + abs(hy)) * kE
    cr = cx * hy - cy * hx  # cross(z, dz / du), constant along the piece
    sm = cr if near else -cr
    z0 = sm * gM
    z[p, 0] = z0
    z[p, 1] = -hy * gE
    z[p, 2] = hx * gE
    z[p, 3] = z0 - hy * gX
    z[p, 4] = z0 + hx * gY
    z[p, 5] = -hy * gY
    eE = _gk_error(kE, gE, kE)
    e0 = abs(cr) * _gk_error(kM, gM, kM)
    e[p, 0] = e0
    e[p, 1] = abs(hy) * eE
    e[p, 2] = abs(hx) * eE
    e[p, 3] = e0 + abs(hy) * _gk_error(kX, gX, bX)
    e[p, 4] = e0 + abs(hx) * _gk_error(kY, gY, bY)


@njit(cache=True, error_model="numpy")
def _piece_rank1(t, hx, hy, cx, cy, z, e, p, fv):
    """Whitened moments z[p] (6,) and estimates e[p] (5,) of a piece of a rank-1 term
    (tail t); fv (15, 6): scratch."""
    for c in range(6):
        z[p, c] = 0.0
    for c in range(5):
        e[p, c] = 0.0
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
        z[p, c] = sign[c] * gg
        if c < 5:
            bb = 0.0
            for q in range(15):
                bb += _K15[q] * abs(fv[q, c])
            e[p, c] = abs(hy) * _gk_error(kk, gg, bb)


_CHUNK = 32  # pieces evaluated per vectorised pass
SHARE_EDGES = True  # quad_cells: share the integrals of each Voronoi edge (see there)
SHARE_MAX_TERMS = 1  # ... for forms of at most this many terms (mixtures: slower, see there)
_SHARE_MAX = 1 << 22  # edge sharing needs (edges x terms) index entries: at most this many


@njit(cache=True, error_model="numpy", inline="always")
def _eval_pieces(W, PJ, PT, PZ, todo, nt, PW, PX, xs, ys, ea, rr, nf, bits, fv):
    """Whitened moments PW (6 per piece) and estimates PX (5) of the pieces todo[:nt]: the
    nodes of up to ``_CHUNK`` full-rank pieces at a time, their exponentials in one
    vectorised pass, then the sums piece by piece."""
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
                nf[m] = PT[p]
                m += 1
        _K._exp_inplace(ea, bits, m)
        _mass_integrand(ea, rr, nf, m)
        m = 0
        for r in range(c0, c1):
            p = todo[r]
            hx = 0.5 * (PZ[p, 2] - PZ[p, 0])
            hy = 0.5 * (PZ[p, 3] - PZ[p, 1])
            cx = 0.5 * (PZ[p, 0] + PZ[p, 2])
            cy = 0.5 * (PZ[p, 1] + PZ[p, 3])
            if W[PJ[p], 6] == 0.0:
                _piece_rank1(PT[p], hx, hy, cx, cy, PW, PX, p, fv)
            else:
                _sums_full(xs, ys, ea, rr, m, PT[p] != 0.0, hx, hy, cx, cy, PW, PX, p)
                m += 15
        c0 = c1


@njit(cache=True, error_model="numpy", inline="always")
def _cell_piece(W, PJ, PW, PX, td, rates, PC, PE, p):
    """PC[p], PE[p]: the whitened moments of piece p as sums about the cell's point."""
    for c in range(7):
        PC[p, c] = 0.0
    for c in range(4):
        PE[p, c] = 0.0
    j = PJ[p]
    _accumulate(W, j, td[j, 1], td[j, 2], rates, PW, p, PX, p, PC, p, PE, p)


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
def _grow(PJ, PT, PA, PZ, PW, PX, PC, PE, todo, npc, cap):
    """The piece arrays with room for ``cap`` pieces (the first npc kept, all of todo)."""
    PJ2 = np.empty(cap, dtype=np.int64)
    PT2 = np.empty(cap)
    PA2 = np.empty(cap, dtype=np.int64)
    PZ2 = np.empty((cap, 4))
    PW2 = np.empty((cap, 6))
    PX2 = np.empty((cap, 5))
    PC2 = np.empty((cap, 7))
    PE2 = np.empty((cap, 4))
    todo2 = np.empty(cap, dtype=np.int64)
    PJ2[:npc] = PJ[:npc]
    PT2[:npc] = PT[:npc]
    PA2[:npc] = PA[:npc]
    PZ2[:npc] = PZ[:npc]
    PW2[:npc] = PW[:npc]
    PX2[:npc] = PX[:npc]
    PC2[:npc] = PC[:npc]
    PE2[:npc] = PE[:npc]
    todo2[: todo.shape[0]] = todo
    return PJ2, PT2, PA2, PZ2, PW2, PX2, PC2, PE2, todo2


@njit(cache=True, error_model="numpy")
def _grow_pool(QZ, QW, QX, qn, cap):
    """The shared-edge piece pool with room for ``cap`` pieces (the first qn kept)."""
    QZ2 = np.empty((cap, 4))
    QW2 = np.empty((cap, 6))
    QX2 = np.empty((cap, 5))
    QZ2[:qn] = QZ[:qn]
    QW2[:qn] = QW[:qn]
    QX2[:qn] = QX[:qn]
    return QZ2, QW2, QX2


@njit(cache=True, error_model="numpy", inline="always")
def _to_whitened(W, j, vertices, o, k, px, py, dx, dy, zx, zy):
    """The cell's vertices in the whitened coordinates of term j (mean at p + (dx, dy))."""
    for a in range(k):
        qx = vertices[o + a, 0] - px - dx
        qy = vertices[o + a, 1] - py - dy
        zx[a] = W[j, 2] * qx + W[j, 3] * qy
        zy[a] = W[j, 4] * qx + W[j, 5] * qy


@njit(cache=True, error_model="numpy", inline="always")
def _runs_back(vertices, g, b, h, c, dl):
    """Whether the edge h -> c (vertex rows) is the edge g -> b the other way round, its
    endpoints within dl per coordinate."""
    return (
        abs(vertices[h, 0] - vertices[b, 0]) <= dl
        and abs(vertices[h, 1] - vertices[b, 1]) <= dl
        and abs(vertices[c, 0] - vertices[g, 0]) <= dl
        and abs(vertices[c, 1] - vertices[g, 1]) <= dl
    )


@njit(cache=True, error_model="numpy")
def edge_twins(vertices, offsets):
    """For each edge of the flat convex cells (edge o + a of a cell: from its vertex a to
    a + 1), the edge of another cell that runs between the same two points the other way
    (the two sides of a Voronoi edge), or -1. Endpoints match within 64 eps of the
    coordinates' magnitude; edges shorter than 16 times that are left unmatched."""
    n = offsets.shape[0] - 1
    nv = offsets[n]
    twin = np.full(nv, -1, dtype=np.int64)
    if nv == 0:
        return twin
    big = 0.0
    for v in range(nv):
        big = max(big, abs(vertices[v, 0]), abs(vertices[v, 1]))
    dl = 64.0 * 2.220446049250313e-16 * big
    nxt = np.empty(nv, dtype=np.int64)
    cell = np.empty(nv, dtype=np.int64)
    key = np.empty(nv)
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        for a in range(k):
            b = o + a + 1 if a + 1 < k else o
            nxt[o + a] = b
            cell[o + a] = i
            key[o + a] = (vertices[o + a, 0] + vertices[b, 0]) + 0.6180339887498949 * (
                vertices[o + a, 1] + vertices[b, 1]
            )
    order = np.argsort(key)
    win = 4.0 * dl
    for r in range(nv):
        g = order[r]
        if twin[g] >= 0:
            continue
        b = nxt[g]
        if max(abs(vertices[b, 0] - vertices[g, 0]), abs(vertices[b, 1] - vertices[g, 1])) <= (
            16.0 * dl
        ):
            continue
        for s in range(r + 1, nv):
            h = order[s]
            if key[h] - key[g] > win:
                break
            if twin[h] >= 0 or cell[h] == cell[g]:
                continue
            if _runs_back(vertices, g, b, h, nxt[h], dl):
                twin[g] = h
                twin[h] = g
                break
    return twin


@njit(cache=True, error_model="numpy")
def label_twins(vertices, offsets, labels):
    """:func:`edge_twins` from the clipper's edge labels (``labels`` (V,): the agent j >= 0
    whose bisector carries edge o + a of a cell, or < 0 for an edge of Q): the twin of an
    edge of cell i labelled j is the edge of cell j labelled i, accepted when its endpoints
    are the first edge's the other way round (within 64 eps of the coordinates' magnitude;
    edges shorter than 16 times that are left unmatched, as there). No sort: a scan of cell
    j's few edges per edge."""
    n = offsets.shape[0] - 1
    nv = offsets[n]
    twin = np.full(nv, -1, dtype=np.int64)
    big = 0.0
    for v in range(nv):
        big = max(big, abs(vertices[v, 0]), abs(vertices[v, 1]))
    dl = 64.0 * 2.220446049250313e-16 * big
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        for a in range(k):
            g = o + a
            j = labels[g]
            if j <= i or j >= n:  # each pair from its lower cell; < 0: an edge of Q
                continue
            b = g + 1 if a + 1 < k else o
            if max(abs(vertices[b, 0] - vertices[g, 0]), abs(vertices[b, 1] - vertices[g, 1])) <= (
                16.0 * dl
            ):
                continue
            oj = offsets[j]
            kj = offsets[j + 1] - oj
            for c in range(kj):
                h = oj + c
                if labels[h] != i or twin[h] >= 0:
                    continue
                if _runs_back(vertices, g, b, h, h + 1 if c + 1 < kj else oj, dl):
                    twin[g] = h
                    twin[h] = g
                    break
    return twin


@njit(cache=True, error_model="numpy")
def quad_cells(points, vertices, offsets, form, rates, tol, raw, err, labels):
    """Raw sums (n, 10) (as ``_kernels.reduce_nodes``: mass, first moments about p_i, J, J,
    -2 first moments, mass rate, first-moment rates) of the Gaussian form (m, 8) over the
    convex CCW cells, and their relative error estimates err (n,) (the engine's measure:
    the largest of the mass, first-moment and J estimates over their scales, the mass
    floored at 1e-12 of the total). Returns the number of cells above tol.

    With ``SHARE_EDGES``, for a form of at most ``SHARE_MAX_TERMS`` terms (one Gaussian:
    0.89x the time at n = 16 with sharing; lpac's 32-term mixture takes 1.12x the time with
    it, its per-(edge, term) slot arrays and the pieces kept for terms the twin then drops
    costing more than they save), the two sides of each Voronoi edge share its integrals, paired by
    the clipper's edge labels (``labels`` (V,), :func:`label_twins`) or, for cells given
    from outside (``labels`` of length 0), by their endpoints (:func:`edge_twins`, the same
    pairs on Voronoi and power cells): ``cell_integrals`` of a partition's cells gives its
    sums exactly."""
    n = points.shape[0]
    nv = offsets[n]
    if SHARE_EDGES and form.shape[0] <= SHARE_MAX_TERMS and form.shape[0] * nv <= _SHARE_MAX:
        if labels.shape[0] == nv:
            twin = label_twins(vertices, offsets, labels)
        else:
            twin = edge_twins(vertices, offsets)
        return _gauss_cells(points, vertices, offsets, form, rates, tol, raw, err, True, twin)
    none = np.zeros(0, dtype=np.int64)
    return _gauss_cells(points, vertices, offsets, form, rates, tol, raw, err, False, none)


@njit(cache=True, error_model="numpy", inline="always")
def _store(o, m, W, npc, nreq, PJ, PA, PZ, PW, PX, req_s, req_f, req_c, slot, qs, qe, qf, qn,
           QZ, QW, QX):  # fmt: skip
    """Copy the pieces of the requested (edge, term) slots of the cell at vertex offset o
    into the pool from qn on, grouped per slot (the pool holds at least qn + npc pieces);
    clear the slots. Returns the new end of the pool."""
    for r in range(nreq):
        req_c[r] = 0
    for e in range(npc):
        r = slot[PA[e] * m + PJ[e]] if W[PJ[e], 6] != 0.0 else -1
        if r >= 0:
            req_c[r] += 1
    for r in range(nreq):
        s = (o + req_s[r] // m) * m + req_s[r] % m
        qs[s] = qn
        qe[s] = qn
        qf[s] = req_f[r]
        qn += req_c[r]
    for e in range(npc):
        r = slot[PA[e] * m + PJ[e]] if W[PJ[e], 6] != 0.0 else -1
        if r < 0:
            continue
        s = (o + req_s[r] // m) * m + req_s[r] % m
        q = qe[s]
        qe[s] = q + 1
        for c in range(4):
            QZ[q, c] = PZ[e, c]
        for c in range(6):
            QW[q, c] = PW[e, c]
        for c in range(5):
            QX[q, c] = PX[e, c]
    for r in range(nreq):
        slot[req_s[r]] = -1
    return qn


@njit(cache=True, error_model="numpy")
def _cells(
    points, vertices, offsets, W, rates, tol, share, twin, qs, qe, qf, QZ, QW, QX,
    PJ, PT, PA, PZ, PW, PX, PC, PE, todo, zx, zy, ub, order, td, req_s, req_f, req_c,
    slot, nreq, T, ET, xs, ys, ea, rr, nf, bits, fv, zb, eb, raw, cell_err, R, state,
):  # fmt: skip
    """The sums of the cells state[0] .. n - 1 into raw[i], cell_err[i] (estimates), R[i]
    (the pieces of cell i in the piece arrays, capacity PJ.shape[0]); the pieces of its
    (edge, term) slots that a later twin will use into the pool from state[1] on
    (:func:`_store`). Returns 0 when done, or stops at the cell that needs more room: 1 for
    its pieces, or the pool size it needs (the caller grows them and calls again: the
    arrays are never reassigned here, and the per-cell work is inlined, so that no call
    in these loops counts references)."""
    n = points.shape[0]
    qcap = QZ.shape[0]
    while state[0] < n:
        i = state[0]
        cap = PJ.shape[0]
        m = W.shape[0]
        for c in range(10):
            raw[i, c] = 0.0
        nreq[0] = 0
        o = offsets[i]
        k = offsets[i + 1] - o
        if k < 3:
            state[0] = i + 1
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
        if m <= 32:  # terms by decreasing bound (insertion sort; argsort for many)
            for r in range(m):
                j = r
                while j > 0 and ub[order[j - 1]] < ub[r]:
                    order[j] = order[j - 1]
                    j -= 1
                order[j] = r
        else:
            order[:] = np.argsort(-ub)
        rest = 0.0
        for j in range(m):
            rest += ub[j]
        for c in range(7):
            T[0, c] = 0.0
            T[1, c] = 0.0
        for c in range(4):
            ET[1, c] = 0.0
        npc = 0
        nrq = 0
        fail = False
        for r in range(m):
            j = order[r]
            msum = max(T[0, 0], _TINY)
            jsum = max(T[0, 3], _TINY)
            if rest <= SKIP_FRACTION * tol * msum and rest * r2 <= SKIP_FRACTION * tol * jsum:
                ET[1, 0] += rest
                ET[1, 1] += rest * Ri
                ET[1, 2] += rest * Ri
                ET[1, 3] += rest * r2
                break
            rest -= ub[j]
            dx = td[j, 1]
            dy = td[j, 2]
            g = W[j, 6]
            _to_whitened(W, j, vertices, o, k, px, py, dx, dy, zx, zy)
            first = npc
            nt = 0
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
                keep = False
                if g != 0.0 and share:
                    tg = twin[o + a]
                    if (
                        tg >= 0
                        and tg < o
                        and qs[tg * m + j] >= 0
                        and not (tail and qf[tg * m + j] != 0.0)
                    ):
                        s = tg * m + j  # the twin's pieces, the other way round
                        fl = qf[s]
                        if npc + qe[s] - qs[s] > cap:
                            fail = True
                            break
                        for q in range(qs[s], qe[s]):
                            PJ[npc] = j
                            PT[npc] = fl
                            PA[npc] = a
                            PZ[npc, 0] = QZ[q, 2]
                            PZ[npc, 1] = QZ[q, 3]
                            PZ[npc, 2] = QZ[q, 0]
                            PZ[npc, 3] = QZ[q, 1]
                            for c in range(6):
                                PW[npc, c] = -QW[q, c]
                            for c in range(5):
                                PX[npc, c] = QX[q, c]
                            npc += 1
                        if fl == 0.0 and not tail:
                            const += np.arctan2(x0 * y1 - x1 * y0, x0 * x1 + y0 * y1)
                        continue
                    keep = tg >= o + k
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
                if keep:  # integrated here, kept for the twin
                    req_s[nrq] = a * m + j
                    req_f[nrq] = flag
                    slot[a * m + j] = nrq
                    nrq += 1
                    nreq[0] = nrq
                npieces = max(1, int(np.ceil(length / PIECE_LENGTH)))
                npieces = min(npieces, MAX_PIECES_PER_CELL // 4)
                if npc + npieces > cap:
                    fail = True
                    break
                for h in range(npieces):
                    a0x = x0 + (h / npieces) * lx
                    a0y = y0 + (h / npieces) * ly
                    a1x = x0 + ((h + 1) / npieces) * lx if h + 1 < npieces else x1
                    a1y = y0 + ((h + 1) / npieces) * ly if h + 1 < npieces else y1
                    if _negligible(g, flag, a0x, a0y, a1x, a1y):
                        continue
                    PJ[npc] = j
                    PT[npc] = flag
                    PA[npc] = a
                    PZ[npc, 0] = a0x
                    PZ[npc, 1] = a0y
                    PZ[npc, 2] = a1x
                    PZ[npc, 3] = a1y
                    todo[nt] = npc
                    nt += 1
                    npc += 1
            if fail:
                break
            _eval_pieces(W, PJ, PT, PZ, todo, nt, PW, PX, xs, ys, ea, rr, nf, bits, fv)
            for e in range(first, npc):
                _cell_piece(W, PJ, PW, PX, td, rates, PC, PE, e)
                for c in range(7):
                    T[0, c] += PC[e, c]
            if const != 0.0:  # the angles: mass, and its share of xi^2 and eta^2
                zb[0, 0] = const
                zb[0, 3] = const
                zb[0, 4] = const
                _accumulate(W, j, dx, dy, rates, zb, 0, eb, 0, T, 1, ET, 1)
                _accumulate(W, j, dx, dy, rates, zb, 0, eb, 0, T, 0, ET, 0)
        while not fail:
            for c in range(7):
                T[0, c] = T[1, c]
            for c in range(4):
                ET[0, c] = ET[1, c]
            for e in range(npc):
                for c in range(7):
                    T[0, c] += PC[e, c]
                for c in range(4):
                    ET[0, c] += PE[e, c]
            msc = max(T[0, 0], _TINY)
            s0 = msc
            s1 = msc * Ri
            s3 = max(T[0, 3], _TINY * r2)
            worst = max(ET[0, 0] / s0, ET[0, 1] / s1, ET[0, 2] / s1, ET[0, 3] / s3)
            if not worst > tol or npc >= MAX_PIECES_PER_CELL:
                break
            thr = tol / (2.0 * npc)
            n0 = npc
            nt = 0
            for e in range(n0):
                pe = max(PE[e, 0] / s0, PE[e, 1] / s1, PE[e, 2] / s1, PE[e, 3] / s3)
                if not pe > thr or npc >= MAX_PIECES_PER_CELL:
                    continue
                if npc == cap:
                    fail = True
                    break
                x0 = PZ[e, 0]
                y0 = PZ[e, 1]
                x1 = PZ[e, 2]
                y1 = PZ[e, 3]
                xm = 0.5 * (x0 + x1)
                ym = 0.5 * (y0 + y1)
                PJ[npc] = PJ[e]
                PT[npc] = PT[e]
                PA[npc] = PA[e]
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
            if fail:
                break
            _eval_pieces(W, PJ, PT, PZ, todo, nt, PW, PX, xs, ys, ea, rr, nf, bits, fv)
            for r in range(nt):
                _cell_piece(W, PJ, PW, PX, td, rates, PC, PE, todo[r])
        if fail:  # the cell starts again once the caller made room
            for r in range(nrq):
                slot[req_s[r]] = -1
            return 1
        raw[i, 0] = T[0, 0]
        raw[i, 1] = T[0, 1]
        raw[i, 2] = T[0, 2]
        raw[i, 3] = T[0, 3]
        raw[i, 4] = T[0, 3]
        raw[i, 5] = -2.0 * T[0, 1]
        raw[i, 6] = -2.0 * T[0, 2]
        if rates:
            raw[i, 7] = T[0, 4]
            raw[i, 8] = T[0, 5]
            raw[i, 9] = T[0, 6]
        for c in range(4):
            cell_err[i, c] = ET[0, c]
        if nrq > 0:
            if state[1] + npc > qcap:
                for r in range(nrq):
                    slot[req_s[r]] = -1
                return state[1] + npc
            state[1] = _store(o, m, W, npc, nrq, PJ, PA, PZ, PW, PX, req_s, req_f, req_c, slot,
                              qs, qe, qf, state[1], QZ, QW, QX)  # fmt: skip
        state[0] = i + 1
    return 0


@njit(cache=True, error_model="numpy")
def gauss_cells_shared(points, vertices, offsets, form, rates, tol, raw, err, share):
    """:func:`quad_cells` of cells without labels; with ``share``, an edge that two cells
    have in common (:func:`edge_twins`) is integrated once per term, by the first of them:
    its pieces (whitened moments about the term's mean, which do not depend on the cell)
    serve the other with the opposite sign and are refined further there if its tolerance
    asks for it. Without ``share`` every cell integrates all its edges."""
    nv = offsets[points.shape[0]]
    share = share and form.shape[0] * nv <= _SHARE_MAX
    twin = edge_twins(vertices, offsets) if share else np.zeros(0, dtype=np.int64)
    return _gauss_cells(points, vertices, offsets, form, rates, tol, raw, err, share, twin)


@njit(cache=True, error_model="numpy")
def _gauss_cells(points, vertices, offsets, form, rates, tol, raw, err, share, twin):
    """:func:`gauss_cells_shared` with the twins given (``twin`` (V,) when ``share``)."""
    n = points.shape[0]
    W, _ = whiten(form)
    m = W.shape[0]
    nv = offsets[n]
    ns = nv * m if share else 0
    qs = np.full(ns, -1, dtype=np.int64)  # per (edge, term): its pieces in the pool, flag
    qe = np.zeros(ns, dtype=np.int64)
    qf = np.zeros(ns)
    qcap = 64
    QZ = np.empty((qcap, 4))
    QW = np.empty((qcap, 6))
    QX = np.empty((qcap, 5))
    cap = 64
    PJ = np.empty(cap, dtype=np.int64)  # piece: term, flag (see _piece), edge, ends (whitened)
    PT = np.empty(cap)
    PA = np.empty(cap, dtype=np.int64)
    PZ = np.empty((cap, 4))
    PW = np.empty((cap, 6))  # whitened moments and estimates
    PX = np.empty((cap, 5))
    PC = np.empty((cap, 7))  # the same about the cell's point
    PE = np.empty((cap, 4))
    todo = np.empty(cap, dtype=np.int64)
    kmax = 4
    for i in range(n):
        kmax = max(kmax, offsets[i + 1] - offsets[i])
    zx = np.empty(kmax)
    zy = np.empty(kmax)
    ub = np.empty(m)
    order = np.empty(m, dtype=np.int64)
    td = np.empty((m, 5))  # per term: tail t (rank 1), dx, dy, inside, boundary distance^2
    req_s = np.empty(kmax * m, dtype=np.int64)  # (edge, term) slots to keep for a twin
    req_f = np.empty(kmax * m)
    req_c = np.empty(kmax * m, dtype=np.int64)
    slot = np.full(kmax * m if share else 0, -1, dtype=np.int64)
    nreq = np.zeros(1, dtype=np.int64)  # slots of the current cell
    cell_err = np.zeros((n, 4))
    R = np.zeros(n)
    T = np.zeros((2, 7))  # the cell's sums (row 0) and their part from the angles (row 1)
    ET = np.zeros((2, 4))  # their estimates
    xs = np.empty(15 * _CHUNK)
    ys = np.empty(15 * _CHUNK)
    ea = np.empty(15 * _CHUNK)
    rr = np.empty(15 * _CHUNK)
    nf = np.empty(15 * _CHUNK)
    bits = np.empty(15 * _CHUNK, dtype=np.int64)
    fv = np.empty((15, 6))
    zb = np.zeros((1, 6))
    eb = np.zeros((1, 5))
    state = np.zeros(2, dtype=np.int64)  # next cell, end of the pool
    while state[0] < n:
        need = _cells(
            points, vertices, offsets, W, rates, tol, share, twin, qs, qe, qf, QZ, QW, QX,
            PJ, PT, PA, PZ, PW, PX, PC, PE, todo, zx, zy, ub, order, td, req_s, req_f, req_c,
            slot, nreq, T, ET, xs, ys, ea, rr, nf, bits, fv, zb, eb, raw, cell_err, R, state,
        )  # fmt: skip
        if need == 1:  # the cell state[0] needs more room for its pieces: again
            cap *= 2
            PJ, PT, PA, PZ, PW, PX, PC, PE, todo = _grow(
                PJ, PT, PA, PZ, PW, PX, PC, PE, todo, 0, cap
            )
        elif need > 1:  # or the pool for its shared pieces
            qcap = max(2 * qcap, need)
            QZ, QW, QX = _grow_pool(QZ, QW, QX, state[1], qcap)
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
