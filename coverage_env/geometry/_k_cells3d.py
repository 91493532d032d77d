"""Cells of the 3-D engine: a convex polyhedron clipped by bisector planes (numba, cached).

A working cell is a list of vertices (relative to its generator p_i) and a list of faces,
each a cycle of vertex indices counter-clockwise seen from outside, with the label of the
plane it lies on (``-1 - f`` for face f of Q, j for the bisector of p_j) and that plane's
outward unit normal. :func:`_clip3` cuts it by one plane; :func:`cells3d` computes every
cell: candidates from a bucket grid in cubic shells around p_i, each shell nearest first,
until no unvisited generator is nearer than twice the cell radius max ||v - p_i|| (no
farther generator can cut the cell), then the cell's closed-form uniform moments about
p_i by the tetrahedral fan from p_i, its face areas and its radius. :func:`meb3` is the
minimum enclosing ball of a point set (Welzl's algorithm).
"""

from __future__ import annotations

import numpy as np
from numba import njit

ST_OK = 0
ST_OVERFLOW = 1  # a working buffer (vertices, faces, face degree) is too small
ST_OUT = 2  # the flat outputs are too small
ST_EMPTY = 3  # _clip3: the plane leaves nothing of the cell


@njit(cache=True, error_model="numpy")
def _clip3(VX, FV, FD, FL, FN, cur, nv, nf, ux, uy, uz, h, lab, eps, S, MAP, CA, CB, CI, GA, GB):
    """Cut the cell in buffer ``cur`` by {x : x . u <= h} (u a unit vector); the new face
    gets label ``lab``. Returns (nv, nf, buffer, status): status ST_OVERFLOW when a buffer
    is too small, ST_EMPTY when nothing of the cell is left beyond rounding.

    Vertices within ``eps`` of the plane stay. Each face keeps its vertices inside, with a
    new vertex where an edge crosses the plane; where a face skips cut-off vertices, the
    edge that closes the gap (from the last point before it to the first after) is an edge
    of the new face, traversed the other way. The new face is those edges chained: its
    edges are exactly the reverses of edges of the other faces, so the cell stays a closed
    surface whatever the rounding (no ordering by angle, which slivers defeat)."""
    vx0 = VX[cur]
    smax = -np.inf
    smin = np.inf
    for a in range(nv):
        s = vx0[a, 0] * ux + vx0[a, 1] * uy + vx0[a, 2] * uz - h
        S[a] = s
        if s > smax:
            smax = s
        if s < smin:
            smin = s
    if smax <= eps:
        return nv, nf, cur, ST_OK
    if smin >= -eps:
        return 0, 0, cur, ST_EMPTY
    nxt = 1 - cur
    vx1 = VX[nxt]
    fv0 = FV[cur]
    fv1 = FV[nxt]
    fd0 = FD[cur]
    fd1 = FD[nxt]
    fl0 = FL[cur]
    fl1 = FL[nxt]
    fnm0 = FN[cur]
    fnm1 = FN[nxt]
    maxv = VX.shape[1]
    maxf = FV.shape[1]
    maxd = FV.shape[2]
    ng_cap = GA.shape[0]
    m = 0
    for a in range(nv):
        if S[a] <= eps:
            MAP[a] = m
            vx1[m, 0] = vx0[a, 0]
            vx1[m, 1] = vx0[a, 1]
            vx1[m, 2] = vx0[a, 2]
            m += 1
        else:
            MAP[a] = -1
    ncut = 0
    ng = 0
    g = 0
    coplanar = False
    for f in range(nf):
        d = fd0[f]
        e0 = -1
        for e in range(d):  # start the walk at a vertex that stays
            if S[fv0[f, e]] <= eps:
                e0 = e
                break
        if e0 < 0:
            continue  # the whole face is cut off
        if g >= maxf:
            return nv, nf, cur, ST_OVERFLOW
        k = 0
        allon = True
        gap = False
        for r in range(d):
            e = e0 + r
            if e >= d:
                e -= d
            a = fv0[f, e]
            b = fv0[f, e + 1 if e + 1 < d else 0]
            sa = S[a]
            sb = S[b]
            if sa <= eps:
                if k >= maxd:
                    return nv, nf, cur, ST_OVERFLOW
                fv1[g, k] = MAP[a]
                if gap:
                    if ng >= ng_cap:
                        return nv, nf, cur, ST_OVERFLOW
                    GA[ng] = MAP[a]
                    GB[ng] = fv1[g, k - 1]
                    ng += 1
                    gap = False
                k += 1
                if sa < -eps:
                    allon = False
            else:
                allon = False
                gap = True
            if (sa < -eps and sb > eps) or (sa > eps and sb < -eps):
                lo = min(a, b)
                hi = max(a, b)
                idx = -1
                for c in range(ncut):
                    if CA[c] == lo and CB[c] == hi:
                        idx = CI[c]
                        break
                if idx < 0:
                    if m >= maxv or ncut >= maxv:
                        return nv, nf, cur, ST_OVERFLOW
                    ia = a if sa < 0 else b  # from the inner end
                    ib = b if sa < 0 else a
                    si = S[ia]
                    t = si / (si - S[ib])
                    for q in range(3):
                        vx1[m, q] = vx0[ia, q] + t * (vx0[ib, q] - vx0[ia, q])
                    CA[ncut] = lo
                    CB[ncut] = hi
                    CI[ncut] = m
                    ncut += 1
                    idx = m
                    m += 1
                if k >= maxd:
                    return nv, nf, cur, ST_OVERFLOW
                fv1[g, k] = idx
                if gap:
                    if ng >= ng_cap:
                        return nv, nf, cur, ST_OVERFLOW
                    GA[ng] = idx
                    GB[ng] = fv1[g, k - 1]
                    ng += 1
                    gap = False
                k += 1
        if gap:  # cut-off vertices at the end of the walk: the gap closes at its start
            if ng >= ng_cap:
                return nv, nf, cur, ST_OVERFLOW
            GA[ng] = fv1[g, 0]
            GB[ng] = fv1[g, k - 1]
            ng += 1
        if k >= 3:
            fd1[g] = k
            fl1[g] = fl0[f]
            fnm1[g, 0] = fnm0[f, 0]
            fnm1[g, 1] = fnm0[f, 1]
            fnm1[g, 2] = fnm0[f, 2]
            g += 1
            # a face on the plane itself (not merely a sliver within eps of it) already is
            # the new face
            if allon and fnm0[f, 0] * ux + fnm0[f, 1] * uy + fnm0[f, 2] * uz > 1.0 - 1e-9:
                coplanar = True
    # the new face: chain its edges GA[c] -> GB[c] (each gap edge reversed); rounding can
    # leave more than one loop, each becomes a face on the plane
    if not coplanar and ng >= 3:
        if ng > maxd:
            return nv, nf, cur, ST_OVERFLOW
        for c0 in range(ng):
            if GA[c0] < 0:
                continue
            if g >= maxf:
                return nv, nf, cur, ST_OVERFLOW
            c = c0
            start = GA[c0]
            k = 0
            while True:
                fv1[g, k] = GA[c]
                k += 1
                to = GB[c]
                GA[c] = -1  # used
                if to == start:
                    break
                c = -1
                for q in range(ng):
                    if GA[q] == to:
                        c = q
                        break
                if c < 0:
                    break
            if k >= 3:
                fd1[g] = k
                fl1[g] = lab
                fnm1[g, 0] = ux
                fnm1[g, 1] = uy
                fnm1[g, 2] = uz
                g += 1
    if g < 4:
        return 0, 0, nxt, ST_EMPTY
    return m, g, nxt, ST_OK


