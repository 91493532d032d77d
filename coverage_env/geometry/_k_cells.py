"""Cells of the geometry engine: Q clipped by bisector half-planes (numba, cached).

:func:`_clip` computes the cells W(p_i, R_i) of eq. (5) (Voronoi cells for R = inf, power
cells with weights): candidates from a bucket grid in rings around p_i, nearest first, each
clipping the cell (:func:`_clip_by`) until no farther agent can cut it (:func:`_cut_limit`).
:func:`_clip_all` allocates the per-cell buffers (growing them on overflow) and
:func:`clip_cells` is the entry point for single-cell queries. Also the small helpers the
other kernel modules share (:func:`_sq`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry._k_layout import OK, OVERFLOW, SMALL_TEAM


@njit(cache=True, error_model="numpy", inline="always")
def _sq(x: float) -> float:
    return x * x


@njit(cache=True, error_model="numpy", inline="always")
def _cell_of(points, offsets, i):
    """(o, k, px, py): where flat cell i starts, its vertex count, and its generator."""
    o = offsets[i]
    return o, offsets[i + 1] - o, points[i, 0], points[i, 1]


@njit(cache=True, error_model="numpy")
def _clip_by(px, py, qx, qy, d, h, j, X, Y, L, S, cur, k, eps):
    """Clip the convex polygon in buffer ``cur`` of (X, Y, L) by the half-plane
    {x : (x - p) . u <= h}, u the unit vector from p = (px, py) to q = (qx, qy) (at distance
    d): h = d / 2 gives the points at least as close to p as to q, h = d / 2 + (w_p - w_q) /
    (2 d) those of smaller power distance (see :func:`_power_offset`). Edge a runs from vertex
    a to a + 1 and carries label L[cur, a]; the new edge gets label j. Returns the new vertex
    count and buffer (count -1: the buffer is too small)."""
    ux = (qx - px) / d
    uy = (qy - py) / d
    smax = -np.inf
    for a in range(k):
        s = (X[cur, a] - px) * ux + (Y[cur, a] - py) * uy - h
        S[a] = s
        if s > smax:
            smax = s
    if smax <= eps:  # nothing is cut off
        return k, cur
    nxt = 1 - cur
    cap = X.shape[1]
    m = 0
    for a in range(k):
        b = a + 1 if a + 1 < k else 0
        sa = S[a]
        sb = S[b]
        if sa <= eps:  # a is inside or on the line
            if m >= cap:
                return -1, cur
            X[nxt, m] = X[cur, a]
            Y[nxt, m] = Y[cur, a]
            if sb > eps:
                if sa < -eps:  # leave through the interior of edge a: a -> x -> ...
                    L[nxt, m] = L[cur, a]
                    m += 1
                    if m >= cap:
                        return -1, cur
                    tt = sa / (sa - sb)
                    X[nxt, m] = X[cur, a] + tt * (X[cur, b] - X[cur, a])
                    Y[nxt, m] = Y[cur, a] + tt * (Y[cur, b] - Y[cur, a])
                    L[nxt, m] = j
                else:  # a on the line, b outside: the edge from a runs along the bisector
                    L[nxt, m] = j
            else:
                L[nxt, m] = L[cur, a]
            m += 1
        elif sb < -eps:  # enter through the interior of edge a
            if m >= cap:
                return -1, cur
            tt = sa / (sa - sb)
            X[nxt, m] = X[cur, a] + tt * (X[cur, b] - X[cur, a])
            Y[nxt, m] = Y[cur, a] + tt * (Y[cur, b] - Y[cur, a])
            L[nxt, m] = L[cur, a]
            m += 1
    return m, nxt


@njit(cache=True, error_model="numpy")
def _farthest(X, Y, cur, k, px, py) -> float:
    r2 = 0.0
    for a in range(k):
        d2 = _sq(X[cur, a] - px) + _sq(Y[cur, a] - py)
        if d2 > r2:
            r2 = d2
    return np.sqrt(r2)


@njit(cache=True, error_model="numpy", inline="always")
def _cut_limit(rho, big_r, weighted, gap):
    """Distance beyond which no agent can cut the current cell (rho = max_v ||v - p_i||).

    Voronoi cells: min(R, 2 rho). Power cells (``weighted``; gap = max_j w_j - w_i, the
    max over all agents): q in the cell has ||q - p_i||^2 - w_i <= rho^2 - w_i, while an
    agent j at distance d >= rho has ||q - p_j||^2 - w_j >= (d - rho)^2 - w_j there; so j
    cannot cut the cell when (d - rho)^2 >= rho^2 + w_j - w_i, which holds for every j once
    d >= rho + sqrt(max(0, rho^2 + gap)) (equal weights: 2 rho). Returns that bound, capped
    by R."""
    if not weighted:
        return min(big_r, 2.0 * rho)
    return min(big_r, rho + np.sqrt(max(0.0, rho * rho + gap)))


@njit(cache=True, error_model="numpy", inline="always")
def _power_offset(d, wi, wj):
    """h of the power bisector {x : (x - p_i) . u <= h} of p_i and p_j (distance d, weights
    w_i, w_j): ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j  <=>  (q - p_i) . u <= d / 2 +
    (w_i - w_j) / (2 d)."""
    return 0.5 * d + 0.5 * (wi - wj) / d


@njit(cache=True, error_model="numpy", inline="always")
def _beats(k, j, weighted, weights):
    """Of two coincident generators, whether k owns the cell rather than j: the lower index
    for Voronoi cells; for power cells the larger weight (its power distance is smaller
    everywhere), ties to the lower index."""
    if not weighted:
        return k < j
    return weights[k] > weights[j] or (weights[k] == weights[j] and k < j)


@njit(cache=True, error_model="numpy")
def _sort_pairs(idx, dist, c):
    """Insertion sort of the first c (dist, idx) pairs by distance (short lists)."""
    for a in range(1, c):
        dj = dist[a]
        j = idx[a]
        b = a - 1
        while b >= 0 and dist[b] > dj:
            dist[b + 1] = dist[b]
            idx[b + 1] = idx[b]
            b -= 1
        dist[b + 1] = dj
        idx[b + 1] = j


@njit(cache=True, error_model="numpy")
def _gather(b, start, items, points, px, py, ring_idx, ring_d, c):
    """Append the agents of bucket b and their squared distances to p; returns the count."""
    for e in range(start[b], start[b + 1]):
        j = items[e]
        ring_idx[c] = j
        ring_d[c] = _sq(points[j, 0] - px) + _sq(points[j, 1] - py)  # squared
        c += 1
    return c


@njit(cache=True, error_model="numpy")
def _clip(
    points,  # (n, 2)
    qv,  # (kq, 2) domain vertices, CCW
    qn,  # (kq, 2) outward unit normals
    qo,  # (kq,) edge offsets
    diam,  # diameter of Q
    todo,  # (t,) agents to compute
    radius,  # sensing radius R (inf: the Voronoi cell), or r0 when adaptive
    adaptive,  # compute V_i and report R_i = r0 2^m, the first with R_i >= 2 max ||v - p_i||
    cell_x,  # (n, cap) out: vertex x per cell
    cell_y,  # (n, cap) out
    cell_lab,  # (n, cap) out: label of edge v_k -> v_k+1 (j >= 0 agent, -1 - e domain edge e)
    cell_cnt,  # (n,) out: vertex counts
    radius_used,  # (n,) out
    status,  # (n,) out: OK / OVERFLOW
    weights,  # (n,) power weights w_i, or (0,): Voronoi cells
):
    """Cells W(p_i, R_i) of eq. (5) for the agents in ``todo``.

    Candidates come from a uniform bucket grid, visited in square rings around p_i's
    bucket (each ring sorted by distance). A candidate at distance d cuts the cell only if
    d <= 2 rho (rho = current max_v ||v - p_i||) and d <= R_i; the sweep stops once every
    unvisited agent is farther than min(R_i, 2 rho), so the cell is exact. Teams of up to
    ``SMALL_TEAM`` agents get a grid of one bucket: ring 0 is the whole team, every other
    agent a candidate in order of distance (ties by index), and the sweep ends after it.

    With ``weights`` (n,) the cells are power cells: clipped by the power bisectors
    (:func:`_power_offset`), the bound 2 rho replaced by :func:`_cut_limit`'s; a cell
    clipped away entirely is empty (no vertices). Coincident generators: the largest
    weight owns the cell (:func:`_beats`).

    Returns -1 when every point is finite and inside Q, else the first bad index.
    """
    n = points.shape[0]
    kq = qv.shape[0]
    cap = cell_x.shape[1]
    # the domain's tolerance (ConvexPolygon.validate_points) plus the rounding of absolute
    # edge offsets: n . q - o loses a few eps |q| to cancellation far from the origin
    big = 0.0
    for e in range(kq):
        big = max(big, abs(qv[e, 0]), abs(qv[e, 1]))
    vtol = 1e-9 * diam + 32.0 * 2.220446049250313e-16 * big
    for i in range(n):
        x = points[i, 0]
        y = points[i, 1]
        if not (np.isfinite(x) and np.isfinite(y)):
            return i
        for e in range(kq):
            if x * qn[e, 0] + y * qn[e, 1] - qo[e] > vtol:
                return i
    ctol = 1e-9 * diam  # COINCIDENT_TOL of the reference
    eps = 1e-14 * diam
    weighted = weights.shape[0] > 0
    wmax = -np.inf
    for j in range(weights.shape[0]):
        wmax = max(wmax, weights[j])
    small = n <= SMALL_TEAM
    # bucket grid over the bounding box of Q, about two agents per bucket (one bucket for a
    # small team)
    xmin = qv[0, 0]
    xmax = qv[0, 0]
    ymin = qv[0, 1]
    ymax = qv[0, 1]
    for e in range(kq):
        xmin = min(xmin, qv[e, 0])
        xmax = max(xmax, qv[e, 0])
        ymin = min(ymin, qv[e, 1])
        ymax = max(ymax, qv[e, 1])
    w = max(xmax - xmin, 1e-300)
    hgt = max(ymax - ymin, 1e-300)
    gx = 1
    gy = 1
    if not small:
        hb = np.sqrt(2.0 * w * hgt / n)
        gx = max(1, min(int(w / hb) + 1, 4096))
        gy = max(1, min(int(hgt / hb) + 1, 4096))
    hx = w / gx
    hy = hgt / gy
    # agents by bucket, in index order within each (a counting sort)
    bucket = np.zeros(n, dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    if small:
        start[1] = n
        items = np.arange(n)
    else:
        for j in range(n):
            bx = min(max(int((points[j, 0] - xmin) / hx), 0), gx - 1)
            by = min(max(int((points[j, 1] - ymin) / hy), 0), gy - 1)
            bucket[j] = by * gx + bx
            start[bucket[j] + 1] += 1
        for b in range(gx * gy):
            start[b + 1] += start[b]
        fill = start[:-1].copy()
        items = np.empty(n, dtype=np.int64)
        for j in range(n):
            items[fill[bucket[j]]] = j
            fill[bucket[j]] += 1
    # coincident generators (closer than ctol): the lowest index owns the cell, the others
    # get none and cut no other cell (their owner's bisector is theirs)
    owner = np.ones(n, dtype=np.bool_)
    ctol2 = ctol * ctol
    for j in range(n):
        bx0 = bucket[j] % gx
        by0 = bucket[j] // gx
        for by in range(max(0, by0 - 1), min(gy - 1, by0 + 1) + 1):
            for bx in range(max(0, bx0 - 1), min(gx - 1, bx0 + 1) + 1):
                b = by * gx + bx
                for e in range(start[b], start[b + 1]):
                    k = items[e]
                    if not weighted and k >= j:  # only lower indices beat j (items ascend)
                        break
                    if (
                        k != j
                        and _beats(k, j, weighted, weights)
                        and _sq(points[k, 0] - points[j, 0]) + _sq(points[k, 1] - points[j, 1])
                        <= ctol2
                    ):
                        owner[j] = False
    X = np.empty((2, cap))
    Y = np.empty((2, cap))
    L = np.empty((2, cap), dtype=np.int64)
    S = np.empty(cap)
    ring_idx = np.empty(n, dtype=np.int64)
    ring_d = np.empty(n)
    for ti in range(todo.shape[0]):
        i = todo[ti]
        px = points[i, 0]
        py = points[i, 1]
        big_r = np.inf if adaptive else radius
        cur = np.int64(0)
        k = kq
        for a in range(kq):
            X[0, a] = qv[a, 0]
            Y[0, a] = qv[a, 1]
            L[0, a] = -1 - a
        rho = _farthest(X, Y, cur, k, px, py)
        st = OK
        empty = not owner[i]
        if empty:
            rho = 0.0
        wi = weights[i] if weighted else 0.0
        gap = wmax - wi
        bx0 = bucket[i] % gx
        by0 = bucket[i] // gx
        r = 0
        while not empty:
            c = np.int64(0)
            if small:  # one ring, the whole team: the other owners, straight from points
                for j in range(n):
                    if j != i and owner[j]:
                        ring_idx[c] = j
                        ring_d[c] = _sq(points[j, 0] - px) + _sq(points[j, 1] - py)
                        c += 1
            else:
                # gather ring r: buckets at Chebyshev distance r from (bx0, by0)
                for by in range(max(0, by0 - r), min(gy - 1, by0 + r) + 1):
                    if by == by0 - r or by == by0 + r:
                        for bx in range(max(0, bx0 - r), min(gx - 1, bx0 + r) + 1):
                            c = _gather(
                                by * gx + bx, start, items, points, px, py, ring_idx, ring_d, c
                            )
                    else:
                        if bx0 - r >= 0:
                            c = _gather(
                                by * gx + bx0 - r, start, items, points, px, py, ring_idx, ring_d, c
                            )
                        if bx0 + r <= gx - 1:
                            c = _gather(
                                by * gx + bx0 + r, start, items, points, px, py, ring_idx, ring_d, c
                            )
            # keep only candidates that can cut the cell now (a small team: all, as its
            # one ring is the last), then sort those by distance
            kept = c
            if not small:
                lim = _cut_limit(rho, big_r, weighted, gap)
                lim2 = lim * lim
                kept = np.int64(0)
                for e in range(c):
                    if ring_d[e] <= lim2:
                        ring_idx[kept] = ring_idx[e]
                        ring_d[kept] = ring_d[e]
                        kept += 1
            _sort_pairs(ring_idx, ring_d, kept)
            for e in range(kept):
                d = np.sqrt(ring_d[e])
                if d > _cut_limit(rho, big_r, weighted, gap):
                    break
                j = ring_idx[e]
                if j == i:
                    continue
                if d <= ctol or not owner[j]:  # a coincident generator adds no bisector
                    continue
                h = _power_offset(d, wi, weights[j]) if weighted else 0.5 * d
                m, cur2 = _clip_by(
                    px, py, points[j, 0], points[j, 1], d, h, j, X, Y, L, S, cur, k, eps
                )
                if m < 0:
                    st = OVERFLOW
                    break
                if cur2 != cur:
                    cur = cur2
                    k = m
                    rho = _farthest(X, Y, cur, k, px, py)
                    if k == 0:  # a power cell clipped away: empty
                        empty = True
                        break
            if empty or st != OK or small:
                break
            # every agent outside the visited block is at least `reach` away
            reach = np.inf
            if bx0 - r > 0:
                reach = min(reach, px - (xmin + (bx0 - r) * hx))
            if bx0 + r < gx - 1:
                reach = min(reach, xmin + (bx0 + r + 1) * hx - px)
            if by0 - r > 0:
                reach = min(reach, py - (ymin + (by0 - r) * hy))
            if by0 + r < gy - 1:
                reach = min(reach, ymin + (by0 + r + 1) * hy - py)
            if reach >= _cut_limit(rho, big_r, weighted, gap):
                break
            r += 1
        _store_cell(i, st, empty, adaptive, radius, rho, X, Y, L, cur, k, eps,
                    cell_x, cell_y, cell_lab, cell_cnt, radius_used, status)  # fmt: skip
    return -1


@njit(cache=True, error_model="numpy")
def _store_cell(
    i, st, empty, adaptive, radius, rho, X, Y, L, cur, k, eps, cell_x, cell_y, cell_lab,
    cell_cnt, radius_used, status,
):  # fmt: skip
    """Write cell i (buffer ``cur`` of X, Y, L, k vertices) into the outputs of _clip,
    dropping consecutive near-duplicate vertices (the later edge label is kept)."""
    status[i] = st
    if adaptive:
        rr = radius
        while rr < 2.0 * rho:
            rr *= 2.0
        radius_used[i] = rr
    else:
        radius_used[i] = radius
    if empty:
        cell_cnt[i] = 0
        return
    m = 0
    dtol2 = _sq(4.0 * eps)
    for a in range(k):
        if m > 0 and _sq(X[cur, a] - cell_x[i, m - 1]) + _sq(Y[cur, a] - cell_y[i, m - 1]) <= dtol2:
            cell_lab[i, m - 1] = L[cur, a]
            continue
        cell_x[i, m] = X[cur, a]
        cell_y[i, m] = Y[cur, a]
        cell_lab[i, m] = L[cur, a]
        m += 1
    if (
        m > 1
        and _sq(cell_x[i, 0] - cell_x[i, m - 1]) + _sq(cell_y[i, 0] - cell_y[i, m - 1]) <= dtol2
    ):
        m -= 1
    cell_cnt[i] = m


@njit(cache=True, error_model="numpy", inline="always")
def _cell_buffers(n, cap):
    """Output buffers of :func:`_clip` for n cells of up to ``cap`` vertices: vertex x, y,
    edge labels (n, cap), vertex counts, radii used and status codes (n,)."""
    return (np.empty((n, cap)), np.empty((n, cap)), np.empty((n, cap), dtype=np.int64),
            np.zeros(n, dtype=np.int64), np.empty(n), np.zeros(n, dtype=np.int64))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _clip_all(points, qv, qn, qo, diam, todo, radius, adaptive, weights):
    """Allocate the cell buffers and run :func:`_clip` (``weights`` (n,): power cells; (0,):
    Voronoi cells), growing the buffers on overflow.

    Returns (bad, cell_x, cell_y, cell_lab, cell_cnt, radius_used); bad >= 0 is the index of
    the first point that is not finite or lies outside Q (then nothing else is computed)."""
    n = points.shape[0]
    cap = qv.shape[0] + 24
    while True:
        cell_x, cell_y, cell_lab, cell_cnt, used, status = _cell_buffers(n, cap)
        bad = _clip(points, qv, qn, qo, diam, todo, radius, adaptive,
                    cell_x, cell_y, cell_lab, cell_cnt, used, status, weights)  # fmt: skip
        if bad >= 0 or status.max() == OK or cap >= qv.shape[0] + n + 4:
            return bad, cell_x, cell_y, cell_lab, cell_cnt, used
        cap = qv.shape[0] + n + 4  # each clip adds at most one vertex


@njit(cache=True, error_model="numpy")
def clip_cells(points, qv, qn, qo, diam, todo, radius, adaptive):
    """Cells of the agents in ``todo`` (see :func:`_clip`); entry point for single cells."""
    return _clip_all(points, qv, qn, qo, diam, todo, radius, adaptive, np.zeros(0))