@njit(cache=True, error_model="numpy")
def _grid(P, n):
    """A uniform bucket grid over the points' bounding box, about 2 points per bucket:
    (lo (3,), h (3,), dims (3,), start (B + 1,), order (n,), bucket of each point (n, 3))."""
    lo = np.empty(3)
    hi = np.empty(3)
    for q in range(3):
        lo[q] = P[0, q]
        hi[q] = P[0, q]
    for i in range(n):
        for q in range(3):
            lo[q] = min(lo[q], P[i, q])
            hi[q] = max(hi[q], P[i, q])
    ext = hi - lo
    emax = max(ext[0], max(ext[1], ext[2]))
    target = max(1.0, n / 2.0)
    dims = np.ones(3, dtype=np.int64)
    hb = np.empty(3)
    if emax > 0:
        e = np.maximum(ext, 1e-9 * emax)
        h = (e[0] * e[1] * e[2] / target) ** (1.0 / 3.0)
        for _ in range(200):
            tot = 1.0
            for q in range(3):
                tot *= max(1.0, np.ceil(ext[q] / h))
            if tot <= 2.0 * target:
                break
            h *= 1.25
        for q in range(3):
            dims[q] = min(256, max(1, int(np.ceil(ext[q] / h))))
    for q in range(3):
        hb[q] = ext[q] / dims[q] if ext[q] > 0 else 1.0
    nb = dims[0] * dims[1] * dims[2]
    B = np.empty((n, 3), dtype=np.int64)
    cnt = np.zeros(nb + 1, dtype=np.int64)
    for i in range(n):
        for q in range(3):
            b = int((P[i, q] - lo[q]) / hb[q]) if ext[q] > 0 else 0
            B[i, q] = min(max(b, 0), dims[q] - 1)
        cnt[B[i, 0] + dims[0] * (B[i, 1] + dims[1] * B[i, 2]) + 1] += 1
    for b in range(nb):
        cnt[b + 1] += cnt[b]
    fill = cnt[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        b = B[i, 0] + dims[0] * (B[i, 1] + dims[1] * B[i, 2])
        order[fill[b]] = i
        fill[b] += 1
    return lo, hb, dims, cnt, order, B


@njit(cache=True, error_model="numpy")
def _owners(P, hb, dims, start, order, B, ctol):
    """False for each point within ctol of one of lower index (from the buckets within
    ctol of its own)."""
    n = P.shape[0]
    own = np.ones(n, dtype=np.bool_)
    rr = np.empty(3, dtype=np.int64)
    for q in range(3):
        rr[q] = min(dims[q] - 1, int(np.ceil(ctol / hb[q])))
    c2 = ctol * ctol
    for i in range(n):
        for z in range(max(0, B[i, 2] - rr[2]), min(dims[2], B[i, 2] + rr[2] + 1)):
            for y in range(max(0, B[i, 1] - rr[1]), min(dims[1], B[i, 1] + rr[1] + 1)):
                for x in range(max(0, B[i, 0] - rr[0]), min(dims[0], B[i, 0] + rr[0] + 1)):
                    b = x + dims[0] * (y + dims[1] * z)
                    for s in range(start[b], start[b + 1]):
                        j = order[s]
                        if j < i:
                            d2 = (
                                (P[j, 0] - P[i, 0]) ** 2
                                + (P[j, 1] - P[i, 1]) ** 2
                                + (P[j, 2] - P[i, 2]) ** 2
                            )
                            if d2 <= c2:
                                own[i] = False
    return own


@njit(cache=True, error_model="numpy")
def _cell_moments(VX, FV, FD, cur, nf):
    """Volume, first moments and int ||q||^2 of the cell about its generator (the
    tetrahedral fan from p_i: for a tetrahedron (0, a, b, c), int q = vol (a + b + c) / 4,
    int ||q||^2 = vol (|a|^2 + |b|^2 + |c|^2 + |a + b + c|^2) / 20)."""
    vol = 0.0
    fx = 0.0
    fy = 0.0
    fz = 0.0
    s2 = 0.0
    for f in range(nf):
        d = FD[cur, f]
        a = FV[cur, f, 0]
        ax, ay, az = VX[cur, a, 0], VX[cur, a, 1], VX[cur, a, 2]
        for e in range(1, d - 1):
            b = FV[cur, f, e]
            c = FV[cur, f, e + 1]
            bx, by, bz = VX[cur, b, 0], VX[cur, b, 1], VX[cur, b, 2]
            cx, cy, cz = VX[cur, c, 0], VX[cur, c, 1], VX[cur, c, 2]
            det = (
                ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
            ) / 6.0
            sx = ax + bx + cx
            sy = ay + by + cy
            sz = az + bz + cz
            vol += det
            fx += det * sx
            fy += det * sy
            fz += det * sz
            s2 += det * (
                ax * ax + ay * ay + az * az + bx * bx + by * by + bz * bz
                + cx * cx + cy * cy + cz * cz + sx * sx + sy * sy + sz * sz
            )  # fmt: skip
    return vol, fx / 4.0, fy / 4.0, fz / 4.0, s2 / 20.0


@njit(cache=True, error_model="numpy")
def cells3d(P, DV, DFV, DFD, DN, DB, diam, vslack, maxv, maxf, maxd, cap_v, cap_f, cap_fv):
    """Every bounded Voronoi cell of the points P (n, 3) in the polyhedron with vertices DV,
    faces DFV / DFD (padded cycles, degrees), outward normals DN and offsets DB (all about
    one local origin, as P). A generator within 1e-9 diam of one of lower index repeats it
    (it gets an empty cell and cuts no other cell). A point farther than ``vslack``
    outside a face of Q, or not finite, is returned as ``bad``.

    Returns (status, bad, VO, OV, FO, FVO, FVI, FLAB, FA, MOM, RAD): cell i's vertices
    (relative to p_i) are OV[VO[i]:VO[i+1]], its faces FO[i] .. FO[i+1] (face g's vertex
    indices, local to the cell, FVI[FVO[g]:FVO[g+1]], its label FLAB[g] (j >= 0: the
    bisector of p_j; -1 - f: face f of Q) and area FA[g]); MOM (n, 5) volume, first moments
    and int ||q - p_i||^2 of the cell; RAD (n,) max ||v - p_i||. status ST_OVERFLOW (grow
    maxv / maxf / maxd) or ST_OUT (grow the caps) asks for a retry; bad >= 0 names a point
    outside Q."""
    n = P.shape[0]
    nfd = DFV.shape[0]
    VO = np.zeros(n + 1, dtype=np.int64)
    FO = np.zeros(n + 1, dtype=np.int64)
    OV = np.empty((cap_v, 3))
    FVO = np.zeros(cap_f + 1, dtype=np.int64)
    FVI = np.empty(cap_fv, dtype=np.int64)
    FLAB = np.empty(cap_f, dtype=np.int64)
    FA = np.empty(cap_f)
    MOM = np.zeros((n, 5))
    RAD = np.zeros(n)
    VX = np.empty((2, maxv, 3))
    FV = np.empty((2, maxf, maxd), dtype=np.int64)
    FD = np.empty((2, maxf), dtype=np.int64)
    FL = np.empty((2, maxf), dtype=np.int64)
    FN = np.empty((2, maxf, 3))
    S = np.empty(maxv)
    MAP = np.empty(maxv, dtype=np.int64)
    CA = np.empty(maxv, dtype=np.int64)
    CB = np.empty(maxv, dtype=np.int64)
    CI = np.empty(maxv, dtype=np.int64)
    GA = np.empty(maxf, dtype=np.int64)
    GB = np.empty(maxf, dtype=np.int64)
    USED = np.empty(maxv, dtype=np.int64)
    CJ = np.empty(n, dtype=np.int64)
    CDv = np.empty(n)
    eps = 1e-13 * diam
    ctol = 1e-9 * diam
    if DV.shape[0] > maxv or nfd > maxf or DFV.shape[1] > maxd:
        return ST_OVERFLOW, -1, VO, OV, FO, FVO, FVI, FLAB, FA, MOM, RAD
    lo, hb, dims, start, order, B = _grid(P, n)
    OWN = _owners(P, hb, dims, start, order, B, ctol)
    nv_out = 0
    nf_out = 0
    nfv_out = 0
    for i in range(n):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        for f in range(nfd):
            if px * DN[f, 0] + py * DN[f, 1] + pz * DN[f, 2] - DB[f] > vslack or not (
                np.isfinite(px) and np.isfinite(py) and np.isfinite(pz)
            ):
                return ST_OK, i, VO, OV, FO, FVO, FVI, FLAB, FA, MOM, RAD
        cur = 0
        nv = DV.shape[0]
        for a in range(nv):
            VX[0, a, 0] = DV[a, 0] - px
            VX[0, a, 1] = DV[a, 1] - py
            VX[0, a, 2] = DV[a, 2] - pz
        nf = nfd
        R2 = 0.0
        for a in range(nv):
            R2 = max(R2, VX[0, a, 0] ** 2 + VX[0, a, 1] ** 2 + VX[0, a, 2] ** 2)
        for f in range(nf):
            FD[0, f] = DFD[f]
            FL[0, f] = -1 - f
            for q in range(3):
                FN[0, f, q] = DN[f, q]
            for e in range(DFD[f]):
                FV[0, f, e] = DFV[f, e]
        empty = not OWN[i]
        bx, by, bz = B[i, 0], B[i, 1], B[i, 2]
        rmax = max(dims[0], max(dims[1], dims[2]))
        for r in range(0 if empty else rmax + 1):
            # gather the shell at Chebyshev distance r
            nc = 0
            for dz in range(-r, r + 1):
                z = bz + dz
                if z < 0 or z >= dims[2]:
                    continue
                for dy in range(-r, r + 1):
                    y = by + dy
                    if y < 0 or y >= dims[1]:
                        continue
                    face = abs(dz) == r or abs(dy) == r
                    step = 1 if face or r == 0 else 2 * r
                    for dx in range(-r, r + 1, step):
                        x = bx + dx
                        if x < 0 or x >= dims[0]:
                            continue
                        b = x + dims[0] * (y + dims[1] * z)
                        for s in range(start[b], start[b + 1]):
                            j = order[s]
                            if j == i or not OWN[j]:
                                continue
                            d2 = (P[j, 0] - px) ** 2 + (P[j, 1] - py) ** 2 + (P[j, 2] - pz) ** 2
                            if d2 >= 4.0 * R2:  # too far to cut the cell
                                continue
                            # insertion into the shell's candidates, nearest first
                            q = nc - 1
                            while q >= 0 and CDv[q] > d2:
                                CDv[q + 1] = CDv[q]
                                CJ[q + 1] = CJ[q]
                                q -= 1
                            CDv[q + 1] = d2
                            CJ[q + 1] = j
                            nc += 1
            if nc > 0:
                for c in range(nc):
                    j = CJ[c]
                    d = np.sqrt(CDv[c])
                    if d <= ctol:
                        if j < i:
                            empty = True
                            break
                        continue
                    if d * d >= 4.0 * R2:
                        break
                    ux = (P[j, 0] - px) / d
                    uy = (P[j, 1] - py) / d
                    uz = (P[j, 2] - pz) / d
                    nv, nf, cur, st = _clip3(
                        VX, FV, FD, FL, FN, cur, nv, nf, ux, uy, uz, 0.5 * d, j, eps,
                        S, MAP, CA, CB, CI, GA, GB,
                    )  # fmt: skip
                    if st == ST_OVERFLOW:
                        return ST_OVERFLOW, -1, VO, OV, FO, FVO, FVI, FLAB, FA, MOM, RAD
                    if st == ST_EMPTY:
                        empty = True
                        break
                    R2 = 0.0
                    for a in range(nv):
                        R2 = max(R2, VX[cur, a, 0] ** 2 + VX[cur, a, 1] ** 2 + VX[cur, a, 2] ** 2)
            if empty:
                break
            # the nearest unvisited generator is at least lb away
            lb = np.inf
            pc = (px, py, pz)
            bc = (bx, by, bz)
            for q in range(3):
                if bc[q] - r > 0:
                    lb = min(lb, pc[q] - (lo[q] + (bc[q] - r) * hb[q]))
                if bc[q] + r < dims[q] - 1:
                    lb = min(lb, lo[q] + (bc[q] + r + 1) * hb[q] - pc[q])
            if lb * lb >= 4.0 * R2:
                break
        if empty:
            nv = 0
            nf = 0
        # flat output of the vertices that faces use
        if nv_out + nv > cap_v or nf_out + nf > cap_f:
            return ST_OUT, -1, VO, OV, FO, FVO, FVI, FLAB, FA, MOM, RAD
        for a in range(nv):
            USED[a] = -1
        k = 0
        tot = 0
        for f in range(nf):
            tot += FD[cur, f]
            for e in range(FD[cur, f]):
                a = FV[cur, f, e]
                if USED[a] < 0:
                    USED[a] = k
                    for q in range(3):
                        OV[nv_out + k, q] = VX[cur, a, q]
                    k += 1
        if nfv_out + tot > cap_fv:
            return ST_OUT, -1, VO, OV, FO, FVO, FVI, FLAB, FA, MOM, RAD
        rr = 0.0
        for a in range(k):
            rr = max(rr, OV[nv_out + a, 0] ** 2 + OV[nv_out + a, 1] ** 2 + OV[nv_out + a, 2] ** 2)
        RAD[i] = np.sqrt(rr)
        for f in range(nf):
            d = FD[cur, f]
            FLAB[nf_out] = FL[cur, f]
            # area: half the norm of the sum of fan cross products
            a0 = FV[cur, f, 0]
            sx = 0.0
            sy = 0.0
            sz = 0.0
            for e in range(d):
                FVI[nfv_out + e] = USED[FV[cur, f, e]]
            for e in range(1, d - 1):
                b = FV[cur, f, e]
                c = FV[cur, f, e + 1]
                ex = VX[cur, b, 0] - VX[cur, a0, 0]
                ey = VX[cur, b, 1] - VX[cur, a0, 1]
                ez = VX[cur, b, 2] - VX[cur, a0, 2]
                gx = VX[cur, c, 0] - VX[cur, a0, 0]
                gy = VX[cur, c, 1] - VX[cur, a0, 1]
                gz = VX[cur, c, 2] - VX[cur, a0, 2]
                sx += ey * gz - ez * gy
                sy += ez * gx - ex * gz
                sz += ex * gy - ey * gx
            FA[nf_out] = 0.5 * np.sqrt(sx * sx + sy * sy + sz * sz)
            nfv_out += d
            nf_out += 1
            FVO[nf_out] = nfv_out
        vol, fx, fy, fz, s2 = _cell_moments(VX, FV, FD, cur, nf)
        MOM[i, 0] = vol
        MOM[i, 1] = fx
        MOM[i, 2] = fy
        MOM[i, 3] = fz
        MOM[i, 4] = s2
        nv_out += k
        VO[i + 1] = nv_out
        FO[i + 1] = nf_out
    return (
        ST_OK,
        -1,
        VO,
        OV[:nv_out],
        FO,
        FVO[: nf_out + 1],
        FVI[:nfv_out],
        FLAB[:nf_out],
        FA[:nf_out],
        MOM,
        RAD,
    )


@njit(cache=True, error_model="numpy")
def _ball_from(X, R, nr):
    """Smallest ball with the nr (1 .. 4) points X[R[:nr]] on its boundary: (cx, cy, cz,
    r^2); a degenerate support (collinear, coplanar four) gives the ball of its farthest
    pair."""
    a = R[0]
    ax, ay, az = X[a, 0], X[a, 1], X[a, 2]
    if nr == 1:
        return ax, ay, az, 0.0
    b = R[1]
    bx, by, bz = X[b, 0] - ax, X[b, 1] - ay, X[b, 2] - az
    if nr == 2:
        return ax + 0.5 * bx, ay + 0.5 * by, az + 0.5 * bz, 0.25 * (bx * bx + by * by + bz * bz)
    c = R[2]
    cx, cy, cz = X[c, 0] - ax, X[c, 1] - ay, X[c, 2] - az
    b2 = bx * bx + by * by + bz * bz
    c2 = cx * cx + cy * cy + cz * cz
    # n = b x c
    nx = by * cz - bz * cy
    ny = bz * cx - bx * cz
    nz = bx * cy - by * cx
    n2 = nx * nx + ny * ny + nz * nz
    if nr == 3:
        if n2 <= 1e-24 * b2 * c2:
            return _pair_ball(X, R, 3)
        # c_rel = (|c|^2 (n x b) + |b|^2 (c x n)) / (2 |n|^2)
        ux = c2 * (ny * bz - nz * by) + b2 * (cy * nz - cz * ny)
        uy = c2 * (nz * bx - nx * bz) + b2 * (cz * nx - cx * nz)
        uz = c2 * (nx * by - ny * bx) + b2 * (cx * ny - cy * nx)
        w = 0.5 / n2
        ux *= w
        uy *= w
        uz *= w
        return ax + ux, ay + uy, az + uz, ux * ux + uy * uy + uz * uz
    d = R[3]
    dx, dy, dz = X[d, 0] - ax, X[d, 1] - ay, X[d, 2] - az
    d2 = dx * dx + dy * dy + dz * dz
    det = dx * nx + dy * ny + dz * nz  # d . (b x c)
    if det * det <= 1e-24 * b2 * c2 * d2:
        return _pair_ball(X, R, 4)
    # c_rel = (|b|^2 (c x d) + |c|^2 (d x b) + |d|^2 (b x c)) / (2 d . (b x c))
    ux = b2 * (cy * dz - cz * dy) + c2 * (dy * bz - dz * by) + d2 * nx
    uy = b2 * (cz * dx - cx * dz) + c2 * (dz * bx - dx * bz) + d2 * ny
    uz = b2 * (cx * dy - cy * dx) + c2 * (dx * by - dy * bx) + d2 * nz
    w = 0.5 / det
    ux *= w
    uy *= w
    uz *= w
    return ax + ux, ay + uy, az + uz, ux * ux + uy * uy + uz * uz


@njit(cache=True, error_model="numpy")
def _pair_ball(X, R, nr):
    best = -1.0
    ox, oy, oz = X[R[0], 0], X[R[0], 1], X[R[0], 2]
    for p in range(nr):
        for q in range(p + 1, nr):
            u, v = R[p], R[q]
            d2 = (X[u, 0] - X[v, 0]) ** 2 + (X[u, 1] - X[v, 1]) ** 2 + (X[u, 2] - X[v, 2]) ** 2
            if d2 > best:
                best = d2
                ox = 0.5 * (X[u, 0] + X[v, 0])
                oy = 0.5 * (X[u, 1] + X[v, 1])
                oz = 0.5 * (X[u, 2] + X[v, 2])
    return ox, oy, oz, 0.25 * best


@njit(cache=True, error_model="numpy", inline="always")
def _out(X, i, cx, cy, cz, r2, slack):
    return (X[i, 0] - cx) ** 2 + (X[i, 1] - cy) ** 2 + (X[i, 2] - cz) ** 2 > r2 + slack


@njit(cache=True, error_model="numpy")
def meb3(X):
    """Minimum enclosing ball of the points X (k, 3): (centre (3,), radius). Welzl's
    algorithm in its iterative form (nested loops over support sets of up to 4 points)."""
    k = X.shape[0]
    if k == 0:
        return np.zeros(3), 0.0
    R = np.empty(4, dtype=np.int64)
    span = 0.0
    for a in range(k):
        span = max(
            span, (X[a, 0] - X[0, 0]) ** 2 + (X[a, 1] - X[0, 1]) ** 2 + (X[a, 2] - X[0, 2]) ** 2
        )
    slack = 1e-12 * span
    cx, cy, cz, r2 = X[0, 0], X[0, 1], X[0, 2], 0.0
    for i in range(1, k):
        if not _out(X, i, cx, cy, cz, r2, slack):
            continue
        R[0] = i
        cx, cy, cz, r2 = _ball_from(X, R, 1)
        for j in range(i):
            if not _out(X, j, cx, cy, cz, r2, slack):
                continue
            R[1] = j
            cx, cy, cz, r2 = _ball_from(X, R, 2)
            for m in range(j):
                if not _out(X, m, cx, cy, cz, r2, slack):
                    continue
                R[2] = m
                cx, cy, cz, r2 = _ball_from(X, R, 3)
                for q in range(m):
                    if not _out(X, q, cx, cy, cz, r2, slack):
                        continue
                    R[3] = q
                    cx, cy, cz, r2 = _ball_from(X, R, 4)
    c = np.empty(3)
    c[0] = cx
    c[1] = cy
    c[2] = cz
    return c, np.sqrt(max(r2, 0.0))


@njit(cache=True, error_model="numpy")
def meb_cells(OV, VO):
    """Minimum enclosing ball of each flat cell OV[VO[i]:VO[i+1]]: centres (n, 3) relative
    to the same origin as OV, radii (n,)."""
    n = VO.shape[0] - 1
    C = np.zeros((n, 3))
    r = np.zeros(n)
    buf = np.empty((0, 3))
    s = np.uint64(88172645463325252)
    for i in range(n):
        k = VO[i + 1] - VO[i]
        if k == 0:
            continue
        if buf.shape[0] < k:
            buf = np.empty((2 * k, 3))
        X = buf[:k]
        X[:] = OV[VO[i] : VO[i + 1]]
        # a fixed pseudo-random order (xorshift): neighbouring corners come in runs along
        # the faces, the worst order for Welzl's expected linear time
        for a in range(k - 1, 0, -1):
            s ^= s << np.uint64(13)
            s ^= s >> np.uint64(7)
            s ^= s << np.uint64(17)
            b = int(s % np.uint64(a + 1))
            for q in range(3):
                X[a, q], X[b, q] = X[b, q], X[a, q]
        c, rad = meb3(X)
        C[i] = c
        r[i] = rad
    return C, r


@njit(cache=True, error_model="numpy")
def neighbors3(P, FO, FLAB, FA, thr):
    """Voronoi neighbours from the faces' labels: the bisector faces of area above thr,
    nearest first (ties by index). Returns (index (E,), offsets (n + 1,))."""
    n = FO.shape[0] - 1
    off = np.zeros(n + 1, dtype=np.int64)
    idx = np.empty(FLAB.shape[0], dtype=np.int64)
    dist = np.empty(FLAB.shape[0])
    e = 0
    for i in range(n):
        s = e
        for g in range(FO[i], FO[i + 1]):
            j = FLAB[g]
            if j < 0 or FA[g] <= thr:
                continue
            d2 = (P[j, 0] - P[i, 0]) ** 2 + (P[j, 1] - P[i, 1]) ** 2 + (P[j, 2] - P[i, 2]) ** 2
            q = e - 1
            while q >= s and (dist[q] > d2 or (dist[q] == d2 and idx[q] > j)):
                dist[q + 1] = dist[q]
                idx[q + 1] = idx[q]
                q -= 1
            dist[q + 1] = d2
            idx[q + 1] = j
            e += 1
        off[i + 1] = e
    return idx[:e].copy(), off
