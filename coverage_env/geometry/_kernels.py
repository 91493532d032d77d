"""Compiled kernels of the geometry engine (numba, cached on disk, compiled on first use).

The main entry points, kept few because each costs a cold compile of a few seconds:

- :func:`cells_and_integrals`: a whole partition short of the density: the cells
  W(p_i, R) of eq. (5) (Q clipped by bisector half-planes of candidate neighbours in
  order of distance), Voronoi neighbours, minimum enclosing circles, the covering
  radius, and either the closed-form uniform integrals or the quadrature nodes;
- :func:`clip_cells`: the cells of a chosen subset of agents (single-cell queries);
- :func:`power_cells`: power (weighted) cells, neighbours, MEC and fan roots, no integrals
  (:func:`power_moments` carries the integrals about the roots to the generators);
- :func:`integrate_cells`: closed-form moments or quadrature nodes of given cells;
- :func:`reduce_nodes`: the integrals from density values on the nodes;
- :func:`mec`: the minimum enclosing circle of a point set (Welzl).

Nothing here is imported by ``coverage_env`` at import time; numba compiles (or
loads from its cache) on the first call.

Compile time: numba specialises a compiled callee on the *literal* type of a constant
argument (``False``, or a counter still at ``0`` when the call is first typed), so one
constant at a call site compiles a second copy of the callee's whole call tree. Call sites
here pass variables instead (``np.bool_(False)``, counters started at ``np.int64(0)``),
and the two entry points that share the clipper and integrals (:func:`cells_and_integrals`,
:func:`batched_cells`) reuse the same compiled callees.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry import _gauss_kernels as _gk  # resolved when compiled

# status codes of clip_cells
OK = 0
OVERFLOW = 1  # the cell has more vertices than the buffer holds

# integration modes of _integrate / _assemble
MODE_UNIFORM = 0  # closed-form uniform moments
MODE_NODES = 1  # quadrature nodes out, the density is evaluated by the caller
MODE_FORM = 2  # quadrature with the density's compiled form, evaluated here
MODE_SKIP = 3  # no integrals (the caller integrates the leaves itself)
MODE_GAUSS = 4  # Gaussian forms by Green's theorem (_gauss_kernels), to a finite tol
# the compiled forms of coverage_env.densities (same values)
KIND_GAUSSIANS = 1
KIND_RING = 2
KIND_DISK = 3


@njit(cache=True, error_model="numpy", inline="always")
def _sq(x: float) -> float:
    return x * x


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
    bucket = np.empty(n, dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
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
            # gather ring r: buckets at Chebyshev distance r from (bx0, by0)
            c = np.int64(0)
            for by in range(max(0, by0 - r), min(gy - 1, by0 + r) + 1):
                if by == by0 - r or by == by0 + r:
                    for bx in range(max(0, bx0 - r), min(gx - 1, bx0 + r) + 1):
                        c = _gather(by * gx + bx, start, items, points, px, py, ring_idx, ring_d, c)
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
            if empty or st != OK:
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


SMALL_TEAM = 32  # up to this many agents _clip uses one bucket (all candidates sorted)


@njit(cache=True, error_model="numpy")
def _clip_all(points, qv, qn, qo, diam, todo, radius, adaptive, weights):
    """Allocate the cell buffers and run :func:`_clip` (``weights`` (n,): power cells; (0,):
    Voronoi cells), growing the buffers on overflow.

    Returns (bad, cell_x, cell_y, cell_lab, cell_cnt, radius_used); bad >= 0 is the index of
    the first point that is not finite or lies outside Q (then nothing else is computed)."""
    n = points.shape[0]
    cap = qv.shape[0] + 24
    while True:
        cell_x = np.empty((n, cap))
        cell_y = np.empty((n, cap))
        cell_lab = np.empty((n, cap), dtype=np.int64)
        cell_cnt = np.zeros(n, dtype=np.int64)
        used = np.empty(n)
        status = np.zeros(n, dtype=np.int64)
        bad = _clip(points, qv, qn, qo, diam, todo, radius, adaptive,
                    cell_x, cell_y, cell_lab, cell_cnt, used, status, weights)  # fmt: skip
        if bad >= 0 or status.max() == OK or cap >= qv.shape[0] + n + 4:
            return bad, cell_x, cell_y, cell_lab, cell_cnt, used
        cap = qv.shape[0] + n + 4  # each clip adds at most one vertex


@njit(cache=True, error_model="numpy")
def clip_cells(points, qv, qn, qo, diam, todo, radius, adaptive):
    """Cells of the agents in ``todo`` (see :func:`_clip`); entry point for single cells."""
    return _clip_all(points, qv, qn, qo, diam, todo, radius, adaptive, np.zeros(0))


@njit(cache=True, error_model="numpy")
def cells_and_integrals(
    points,
    qv,
    qn,
    qo,
    diam,
    radius,
    adaptive,
    want_mec,
    want_nbrs,
    mode,
    value,
    table,
    tab_off,
    s,
    l_ref,
    kind,
    form,
    rates,
    tol,
    rule,
):
    """A whole partition in one call (the density evaluated by the caller in mode 1): the
    cells of all agents (:func:`_clip_all`), then :func:`_assemble`. Returns bad (see
    _clip_all), then the outputs of :func:`_assemble`, with the radius used per agent in
    S[S_RADIUS]."""
    n = points.shape[0]
    todo = np.arange(n)
    bad, cx, cy, cl, cnt, used = _clip_all(
        points, qv, qn, qo, diam, todo, radius, adaptive, np.zeros(0)
    )
    if bad >= 0:
        cnt[:] = 0
    verts, I, nb_idx, nodes, S, V, cover, total, lower = _assemble(
        points, cx, cy, cl, cnt, diam, want_mec, want_nbrs, mode, value, table, tab_off, s,
        l_ref, kind, form, rates, tol, rule,
    )  # fmt: skip
    S[S_RADIUS, :] = used
    return bad, verts, I, nb_idx, nodes, S, V, cover, total, lower


@njit(cache=True, error_model="numpy")
def power_cells(
    points, weights, qv, qn, qo, diam, want_mec, mode, value, table, tab_off, s, l_ref, kind,
    form, rates, tol, rule,
):  # fmt: skip
    """The power cells of all agents (:func:`_clip_all` with ``weights`` (n,)) and what
    :func:`_assemble` computes without the density (call with ``mode`` = MODE_SKIP and the
    placeholder arguments of :func:`cells_and_integrals`): returns bad, vertices, I,
    neighbour index, S, V, covering radius (as cells_and_integrals), and the fan roots
    (n, 2) of :func:`_fan_roots`."""
    n = points.shape[0]
    todo = np.arange(n)
    bad, cx, cy, cl, cnt, used = _clip_all(
        points, qv, qn, qo, diam, todo, np.inf, np.bool_(False), weights
    )
    if bad >= 0:
        cnt[:] = 0
    verts, I, nb_idx, _, S, V, cover, _, _ = _assemble(
        points, cx, cy, cl, cnt, diam, want_mec, np.bool_(True), mode, value, table, tab_off,
        s, l_ref, kind, form, rates, tol, rule,
    )  # fmt: skip
    return bad, verts, I, nb_idx, S, V, cover, _fan_roots(points, verts, I[I_CELLS])


@njit(cache=True, error_model="numpy")
def _fan_roots(points, vertices, offsets):
    """The point of each convex CCW cell nearest to its generator: p_i itself when the cell
    holds it, else its projection on the cell's boundary (a power cell need not hold its
    generator); p_i for an empty cell. The fan quadrature of a power cell is rooted there,
    so its triangles never overlap (continuous in the cell and p_i)."""
    n = points.shape[0]
    roots = points.copy()
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        if k < 3:
            continue
        px = points[i, 0]
        py = points[i, 1]
        inside = True
        for a in range(k):
            b = o + (a + 1 if a + 1 < k else 0)
            ex = vertices[b, 0] - vertices[o + a, 0]
            ey = vertices[b, 1] - vertices[o + a, 1]
            if ex * (py - vertices[o + a, 1]) - ey * (px - vertices[o + a, 0]) < 0.0:
                inside = False
                break
        if inside:
            continue
        best = np.inf
        for a in range(k):
            b = o + (a + 1 if a + 1 < k else 0)
            ax = vertices[o + a, 0]
            ay = vertices[o + a, 1]
            ex = vertices[b, 0] - ax
            ey = vertices[b, 1] - ay
            ee = ex * ex + ey * ey
            tt = 0.0 if ee <= 0.0 else min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / ee))
            qx = ax + tt * ex
            qy = ay + tt * ey
            d2 = _sq(qx - px) + _sq(qy - py)
            if d2 < best:
                best = d2
                roots[i, 0] = qx
                roots[i, 1] = qy
    return roots


@njit(cache=True, error_model="numpy")
def power_moments(points, roots, weights, mass, cen, J):
    """The integrals of power cells about their generators from those about the fan roots
    r_i (mass M, centroid C (= r for M = 0), J_r the second moment about r): centroid
    (p_i where M_i = 0), H_i = J_p - w_i M_i with J_p = J_r + 2 M (r - p) . (C - r) +
    M ||r - p||^2, the polar moment J_C = J_r - M ||C - r||^2 (clamped at 0), the gradient
    2 M (p - C); returns those and the totals sum H_i, sum (J_C - w_i M_i)."""
    n = points.shape[0]
    centroid = points.copy()
    cost = np.zeros(n)
    polar = np.zeros(n)
    grad = np.zeros((n, 2))
    total = 0.0
    lower = 0.0
    for i in range(n):
        m = mass[i]
        if m > 0.0:
            ox = cen[i, 0] - roots[i, 0]
            oy = cen[i, 1] - roots[i, 1]
            dx = roots[i, 0] - points[i, 0]
            dy = roots[i, 1] - points[i, 1]
            centroid[i, 0] = cen[i, 0]
            centroid[i, 1] = cen[i, 1]
            cost[i] = J[i] + 2.0 * m * (dx * ox + dy * oy) + m * (dx * dx + dy * dy)
            polar[i] = max(0.0, J[i] - m * (ox * ox + oy * oy))
            grad[i, 0] = 2.0 * m * (points[i, 0] - cen[i, 0])
            grad[i, 1] = 2.0 * m * (points[i, 1] - cen[i, 1])
        cost[i] -= weights[i] * m
        total += cost[i]
        lower += polar[i] - weights[i] * m
    return centroid, cost, polar, grad, total, lower


@njit(cache=True, error_model="numpy")
def _circle2(ax, ay, bx, by):
    return 0.5 * (ax + bx), 0.5 * (ay + by), 0.5 * np.sqrt(_sq(ax - bx) + _sq(ay - by))


@njit(cache=True, error_model="numpy")
def _circle3(ax, ay, bx, by, cx, cy):
    bxr = bx - ax
    byr = by - ay
    cxr = cx - ax
    cyr = cy - ay
    d = 2.0 * (bxr * cyr - byr * cxr)
    b2 = bxr * bxr + byr * byr
    c2 = cxr * cxr + cyr * cyr
    scale = max(b2, c2)
    if abs(d) <= 1e-14 * scale:  # collinear: the circle on the farthest pair
        r0 = _circle2(ax, ay, bx, by)
        r1 = _circle2(ax, ay, cx, cy)
        r2 = _circle2(bx, by, cx, cy)
        if r0[2] >= r1[2] and r0[2] >= r2[2]:
            return r0
        if r1[2] >= r2[2]:
            return r1
        return r2
    ux = (cyr * b2 - byr * c2) / d
    uy = (bxr * c2 - cxr * b2) / d
    return ax + ux, ay + uy, np.sqrt(ux * ux + uy * uy)


@njit(cache=True, error_model="numpy")
def _mec_xy(xs, ys, k, tol):
    """Welzl's algorithm in its iterative (triple loop) form on k points; deterministic order,
    shuffled with a fixed xorshift when k is large so the expected time stays linear."""
    idx = np.arange(k)
    if k > 32:
        s = np.uint64(88172645463325252)
        for a in range(k - 1, 0, -1):
            s ^= s << np.uint64(13)
            s ^= s >> np.uint64(7)
            s ^= s << np.uint64(17)
            b = int(s % np.uint64(a + 1))
            idx[a], idx[b] = idx[b], idx[a]
    cx = xs[idx[0]]
    cy = ys[idx[0]]
    r = 0.0
    for a in range(1, k):
        ia = idx[a]
        if np.sqrt(_sq(xs[ia] - cx) + _sq(ys[ia] - cy)) <= r + tol:
            continue
        cx, cy, r = xs[ia], ys[ia], 0.0
        for b in range(a):
            ib = idx[b]
            if np.sqrt(_sq(xs[ib] - cx) + _sq(ys[ib] - cy)) <= r + tol:
                continue
            cx, cy, r = _circle2(xs[ia], ys[ia], xs[ib], ys[ib])
            for c in range(b):
                ic = idx[c]
                if np.sqrt(_sq(xs[ic] - cx) + _sq(ys[ic] - cy)) <= r + tol:
                    continue
                cx, cy, r = _circle3(xs[ia], ys[ia], xs[ib], ys[ib], xs[ic], ys[ic])
    return cx, cy, r


@njit(cache=True, error_model="numpy")
def mec(points):  # (k, 2)
    k = points.shape[0]
    xs = np.ascontiguousarray(points[:, 0])
    ys = np.ascontiguousarray(points[:, 1])
    scale = 0.0
    for a in range(k):
        scale = max(scale, abs(xs[a] - xs[0]), abs(ys[a] - ys[0]))
    return _mec_xy(xs, ys, k, 1e-12 * scale)


@njit(cache=True, error_model="numpy")
def mec_cells(verts, offs, fallback, out_c, out_r):
    """Minimum enclosing circles of the flat cells ``verts[offs[i]:offs[i + 1]]``, each on a
    centred copy scaled to [-1, 1] (as :func:`coverage_env.geometry.minimum_enclosing_circle`
    does); an empty cell gets ``fallback[i]`` and radius 0."""
    n = offs.shape[0] - 1
    for i in range(n):
        a = offs[i]
        b = offs[i + 1]
        if b <= a:
            out_c[i, 0] = fallback[i, 0]
            out_c[i, 1] = fallback[i, 1]
            out_r[i] = 0.0
            continue
        x0 = verts[a, 0]
        x1 = x0
        y0 = verts[a, 1]
        y1 = y0
        for k in range(a, b):
            x0 = min(x0, verts[k, 0])
            x1 = max(x1, verts[k, 0])
            y0 = min(y0, verts[k, 1])
            y1 = max(y1, verts[k, 1])
        mx = 0.5 * (x0 + x1)
        my = 0.5 * (y0 + y1)
        ext = max(x1 - mx, y1 - my)
        if ext <= 0.0:
            out_c[i, 0] = verts[a, 0]
            out_c[i, 1] = verts[a, 1]
            out_r[i] = 0.0
            continue
        z = np.empty((b - a, 2))
        for k in range(a, b):
            z[k - a, 0] = (verts[k, 0] - mx) / ext
            z[k - a, 1] = (verts[k, 1] - my) / ext
        cx, cy, r = mec(z)
        out_c[i, 0] = cx * ext + mx
        out_c[i, 1] = cy * ext + my
        out_r[i] = r * ext


# Rows of the packed per-agent outputs. S (N_S, n): scalars; V (4, n, 2): vectors.
S_MASS, S_COST, S_POLAR, S_MRATE, S_MECR, S_JP, S_RADIUS, S_ERR = range(8)
N_S = 8
V_CENTROID, V_GRAD, V_CRATE, V_MEC = range(4)
# Rows of the packed offsets I (3, n + 1): cell vertices, neighbour lists, quadrature nodes.
I_CELLS, I_NEIGHBORS, I_NODES = range(3)


@njit(cache=True, error_model="numpy")
def _finish(points, raw, rates, S, V):
    """From raw per-cell sums (n, 10) (see reduce_nodes) to the partition's arrays, written
    into the packed outputs S and V; returns (total cost, total polar moment).
    Zero-mass cells: centroid = generator, zero polar moment and rates."""
    n = points.shape[0]
    total = 0.0
    lower = 0.0
    for i in range(n):
        mm = raw[i, 0]
        S[S_MASS, i] = mm
        S[S_COST, i] = raw[i, 4]
        S[S_JP, i] = raw[i, 3]
        S[S_POLAR, i] = 0.0
        S[S_MRATE, i] = 0.0
        V[V_GRAD, i, 0] = raw[i, 5]
        V[V_GRAD, i, 1] = raw[i, 6]
        V[V_CENTROID, i, 0] = points[i, 0]
        V[V_CENTROID, i, 1] = points[i, 1]
        V[V_CRATE, i, 0] = 0.0
        V[V_CRATE, i, 1] = 0.0
        if mm > 0.0:
            ox = raw[i, 1] / mm
            oy = raw[i, 2] / mm
            if np.isfinite(ox) and np.isfinite(oy):
                V[V_CENTROID, i, 0] += ox
                V[V_CENTROID, i, 1] += oy
                S[S_POLAR, i] = max(0.0, raw[i, 3] - mm * (ox * ox + oy * oy))
                if rates:
                    S[S_MRATE, i] = raw[i, 7]
                    V[V_CRATE, i, 0] = (raw[i, 8] - raw[i, 7] * ox) / mm
                    V[V_CRATE, i, 1] = (raw[i, 9] - raw[i, 7] * oy) / mm
        total += S[S_COST, i]
        lower += S[S_POLAR, i]
    return total, lower


@njit(cache=True, error_model="numpy")
def _subdivision(x0, y0, x1, y1, s, l_ref):
    """Subdivision of the fan triangle (0, a, b): s, raised in proportion to its longest
    edge beyond l_ref, max(s, ceil(s * edge / l_ref)), at most 4 s."""
    e = np.sqrt(max(x0 * x0 + y0 * y0, x1 * x1 + y1 * y1, _sq(x1 - x0) + _sq(y1 - y0)))
    k = int(np.ceil(s * e / l_ref))
    return min(max(k, s), 4 * s)


_LOG2E = 1.4426950408889634
_LN2_HI = 0.6931471803691238  # ln 2 split for the range reduction (Cody and Waite)
_LN2_LO = 1.9082149292705877e-10
_EXP_MIN = -708.0  # below this exp() returns 0 (the true value is < 3.3e-308)
_EXP_MAX = 709.0


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _exp_inplace(x, bits, m):
    """x[:m] <- exp(x[:m]) (relative error ~2e-16; 0 below ``_EXP_MIN``), in two loops that
    the compiler vectorises: exp(x) = 2^k exp(r), r = x - k ln 2 in [-ln2/2, ln2/2] by a
    degree-13 Taylor polynomial, 2^k built in the exponent bits of ``bits`` (int64 scratch).
    Only FMA contraction is allowed (no reassociation), so the result is the same however
    the loops are vectorised."""
    for q in range(m):
        xi = min(max(x[q], _EXP_MIN), _EXP_MAX)
        kf = np.floor(xi * _LOG2E + 0.5)
        r = (xi - kf * _LN2_HI) - kf * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        x[q] = p if x[q] >= _EXP_MIN else 0.0
        bits[q] = (np.int64(kf) + 1023) << 52
    scale = bits.view(np.float64)
    for q in range(m):
        x[q] *= scale[q]


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _form_values(kind, form, px, py, xs, ys, m, rates, phi, dphi, ex, bits):
    """phi and (when ``rates``) d(phi)/dt at the m nodes (px + xs, py + ys) of a density's
    compiled form (see ``coverage_env.densities.KIND_*``; form (rows, 8))."""
    if kind == KIND_GAUSSIANS:
        for q in range(m):
            phi[q] = 0.0
            dphi[q] = 0.0
        for r in range(form.shape[0]):
            mx = px - form[r, 0]
            my = py - form[r, 1]
            p00 = form[r, 2]
            p01 = form[r, 3]
            p11 = form[r, 4]
            for q in range(m):
                dx = xs[q] + mx
                dy = ys[q] + my
                ex[q] = -0.5 * (dx * (p00 * dx + p01 * dy) + dy * (p01 * dx + p11 * dy))
            _exp_inplace(ex, bits, m)
            amp = form[r, 5]
            for q in range(m):
                phi[q] += amp * ex[q]
            if rates:
                vx = form[r, 6]
                vy = form[r, 7]
                for q in range(m):
                    dx = xs[q] + mx
                    dy = ys[q] + my
                    u = (p00 * dx + p01 * dy) * vx + (p01 * dx + p11 * dy) * vy  # (P d) . v
                    dphi[q] += amp * ex[q] * u
        return
    k = form[0, 0]
    a = form[0, 1]
    b = form[0, 2]
    mx = px - form[0, 3]
    my = py - form[0, 4]
    r2 = form[0, 5]
    for q in range(m):
        dx = xs[q] + mx
        dy = ys[q] + my
        e = a * dx * dx + b * dy * dy - r2
        if kind == KIND_RING:
            ex[q] = -k * e * e
        else:  # KIND_DISK: exp(-k SR_k(e))
            ex[q] = -k * (e * (np.arctan(k * e) / np.pi + 0.5))
        dphi[q] = 0.0
    _exp_inplace(ex, bits, m)
    for q in range(m):
        phi[q] = ex[q]


@njit(cache=True, error_model="numpy")
def _integrate_form(points, vertices, offsets, kind, form, rates, table, tab_off, s, l_ref, raw):
    """Raw sums (n, 10) (see reduce_nodes, f = d^2) of the fan quadrature with the density's
    compiled form: cell by cell, the nodes of all its fan triangles are generated into
    scratch arrays, the form is evaluated on them in one vectorised pass, and the sums run
    over the nodes in the order of the node path (mode 1 + reduce_nodes)."""
    n = points.shape[0]
    size = 0
    xs = np.empty(size)
    ys = np.empty(size)
    ws = np.empty(size)
    phi = np.empty(size)
    dphi = np.empty(size)
    ex = np.empty(size)
    bits = np.empty(size, dtype=np.int64)
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        if k < 3:
            continue
        px = points[i, 0]
        py = points[i, 1]
        need = 0
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            sub = _subdivision(vertices[o + a, 0] - px, vertices[o + a, 1] - py,
                               vertices[o + b, 0] - px, vertices[o + b, 1] - py, s, l_ref)  # fmt: skip
            need += tab_off[sub + 1] - tab_off[sub]
        if need > size:
            size = 2 * need
            xs = np.empty(size)
            ys = np.empty(size)
            ws = np.empty(size)
            phi = np.empty(size)
            dphi = np.empty(size)
            ex = np.empty(size)
            bits = np.empty(size, dtype=np.int64)
        c = np.int64(0)
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            x0 = vertices[o + a, 0] - px
            y0 = vertices[o + a, 1] - py
            x1 = vertices[o + b, 0] - px
            y1 = vertices[o + b, 1] - py
            area = 0.5 * (x0 * y1 - x1 * y0)
            sub = _subdivision(x0, y0, x1, y1, s, l_ref)
            t = tab_off[sub]
            m = tab_off[sub + 1] - t
            for q in range(m):
                la = table[t + q, 0]
                lb = table[t + q, 1]
                xs[c + q] = la * x0 + lb * x1
                ys[c + q] = la * y0 + lb * y1
                ws[c + q] = area * table[t + q, 2]
            c += m
        _form_values(kind, form, px, py, xs, ys, c, rates, phi, dphi, ex, bits)
        s0 = 0.0
        sx = 0.0
        sy = 0.0
        sj = 0.0
        for q in range(c):
            w = ws[q] * phi[q]
            x = xs[q]
            y = ys[q]
            s0 += w
            sx += w * x
            sy += w * y
            sj += w * (x * x + y * y)
        raw[i, 0] = s0
        raw[i, 1] = sx
        raw[i, 2] = sy
        raw[i, 3] = sj
        raw[i, 4] = sj
        raw[i, 5] = -2.0 * sx
        raw[i, 6] = -2.0 * sy
        if rates:
            r0 = 0.0
            rx = 0.0
            ry = 0.0
            for q in range(c):
                wd = ws[q] * dphi[q]
                r0 += wd
                rx += wd * xs[q]
                ry += wd * ys[q]
            raw[i, 7] = r0
            raw[i, 8] = rx
            raw[i, 9] = ry


# ---------------------------------------------------------------- error-controlled quadrature
# A leaf is a triangle (A, B, C) of a cell, corners relative to the cell's generator, CCW.
# It is integrated with the 16-point rule (the value Q) and with the same rule on its four
# midpoint children (Q2, :func:`coverage_env.geometry.quadrature.leaf_rule`); |Q - Q2| is
# the error estimate of Q. Leaves whose estimate is too large for their cell's tolerance are
# split into those four children until every cell meets it or the budget is spent.
LEAF_NODES = 80
RULE_SIZE = 16
N_RAW = 10  # raw sums per cell or leaf, see reduce_nodes
N_EST = 5  # components with an error estimate: mass, first moments, J about p, cost
MASS_FLOOR = 1e-12  # cells holding less than this share of the total mass: absolute error
MAX_LEAVES_PER_CELL = 65536  # refinement budget per cell (leaves, starting ones included)
MAX_LEAVES_TOTAL = 1 << 20  # and per call
_TINY_AREA = 1e-15  # a leaf below this fraction of R_i^2 is not split further
# the estimate is 1.25 |Q - Q2|: an upper bound of |Q - I| whenever Q2 is at least 5 times
# more accurate than Q (|Q - I| <= |Q - Q2| + |Q2 - I|); for smooth integrands it is ~500 times
EST_FACTOR = 1.25


@njit(cache=True, error_model="numpy")
def initial_leaves(points, vertices, offsets, s, l_ref):
    """The starting leaves: every fan triangle (p_i, v_a, v_a+1) subdivided as the fixed
    rule does (:func:`_subdivision`), in cell order. Returns corners (T, 6) relative to the
    generator and the cell of each leaf (T,)."""
    n = points.shape[0]
    total = 0
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        if k < 3:
            continue
        px = points[i, 0]
        py = points[i, 1]
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            sub = _subdivision(vertices[o + a, 0] - px, vertices[o + a, 1] - py,
                               vertices[o + b, 0] - px, vertices[o + b, 1] - py, s, l_ref)  # fmt: skip
            total += sub * sub
    LV = np.empty((total, 6))
    LC = np.empty(total, dtype=np.int64)
    c = 0
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        if k < 3:
            continue
        px = points[i, 0]
        py = points[i, 1]
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            x0 = vertices[o + a, 0] - px
            y0 = vertices[o + a, 1] - py
            x1 = vertices[o + b, 0] - px
            y1 = vertices[o + b, 1] - py
            sub = _subdivision(x0, y0, x1, y1, s, l_ref)
            h = 1.0 / sub
            for ii in range(sub):
                for jj in range(sub - ii):
                    for up in range(2):
                        if up == 0:
                            la0, lb0 = ii * h, jj * h
                            la1, lb1 = la0 + h, lb0
                            la2, lb2 = la0, lb0 + h
                        else:
                            if jj >= sub - ii - 1:
                                continue
                            la0, lb0 = (ii + 1) * h, jj * h
                            la1, lb1 = la0, lb0 + h
                            la2, lb2 = ii * h, lb0 + h
                        LV[c, 0] = la0 * x0 + lb0 * x1
                        LV[c, 1] = la0 * y0 + lb0 * y1
                        LV[c, 2] = la1 * x0 + lb1 * x1
                        LV[c, 3] = la1 * y0 + lb1 * y1
                        LV[c, 4] = la2 * x0 + lb2 * x1
                        LV[c, 5] = la2 * y0 + lb2 * y1
                        LC[c] = i
                        c += 1
    return LV, LC


@njit(cache=True, error_model="numpy")
def _leaf_xy(LV, li, rule, xs, ys, ws, c):
    """The 80 nodes of leaf li (relative to its generator) and their weights, at xs[c:]."""
    ax = LV[li, 0]
    ay = LV[li, 1]
    ux = LV[li, 2] - ax
    uy = LV[li, 3] - ay
    vx = LV[li, 4] - ax
    vy = LV[li, 5] - ay
    area = 0.5 * (ux * vy - uy * vx)
    for r in range(LEAF_NODES):
        la = rule[r, 0]
        lb = rule[r, 1]
        xs[c + r] = ax + la * ux + lb * vx
        ys[c + r] = ay + la * uy + lb * vy
        ws[c + r] = area * rule[r, 2]


@njit(cache=True, error_model="numpy")
def leaf_nodes(points, LV, LC, todo, rule):
    """Absolute nodes (2, 80 m) of the leaves ``todo`` (m,), for a density called on arrays."""
    m = todo.shape[0]
    xs = np.empty(LEAF_NODES)
    ys = np.empty(LEAF_NODES)
    ws = np.empty(LEAF_NODES)
    out = np.empty((2, m * LEAF_NODES))
    for e in range(m):
        li = todo[e]
        _leaf_xy(LV, li, rule, xs, ys, ws, 0)
        px = points[LC[li], 0]
        py = points[LC[li], 1]
        for r in range(LEAF_NODES):
            out[0, e * LEAF_NODES + r] = px + xs[r]
            out[1, e * LEAF_NODES + r] = py + ys[r]
    return out


@njit(cache=True, error_model="numpy")
def _leaf_sums(li, xs, ys, ws, phi, dphi, c, alpha, rates, LQ, LE):
    """Q (the rule on the leaf: all N_RAW sums) and the estimates |Q - Q2| of its first N_EST
    sums, from values at the leaf's 80 nodes at xs[c:]."""
    d2_only = alpha == 2.0
    half = 0.5 * alpha
    for part in range(2):
        s0 = 0.0
        sx = 0.0
        sy = 0.0
        sj = 0.0
        sc = 0.0
        gx = 0.0
        gy = 0.0
        lo = c if part == 0 else c + RULE_SIZE
        hi = c + RULE_SIZE if part == 0 else c + LEAF_NODES
        for q in range(lo, hi):
            w = ws[q] * phi[q]
            x = xs[q]
            y = ys[q]
            d2 = x * x + y * y
            s0 += w
            sx += w * x
            sy += w * y
            sj += w * d2
            if not d2_only and d2 > 0.0:
                f = d2 ** (half - 1.0)
                sc += w * f * d2
                gx += w * f * x
                gy += w * f * y
        if d2_only:
            sc = sj
            gx = -2.0 * sx
            gy = -2.0 * sy
        else:
            gx *= -alpha
            gy *= -alpha
        if part == 0:
            LQ[li, 0] = s0
            LQ[li, 1] = sx
            LQ[li, 2] = sy
            LQ[li, 3] = sj
            LQ[li, 4] = sc
            LQ[li, 5] = gx
            LQ[li, 6] = gy
            LQ[li, 7] = 0.0
            LQ[li, 8] = 0.0
            LQ[li, 9] = 0.0
            if rates:
                r0 = 0.0
                rx = 0.0
                ry = 0.0
                for q in range(lo, hi):
                    wd = ws[q] * dphi[q]
                    r0 += wd
                    rx += wd * xs[q]
                    ry += wd * ys[q]
                LQ[li, 7] = r0
                LQ[li, 8] = rx
                LQ[li, 9] = ry
        else:
            LE[li, 0] = EST_FACTOR * abs(s0 - LQ[li, 0])
            LE[li, 1] = EST_FACTOR * abs(sx - LQ[li, 1])
            LE[li, 2] = EST_FACTOR * abs(sy - LQ[li, 2])
            LE[li, 3] = EST_FACTOR * abs(sj - LQ[li, 3])
            LE[li, 4] = EST_FACTOR * abs(sc - LQ[li, 4])


@njit(cache=True, error_model="numpy")
def leaf_sums(points, LV, LC, todo, rule, phi, dphi, alpha, LQ, LE):
    """Sums and estimates of the leaves ``todo`` from density values at their nodes (as laid
    out by :func:`leaf_nodes`). Returns -1 - q for the first node q whose value is
    negative or not finite (or whose d(phi)/dt is not finite; nothing is then written), else 0."""
    rates = dphi.shape[0] > 0
    for q in range(phi.shape[0]):
        if not (np.isfinite(phi[q]) and phi[q] >= 0.0):
            return -1 - q
        if rates and not np.isfinite(dphi[q]):
            return -1 - q
    xs = np.empty(LEAF_NODES)
    ys = np.empty(LEAF_NODES)
    ws = np.empty(LEAF_NODES)
    for e in range(todo.shape[0]):
        li = todo[e]
        _leaf_xy(LV, li, rule, xs, ys, ws, 0)
        c = e * LEAF_NODES
        _leaf_sums(li, xs, ys, ws, phi[c : c + LEAF_NODES],
                   dphi[c : c + LEAF_NODES] if rates else dphi, 0, alpha, rates, LQ, LE)  # fmt: skip
    return 0


@njit(cache=True, error_model="numpy")
def finish(points, raw, err, rates, S, V):
    """:func:`_finish` of raw sums computed from leaves, with the error estimates err (n,)."""
    S[S_ERR, :] = err
    return _finish(points, raw, rates, S, V)


@njit(cache=True, error_model="numpy")
def cell_radius(points, vertices, offsets):
    """max over the vertices of cell i of ||v - p_i|| (n,)."""
    return _cell_radius(points, vertices, offsets)


@njit(cache=True, error_model="numpy")
def _cell_radius(points, vertices, offsets):
    n = points.shape[0]
    R = np.zeros(n)
    for i in range(n):
        r2 = 0.0
        for v in range(offsets[i], offsets[i + 1]):
            r2 = max(r2, _sq(vertices[v, 0] - points[i, 0]) + _sq(vertices[v, 1] - points[i, 1]))
        R[i] = np.sqrt(r2)
    return R


@njit(cache=True, error_model="numpy")
def _scales(raw, R, i, floor, alpha, sc):
    """Denominators of the relative error of cell i's estimated sums (mass, first moments
    about p_i over M R, J about p_i, cost), written to sc (N_EST,)."""
    m = max(raw[i, 0], floor)
    sc[0] = m
    sc[1] = m * R[i]
    sc[2] = m * R[i]
    sc[3] = max(raw[i, 3], floor * R[i] * R[i])
    sc[4] = max(raw[i, 4], floor * R[i] ** alpha)


@njit(cache=True, error_model="numpy")
def refine(LV, LC, LQ, LE, n, R, tol, alpha, raw, err, max_cell, max_total):
    """One round of refinement over all cells.

    Sums the leaves of each cell into raw (n, N_RAW) and its relative error estimate into
    err (n,) (the largest over mass, first moments, J and cost, each relative to its
    scale: see :func:`_scales`). In every cell whose estimate exceeds ``tol`` the leaves
    whose own estimate exceeds tol / (2 N) (N leaves in the cell) are split into their
    four children, worst first, within the budgets. Returns the new leaf arrays (LV, LC,
    LQ, LE), the indices of the leaves still to evaluate, and the number of cells that
    exceed tol and could not be refined (their err stays > tol)."""
    T = LV.shape[0]
    for i in range(n):
        for c in range(N_RAW):
            raw[i, c] = 0.0
        err[i] = 0.0
    start = np.zeros(n + 1, dtype=np.int64)
    for li in range(T):
        i = LC[li]
        start[i + 1] += 1
        for c in range(N_RAW):
            raw[i, c] += LQ[li, c]
    for i in range(n):
        start[i + 1] += start[i]
    total_mass = 0.0
    for i in range(n):
        total_mass += max(raw[i, 0], 0.0)
    floor = max(MASS_FLOOR * total_mass, 1e-300)
    esum = np.zeros(N_EST)
    sc = np.empty(N_EST)
    split = np.zeros(T, dtype=np.bool_)
    e_leaf = np.empty(T)
    n_split = 0
    stuck = 0
    for i in range(n):
        a0 = start[i]
        a1 = start[i + 1]
        if a1 == a0:
            continue
        _scales(raw, R, i, floor, alpha, sc)
        for c in range(N_EST):
            esum[c] = 0.0
        for li in range(a0, a1):
            worst = 0.0
            for c in range(N_EST):
                esum[c] += LE[li, c]
                worst = max(worst, LE[li, c] / sc[c])
            e_leaf[li] = worst
        e = 0.0
        for c in range(N_EST):
            e = max(e, esum[c] / sc[c])
        err[i] = e
        if not e > tol:
            continue
        nl = a1 - a0
        cap = min((max_cell - nl) // 3, (max_total - T - 3 * n_split) // 3)
        thr = tol / (2.0 * nl)
        order = np.argsort(-e_leaf[a0:a1])
        done = 0
        for r in range(nl):
            li = a0 + order[r]
            if done >= cap or not e_leaf[li] > thr:
                break
            ux = LV[li, 2] - LV[li, 0]
            uy = LV[li, 3] - LV[li, 1]
            vx = LV[li, 4] - LV[li, 0]
            vy = LV[li, 5] - LV[li, 1]
            if 0.5 * abs(ux * vy - uy * vx) <= _TINY_AREA * R[i] * R[i]:
                continue
            split[li] = True
            done += 1
        n_split += done
        if done == 0:
            stuck += 1
    if n_split == 0:
        return LV, LC, LQ, LE, np.empty(0, dtype=np.int64), stuck
    LV2, LC2, LQ2, LE2, todo = _split_leaves(LV, LC, LQ, LE, split, n_split)
    return LV2, LC2, LQ2, LE2, todo, stuck


@njit(cache=True, error_model="numpy")
def _split_leaves(LV, LC, LQ, LE, split, n_split):
    """The leaves with ``split`` replaced by their four midpoint children (in place, cell
    order kept); returns the new arrays and the indices of the children (to evaluate)."""
    T = LV.shape[0]
    T2 = T + 3 * n_split
    LV2 = np.empty((T2, 6))
    LC2 = np.empty(T2, dtype=np.int64)
    LQ2 = np.empty((T2, N_RAW))
    LE2 = np.empty((T2, N_EST))
    todo = np.empty(4 * n_split, dtype=np.int64)
    c = 0
    t = 0
    for li in range(T):
        if not split[li]:
            LV2[c] = LV[li]
            LC2[c] = LC[li]
            LQ2[c] = LQ[li]
            LE2[c] = LE[li]
            c += 1
            continue
        ax, ay, bx, by, cx, cy = LV[li, 0], LV[li, 1], LV[li, 2], LV[li, 3], LV[li, 4], LV[li, 5]
        abx, aby = 0.5 * (ax + bx), 0.5 * (ay + by)
        bcx, bcy = 0.5 * (bx + cx), 0.5 * (by + cy)
        cax, cay = 0.5 * (cx + ax), 0.5 * (cy + ay)
        for kid in range(4):
            if kid == 0:
                k0, k1, k2, k3, k4, k5 = ax, ay, abx, aby, cax, cay
            elif kid == 1:
                k0, k1, k2, k3, k4, k5 = abx, aby, bx, by, bcx, bcy
            elif kid == 2:
                k0, k1, k2, k3, k4, k5 = cax, cay, bcx, bcy, cx, cy
            else:
                k0, k1, k2, k3, k4, k5 = bcx, bcy, cax, cay, abx, aby
            LV2[c, 0] = k0
            LV2[c, 1] = k1
            LV2[c, 2] = k2
            LV2[c, 3] = k3
            LV2[c, 4] = k4
            LV2[c, 5] = k5
            LC2[c] = LC[li]
            todo[t] = c
            t += 1
            c += 1
    return LV2, LC2, LQ2, LE2, todo


@njit(cache=True, error_model="numpy")
def presplit_gaussians(points, LV, LC, form):
    """The starting leaves split by :func:`_unresolved_gaussians` rounds until every
    Gaussian term of ``form`` is resolved (within a quarter of the total leaf budget)."""
    split = np.zeros(LV.shape[0], dtype=np.bool_)
    LQ = np.empty((LV.shape[0], N_RAW))
    LE = np.empty((LV.shape[0], N_EST))
    while True:
        cnt = _unresolved_gaussians(points, LV, LC, form, split)
        if cnt == 0 or LV.shape[0] + 3 * cnt > MAX_LEAVES_TOTAL // 4:
            return LV, LC
        LV, LC, LQ, LE, _ = _split_leaves(LV, LC, LQ, LE, split, cnt)
        split = np.zeros(LV.shape[0], dtype=np.bool_)


RESOLVE_SIGMAS = 4.0  # a leaf near a Gaussian term is split until it spans at most 4 sigma
FAR_SIGMAS = 8.0  # ... unless all of it lies beyond 8 sigma of its centre


@njit(cache=True, error_model="numpy")
def _unresolved_gaussians(points, LV, LC, form, split):
    """Mark the leaves that a Gaussian term of the compiled form (rows as KIND_GAUSSIANS)
    could hide from the rule: wider than RESOLVE_SIGMAS of its narrowest direction and not
    entirely beyond FAR_SIGMAS of its centre (Mahalanobis). A peak narrower than the spacing
    of the nodes is invisible to any estimate from them; after these splits every term is
    sampled at about a node per sigma where it matters. Returns how many were marked."""
    cnt = 0
    for li in range(LV.shape[0]):
        split[li] = False
        i = LC[li]
        ax, ay, bx, by, cx, cy = LV[li, 0], LV[li, 1], LV[li, 2], LV[li, 3], LV[li, 4], LV[li, 5]
        r = np.sqrt(max(_sq(bx - ax) + _sq(by - ay), _sq(cx - bx) + _sq(cy - by),
                        _sq(ax - cx) + _sq(ay - cy)))  # fmt: skip
        gx = points[i, 0] + (ax + bx + cx) / 3.0
        gy = points[i, 1] + (ay + by + cy) / 3.0
        for row in range(form.shape[0]):
            p00 = form[row, 2]
            p01 = form[row, 3]
            p11 = form[row, 4]
            lam = 0.5 * (p00 + p11) + np.sqrt(0.25 * _sq(p00 - p11) + p01 * p01)
            if not lam > 0.0:
                continue
            rw = r * np.sqrt(lam)
            if rw <= RESOLVE_SIGMAS:
                continue
            dx = gx - form[row, 0]
            dy = gy - form[row, 1]
            z = np.sqrt(max(dx * (p00 * dx + p01 * dy) + dy * (p01 * dx + p11 * dy), 0.0))
            if z - rw > FAR_SIGMAS:
                continue
            split[li] = True
            cnt += 1
            break
    return cnt


@njit(cache=True, error_model="numpy")
def _eval_leaves_form(points, LV, LC, todo, rule, kind, form, rates, LQ, LE):
    """Sums and estimates of the leaves ``todo`` with the density's compiled form, in blocks
    of leaves of one cell (one vectorised evaluation per block)."""
    blk = 16
    size = blk * LEAF_NODES
    xs = np.empty(size)
    ys = np.empty(size)
    ws = np.empty(size)
    phi = np.empty(size)
    dphi = np.empty(size)
    ex = np.empty(size)
    bits = np.empty(size, dtype=np.int64)
    m = todo.shape[0]
    e0 = 0
    while e0 < m:
        i = LC[todo[e0]]
        e1 = e0
        while e1 < m and e1 - e0 < blk and LC[todo[e1]] == i:
            _leaf_xy(LV, todo[e1], rule, xs, ys, ws, (e1 - e0) * LEAF_NODES)
            e1 += 1
        cnt = (e1 - e0) * LEAF_NODES
        _form_values(kind, form, points[i, 0], points[i, 1], xs, ys, cnt, rates, phi, dphi, ex,
                     bits)  # fmt: skip
        for e in range(e0, e1):
            _leaf_sums_d2(todo[e], xs, ys, ws, phi, dphi, (e - e0) * LEAF_NODES, rates, LQ, LE)
        e0 = e1


@njit(cache=True, error_model="numpy", inline="always")
def _sums4(xs, ys, ws, phi, lo, hi):
    s0 = 0.0
    sx = 0.0
    sy = 0.0
    sj = 0.0
    for q in range(lo, hi):
        w = ws[q] * phi[q]
        x = xs[q]
        y = ys[q]
        s0 += w
        sx += w * x
        sy += w * y
        sj += w * (x * x + y * y)
    return s0, sx, sy, sj


@njit(cache=True, error_model="numpy")
def _leaf_sums_d2(li, xs, ys, ws, phi, dphi, c, rates, LQ, LE):
    """:func:`_leaf_sums` for f = d^2 (the compiled-form path)."""
    s0, sx, sy, sj = _sums4(xs, ys, ws, phi, c, c + RULE_SIZE)
    t0, tx, ty, tj = _sums4(xs, ys, ws, phi, c + RULE_SIZE, c + LEAF_NODES)
    LQ[li, 0] = s0
    LQ[li, 1] = sx
    LQ[li, 2] = sy
    LQ[li, 3] = sj
    LQ[li, 4] = sj
    LQ[li, 5] = -2.0 * sx
    LQ[li, 6] = -2.0 * sy
    LE[li, 0] = EST_FACTOR * abs(t0 - s0)
    LE[li, 1] = EST_FACTOR * abs(tx - sx)
    LE[li, 2] = EST_FACTOR * abs(ty - sy)
    LE[li, 3] = EST_FACTOR * abs(tj - sj)
    LE[li, 4] = LE[li, 3]
    r0 = 0.0
    rx = 0.0
    ry = 0.0
    if rates:
        r0, rx, ry, _ = _sums4(xs, ys, ws, dphi, c, c + RULE_SIZE)
    LQ[li, 7] = r0
    LQ[li, 8] = rx
    LQ[li, 9] = ry


@njit(cache=True, error_model="numpy")
def _adaptive_form(points, vertices, offsets, kind, form, rates, s, l_ref, tol, rule, raw, err):
    """The error-controlled quadrature with the density's compiled form (f = d^2): raw sums
    (n, N_RAW) and relative error estimates err (n,). Returns the number of cells left above
    tol when the budget ran out."""
    n = points.shape[0]
    R = _cell_radius(points, vertices, offsets)
    LV, LC = initial_leaves(points, vertices, offsets, s, l_ref)
    T = LV.shape[0]
    LQ = np.empty((T, N_RAW))
    LE = np.empty((T, N_EST))
    if kind == KIND_GAUSSIANS:  # make every term visible to the nodes first
        LV, LC = presplit_gaussians(points, LV, LC, form)
        T = LV.shape[0]
        LQ = np.empty((T, N_RAW))
        LE = np.empty((T, N_EST))
    todo = np.arange(T)
    max_total = max(MAX_LEAVES_TOTAL, T)
    while True:
        _eval_leaves_form(points, LV, LC, todo, rule, kind, form, rates, LQ, LE)
        LV, LC, LQ, LE, todo, stuck = refine(
            LV, LC, LQ, LE, n, R, tol, 2.0, raw, err, MAX_LEAVES_PER_CELL, max_total
        )
        if todo.shape[0] == 0:
            return stuck


# ---------------------------------------------------------------- exact raster integrals
@njit(cache=True, error_model="numpy")
def _clip_axis(xs, ys, m, axis, c, keep_above, ox, oy):
    """Sutherland-Hodgman: the convex polygon (xs, ys)[:m] clipped to coordinate ``axis``
    >= c (``keep_above``) or <= c, written to (ox, oy); returns its vertex count."""
    k = 0
    for a in range(m):
        b = a + 1 if a + 1 < m else 0
        ua = xs[a] if axis == 0 else ys[a]
        ub = xs[b] if axis == 0 else ys[b]
        da = ua - c if keep_above else c - ua
        db = ub - c if keep_above else c - ub
        if da >= 0.0:
            ox[k] = xs[a]
            oy[k] = ys[a]
            k += 1
        if (da >= 0.0) != (db >= 0.0) and da != db:
            tt = da / (da - db)
            ox[k] = xs[a] + tt * (xs[b] - xs[a])
            oy[k] = ys[a] + tt * (ys[b] - ys[a])
            k += 1
    return k


@njit(cache=True, error_model="numpy")
def raster_nodes(points, vertices, offsets, gx, gy, table):
    """Nodes (3, N) (rows x, y, weight) and node offsets (n + 1,) of the cells split along the
    grid lines gx (vertical) and gy (horizontal) of a raster: each piece lies in one grid
    square (or in one clamped band outside the grid), where the raster's bilinear
    interpolant is a polynomial of degree <= 2, so a rule ``table`` of degree >= 4 on a
    fan of each piece integrates phi, phi q and phi |q - p|^2 exactly (to rounding)."""
    n = points.shape[0]
    cap = 1024
    nodes = np.empty((3, cap))
    node_off = np.zeros(n + 1, dtype=np.int64)
    c = 0
    kmax = 1
    for i in range(n):
        kmax = max(kmax, offsets[i + 1] - offsets[i])
    size = kmax + 8
    ax = np.empty(size)
    ay = np.empty(size)
    bx = np.empty(size)
    by = np.empty(size)
    sx = np.empty(size)
    sy = np.empty(size)
    px_ = np.empty(size)
    py_ = np.empty(size)
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        if k >= 3:
            x_lo = np.inf
            x_hi = -np.inf
            for a in range(k):
                ax[a] = vertices[o + a, 0]
                ay[a] = vertices[o + a, 1]
                x_lo = min(x_lo, ax[a])
                x_hi = max(x_hi, ax[a])
            j0 = np.searchsorted(gx, x_lo, side="right")
            j1 = np.searchsorted(gx, x_hi, side="left")
            for js in range(j0, j1 + 1):  # strips between consecutive cuts
                m = k
                for a in range(m):
                    bx[a] = ax[a]
                    by[a] = ay[a]
                if js > j0:
                    m = _clip_axis(bx, by, m, 0, gx[js - 1], True, sx, sy)
                    for a in range(m):
                        bx[a] = sx[a]
                        by[a] = sy[a]
                if js < j1 and m >= 3:
                    m = _clip_axis(bx, by, m, 0, gx[js], False, sx, sy)
                    for a in range(m):
                        bx[a] = sx[a]
                        by[a] = sy[a]
                if m < 3:
                    continue
                y_lo = np.inf
                y_hi = -np.inf
                for a in range(m):
                    y_lo = min(y_lo, by[a])
                    y_hi = max(y_hi, by[a])
                r0 = np.searchsorted(gy, y_lo, side="right")
                r1 = np.searchsorted(gy, y_hi, side="left")
                for rs in range(r0, r1 + 1):
                    q = m
                    for a in range(q):
                        px_[a] = bx[a]
                        py_[a] = by[a]
                    if rs > r0:
                        q = _clip_axis(px_, py_, q, 1, gy[rs - 1], True, sx, sy)
                        for a in range(q):
                            px_[a] = sx[a]
                            py_[a] = sy[a]
                    if rs < r1 and q >= 3:
                        q = _clip_axis(px_, py_, q, 1, gy[rs], False, sx, sy)
                        for a in range(q):
                            px_[a] = sx[a]
                            py_[a] = sy[a]
                    if q < 3:
                        continue
                    need = c + (q - 2) * table.shape[0]
                    if need > cap:
                        cap = max(2 * cap, need)
                        grown = np.empty((3, cap))
                        grown[:, :c] = nodes[:, :c]
                        nodes = grown
                    for a in range(1, q - 1):
                        ux = px_[a] - px_[0]
                        uy = py_[a] - py_[0]
                        vx = px_[a + 1] - px_[0]
                        vy = py_[a + 1] - py_[0]
                        area = 0.5 * (ux * vy - uy * vx)
                        if not area > 0.0:
                            continue
                        for r in range(table.shape[0]):
                            nodes[0, c] = px_[0] + table[r, 0] * ux + table[r, 1] * vx
                            nodes[1, c] = py_[0] + table[r, 0] * uy + table[r, 1] * vy
                            nodes[2, c] = area * table[r, 2]
                            c += 1
        node_off[i + 1] = c
    return nodes[:, :c].copy(), node_off


@njit(cache=True, error_model="numpy")
def _gauss_fallback(points, vertices, offsets, form, rates, s, l_ref, tol, rule, raw, err):
    """The cells that the edge integrals left above tol (tiny cells far from a Gaussian's
    mean, where moments about the mean cancel) again with the 2-D quadrature
    (:func:`_adaptive_form`), which is accurate there; raw and err rewritten for them.
    Returns the number of cells redone."""
    idx = np.flatnonzero(err > tol)
    m = idx.shape[0]
    sub_p = np.empty((m, 2))
    sub_off = np.zeros(m + 1, dtype=np.int64)
    for r in range(m):
        i = idx[r]
        sub_p[r] = points[i]
        sub_off[r + 1] = sub_off[r] + offsets[i + 1] - offsets[i]
    sub_v = np.empty((sub_off[m], 2))
    for r in range(m):
        i = idx[r]
        sub_v[sub_off[r] : sub_off[r + 1]] = vertices[offsets[i] : offsets[i + 1]]
    sub_raw = np.zeros((m, raw.shape[1]))
    sub_err = np.zeros(m)
    _adaptive_form(sub_p, sub_v, sub_off, KIND_GAUSSIANS, form, rates, s, l_ref, tol, rule,
                   sub_raw, sub_err)  # fmt: skip
    for r in range(m):
        if sub_err[r] < err[idx[r]]:
            raw[idx[r]] = sub_raw[r]
            err[idx[r]] = sub_err[r]
    return m


@njit(cache=True, error_model="numpy")
def _integrate(
    points, vertices, offsets, mode, value, table, tab_off, s, l_ref, kind, form, rates, tol, rule,
    err,
):  # fmt: skip
    """mode 0: raw sums (n, 10) of the closed-form uniform moments (density ``value``),
    f = d^2. mode 1: fan quadrature nodes (3, N) (rows x, y, weight), node offsets (n + 1,):
    the fan triangle (p_i, v_a, v_a+1) gets the node table of its subdivision
    (:func:`_subdivision`). mode 2: raw sums of that quadrature with the compiled form
    (kind, form) of the density (:func:`_integrate_form`; rates too when ``rates``), or with
    a finite ``tol`` the error-controlled quadrature (:func:`_adaptive_form`). mode 3: nothing.
    mode 4: raw sums of a Gaussian form by Green's theorem to ``tol`` (:mod:`._gauss_kernels`).

    err (n,) receives the relative error estimate of each cell: 0 for the closed form, inf
    for a fixed rule (not estimated)."""
    n = points.shape[0]
    raw = np.zeros((n, 10))
    node_off = np.zeros(n + 1, dtype=np.int64)
    if mode == MODE_SKIP:
        err[:] = 0.0
        return raw, np.empty((3, 0)), node_off
    if mode == MODE_GAUSS:
        if _gk.gauss_cells(points, vertices, offsets, form, rates, tol, raw, err) > 0:
            _gauss_fallback(points, vertices, offsets, form, rates, s, l_ref, tol, rule, raw, err)
        return raw, np.empty((3, 0)), node_off
    if mode == MODE_FORM:
        if np.isfinite(tol):
            _adaptive_form(points, vertices, offsets, kind, form, rates, s, l_ref, tol, rule, raw,
                           err)  # fmt: skip
        else:
            err[:] = np.inf
            _integrate_form(points, vertices, offsets, kind, form, rates, table, tab_off, s, l_ref,
                            raw)  # fmt: skip
        return raw, np.empty((3, 0)), node_off
    err[:] = 0.0 if mode == 0 else np.inf
    if mode == 0:
        nodes = np.empty((3, 0))
        for i in range(n):
            o = offsets[i]
            k = offsets[i + 1] - o
            if k < 3:
                continue
            px = points[i, 0]
            py = points[i, 1]
            a0 = 0.0
            sx = 0.0
            sy = 0.0
            jj = 0.0
            for a in range(k):
                b = a + 1 if a + 1 < k else 0
                x0 = vertices[o + a, 0] - px
                y0 = vertices[o + a, 1] - py
                x1 = vertices[o + b, 0] - px
                y1 = vertices[o + b, 1] - py
                cr = x0 * y1 - x1 * y0
                a0 += cr
                sx += (x0 + x1) * cr
                sy += (y0 + y1) * cr
                jj += cr * (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1)
            raw[i, 0] = value * a0 / 2.0
            raw[i, 1] = value * sx / 6.0
            raw[i, 2] = value * sy / 6.0
            raw[i, 3] = value * jj / 12.0
            raw[i, 4] = raw[i, 3]
            raw[i, 5] = -2.0 * raw[i, 1]
            raw[i, 6] = -2.0 * raw[i, 2]
        return raw, nodes, node_off
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        c = 0
        if k >= 3:
            px = points[i, 0]
            py = points[i, 1]
            for a in range(k):
                b = a + 1 if a + 1 < k else 0
                sub = _subdivision(vertices[o + a, 0] - px, vertices[o + a, 1] - py,
                                   vertices[o + b, 0] - px, vertices[o + b, 1] - py, s, l_ref)  # fmt: skip
                c += tab_off[sub + 1] - tab_off[sub]
        node_off[i + 1] = node_off[i] + c
    nodes = np.empty((3, node_off[n]))
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        if k < 3:
            continue
        px = points[i, 0]
        py = points[i, 1]
        q = node_off[i]
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            x0 = vertices[o + a, 0] - px
            y0 = vertices[o + a, 1] - py
            x1 = vertices[o + b, 0] - px
            y1 = vertices[o + b, 1] - py
            area = 0.5 * (x0 * y1 - x1 * y0)
            sub = _subdivision(x0, y0, x1, y1, s, l_ref)
            for r in range(tab_off[sub], tab_off[sub + 1]):
                la = table[r, 0]
                lb = table[r, 1]
                nodes[0, q] = px + la * x0 + lb * x1
                nodes[1, q] = py + la * y0 + lb * y1
                nodes[2, q] = area * table[r, 2]
                q += 1
    return raw, nodes, node_off


@njit(cache=True, error_model="numpy")
def integrate_cells(
    points, vertices, offsets, mode, value, table, tab_off, s, l_ref, kind, form, rates, tol, rule
):
    """:func:`_integrate` for given flat cells (vertices (V, 2), offsets (n + 1,)).
    Returns (nodes (3, N), node offsets (n + 1,), S, V); S and V are final in modes 0, 2."""
    n = points.shape[0]
    S = np.zeros((N_S, n))
    raw, nodes, node_off = _integrate(
        points, vertices, offsets, mode, value, table, tab_off, s, l_ref, kind, form, rates, tol,
        rule, S[S_ERR],
    )  # fmt: skip
    V = np.zeros((4, n, 2))
    _finish(points, raw, rates, S, V)
    return nodes, node_off, S, V


@njit(cache=True, error_model="numpy")
def _assemble(
    points,  # (n, 2)
    cell_x,  # (n, cap)
    cell_y,
    cell_lab,
    cell_cnt,  # (n,)
    diam,
    want_mec,
    want_nbrs,
    mode,  # 0: closed-form uniform moments; 1: quadrature nodes
    value,  # uniform density value (mode 0)
    table,  # (M, 3) fan node tables for subdivisions 0 .. 4 s, stacked (mode 1)
    tab_off,  # (4 s + 2,) rows of the table for subdivision k: tab_off[k] .. tab_off[k + 1]
    s,  # base subdivision
    l_ref,  # fan triangles longer than this are split further (modes 1, 2)
    kind,  # compiled form of the density (mode 2)
    form,  # (m, 8) its parameters (mode 2)
    rates,  # also M_dot, C_dot (mode 2)
    tol,  # relative tolerance of the error-controlled quadrature (mode 2; inf: fixed rule)
    rule,  # (80, 3) the leaf rule pair (quadrature.leaf_rule)
):
    """Flatten the cells and compute what does not need the density (mode 2: everything).

    Returns vertices (V, 2); I (3, n + 1) int rows: vertex offsets, neighbour offsets, node
    offsets; neighbour index (E,); nodes (3, N) (mode 1: rows x, y, weight); the packed
    S (7, n) and V (4, n, 2) (see S_* and V_*; integrals final in mode 0 only); the
    covering radius; total cost and total polar moment (mode 0)."""
    n = points.shape[0]
    I = np.zeros((3, n + 1), dtype=np.int64)
    offsets = I[I_CELLS]
    for i in range(n):
        offsets[i + 1] = offsets[i] + cell_cnt[i]
    nv = offsets[n]
    vertices = np.empty((nv, 2))
    cover = 0.0
    etol2 = _sq(1e-10 * diam)
    nb_cnt = np.zeros(n, dtype=np.int64)
    nb_tmp = np.empty(offsets[n], dtype=np.int64)  # at most one neighbour per edge
    for i in range(n):
        px = points[i, 0]
        py = points[i, 1]
        k = cell_cnt[i]
        o = offsets[i]
        for a in range(k):
            vertices[o + a, 0] = cell_x[i, a]
            vertices[o + a, 1] = cell_y[i, a]
            d = np.sqrt(_sq(cell_x[i, a] - px) + _sq(cell_y[i, a] - py))
            if d > cover:
                cover = d
        if want_nbrs:
            c = 0
            for a in range(k):
                j = cell_lab[i, a]
                if j < 0:
                    continue
                b = a + 1 if a + 1 < k else 0
                if _sq(cell_x[i, b] - cell_x[i, a]) + _sq(cell_y[i, b] - cell_y[i, a]) <= etol2:
                    continue
                dup = False
                for e in range(c):
                    if nb_tmp[o + e] == j:
                        dup = True
                if not dup:
                    nb_tmp[o + c] = j
                    c += 1
            # insertion sort by (distance, index)
            for a in range(1, c):
                j = nb_tmp[o + a]
                dj = _sq(points[j, 0] - px) + _sq(points[j, 1] - py)
                b = a - 1
                while b >= 0:
                    jb = nb_tmp[o + b]
                    db = _sq(points[jb, 0] - px) + _sq(points[jb, 1] - py)
                    if db > dj or (db == dj and jb > j):
                        nb_tmp[o + b + 1] = jb
                        b -= 1
                    else:
                        break
                nb_tmp[o + b + 1] = j
            nb_cnt[i] = c
    nb_off = I[I_NEIGHBORS]
    for i in range(n):
        nb_off[i + 1] = nb_off[i] + nb_cnt[i]
    nb_idx = np.empty(nb_off[n], dtype=np.int64)
    for i in range(n):
        for e in range(nb_cnt[i]):
            nb_idx[nb_off[i] + e] = nb_tmp[offsets[i] + e]
    S = np.zeros((N_S, n))
    V = np.zeros((4, n, 2))
    for i in range(n):
        k = cell_cnt[i]
        if want_mec and k > 0:
            scale = 0.0
            for a in range(k):
                scale = max(
                    scale, abs(cell_x[i, a] - cell_x[i, 0]), abs(cell_y[i, a] - cell_y[i, 0])
                )
            cx, cy, r = _mec_xy(cell_x[i], cell_y[i], k, 1e-12 * scale)
            V[V_MEC, i, 0] = cx
            V[V_MEC, i, 1] = cy
            S[S_MECR, i] = r
        else:
            V[V_MEC, i, 0] = points[i, 0]
            V[V_MEC, i, 1] = points[i, 1]
    raw, nodes, node_off = _integrate(
        points, vertices, offsets, mode, value, table, tab_off, s, l_ref, kind, form, rates, tol,
        rule, S[S_ERR],
    )  # fmt: skip
    I[2, :] = node_off
    total, lower = _finish(points, raw, rates and (mode == MODE_FORM or mode == MODE_GAUSS), S, V)
    return vertices, I, nb_idx, nodes, S, V, cover, total, lower


@njit(cache=True, error_model="numpy")
def reduce_nodes(
    points,  # (n, 2)
    node_off,  # (n + 1,) cell i owns nodes node_off[i] .. node_off[i+1]
    nodes,  # (3, N) rows x, y, weight
    phi,  # (N,)
    dphi,  # (N,) or (0,)
    alpha,  # exponent of f(d) = d^alpha
    S,  # (7, n) packed scalars, integral rows overwritten
    V,  # (4, n, 2) packed vectors, integral rows overwritten
):
    """Integrals from density values on the nodes, written into S and V.

    Returns (bad, total cost, total polar moment); bad = -1 - q when phi[q] is negative or
    not finite (or dphi[q] is not finite), else 0 (then S and V are untouched)."""
    n = points.shape[0]
    rates = dphi.shape[0] > 0
    for q in range(phi.shape[0]):
        if not (np.isfinite(phi[q]) and phi[q] >= 0.0):
            return -1 - q, 0.0, 0.0
        if rates and not np.isfinite(dphi[q]):
            return -1 - q, 0.0, 0.0
    raw = np.zeros((n, 10))
    d2_only = alpha == 2.0
    half = 0.5 * alpha
    for i in range(n):
        px = points[i, 0]
        py = points[i, 1]
        s0 = 0.0
        sx = 0.0
        sy = 0.0
        sj = 0.0
        sc = 0.0
        gx = 0.0
        gy = 0.0
        r0 = 0.0
        rx = 0.0
        ry = 0.0
        if d2_only:
            for q in range(node_off[i], node_off[i + 1]):
                w = nodes[2, q] * phi[q]
                x = nodes[0, q] - px
                y = nodes[1, q] - py
                s0 += w
                sx += w * x
                sy += w * y
                sj += w * (x * x + y * y)
            sc = sj
            gx = -2.0 * sx
            gy = -2.0 * sy
        else:
            for q in range(node_off[i], node_off[i + 1]):
                w = nodes[2, q] * phi[q]
                x = nodes[0, q] - px
                y = nodes[1, q] - py
                d2 = x * x + y * y
                s0 += w
                sx += w * x
                sy += w * y
                sj += w * d2
                if d2 > 0.0:
                    f = d2 ** (half - 1.0)
                    sc += w * f * d2
                    gx += w * f * x
                    gy += w * f * y
            gx *= -alpha
            gy *= -alpha
        if rates:
            for q in range(node_off[i], node_off[i + 1]):
                wd = nodes[2, q] * dphi[q]
                r0 += wd
                rx += wd * (nodes[0, q] - px)
                ry += wd * (nodes[1, q] - py)
        raw[i, 0] = s0
        raw[i, 1] = sx
        raw[i, 2] = sy
        raw[i, 3] = sj
        raw[i, 4] = sc
        raw[i, 5] = gx
        raw[i, 6] = gy
        raw[i, 7] = r0
        raw[i, 8] = rx
        raw[i, 9] = ry
    total, lower = _finish(points, raw, rates, S, V)
    return 0, total, lower


@njit(cache=True, error_model="numpy")
def _batch_env(
    b, points, qv, qn, qo, diam, cap, mode, value, table, tab_off, s, l_ref, kind, forms,
    vbuf, lbuf, nbuf, ibuf, S_all, V_all, scal, tol, rule,
):  # fmt: skip
    """Env b of :func:`batched_cells`: its cells (:func:`_clip`, exact Voronoi cells) and
    :func:`_assemble` (modes 0 and 2), the same calls as :func:`cells_and_integrals` makes
    for one env, written into the per-env buffers. Returns the status of the env (see
    batched_cells)."""
    n = points.shape[1]
    p = points[b]
    todo = np.arange(n)
    cx = np.empty((n, cap))
    cy = np.empty((n, cap))
    cl = np.empty((n, cap), dtype=np.int64)
    cnt = np.zeros(n, dtype=np.int64)
    used = np.empty(n)
    status = np.zeros(n, dtype=np.int64)
    off = np.bool_(False)  # flags as variables (see the module docstring on literals)
    on = np.bool_(True)
    bad = _clip(p, qv, qn, qo, diam, todo, np.inf, off, cx, cy, cl, cnt, used, status, np.zeros(0))
    if bad >= 0:
        return bad
    if status.max() != OK:
        return -2
    form = forms[b] if forms.shape[0] > 1 else forms[0]
    verts, I, nb_idx, _, S, V, cover, total, lower = _assemble(
        p, cx, cy, cl, cnt, diam, off, on, mode, value, table, tab_off, s, l_ref, kind, form,
        off, tol, rule,
    )  # fmt: skip
    nv = verts.shape[0]
    ne = nb_idx.shape[0]
    if nv > vbuf.shape[1] or ne > nbuf.shape[1]:
        return -2
    vbuf[b, :nv] = verts
    nbuf[b, :ne] = nb_idx
    ibuf[b, I_CELLS] = I[I_CELLS]
    ibuf[b, I_NEIGHBORS] = I[I_NEIGHBORS]
    S_all[b] = S
    V_all[b] = V
    scal[b, 0] = cover
    scal[b, 1] = total
    scal[b, 2] = lower
    lbuf[b, 0] = nv
    lbuf[b, 1] = ne
    return -1


@njit(cache=True, error_model="numpy")
def batch_stack(points, vbuf, lbuf, nbuf, ibuf):
    """Stack the per-env cells and neighbour lists of :func:`batched_cells` into flat arrays
    over the B n agents (stacked agent b n + i; neighbour indices shifted to stacked
    indices). Returns vertices, offsets, neighbour index, neighbour offsets."""
    B = points.shape[0]
    n = points.shape[1]
    offsets = np.zeros(B * n + 1, dtype=np.int64)
    nb_off = np.zeros(B * n + 1, dtype=np.int64)
    nv = 0
    ne = 0
    for b in range(B):
        for i in range(n):
            offsets[b * n + i + 1] = nv + ibuf[b, 0, i + 1]
            nb_off[b * n + i + 1] = ne + ibuf[b, 1, i + 1]
        nv += lbuf[b, 0]
        ne += lbuf[b, 1]
    vertices = np.empty((nv, 2))
    nb_idx = np.empty(ne, dtype=np.int64)
    for b in range(B):
        v0 = offsets[b * n]
        for v in range(lbuf[b, 0]):
            vertices[v0 + v, 0] = vbuf[b, v, 0]
            vertices[v0 + v, 1] = vbuf[b, v, 1]
        e0 = nb_off[b * n]
        shift = b * n
        for e in range(lbuf[b, 1]):
            nb_idx[e0 + e] = nbuf[b, e] + shift
    return vertices, offsets, nb_idx, nb_off


@njit(cache=True, error_model="numpy", nogil=True)
def batched_cells(
    b0, b1, points, qv, qn, qo, diam, cap, mode, value, table, tab_off, s, l_ref, kind, forms,
    vbuf, lbuf, nbuf, ibuf, S_all, V_all, scal, codes, tol, rule,
):  # fmt: skip
    """Partitions of envs b0 .. b1 - 1 of points (B, n, 2) (exact Voronoi cells, f = d^2,
    modes 0 and 2 of :func:`_assemble`, no MEC), written into the per-env buffers
    (allocated by the caller: vbuf (B, V, 2), lbuf (B, 2) int, nbuf (B, V) int,
    ibuf (B, 2, n + 1) int, S_all (B, N_S, n), V_all (B, 4, n, 2), scal (B, 3) = covering
    radius, cost, polar moment; codes (B,) int). Every env gets exactly the arithmetic of
    :func:`cells_and_integrals`. ``forms`` is (1, m, 8) (shared) or (B, m, 8).

    codes[b] becomes -1 when env b is done, the index of its first bad point, or -2 when
    a cell needs more than ``cap`` vertices or the env more than V vertices or neighbour
    entries in all (then call again with larger buffers). The GIL
    is released, so disjoint env ranges can run on several threads at once; then
    :func:`batch_stack` flattens the cells."""
    for b in range(b0, b1):
        codes[b] = _batch_env(
            b, points, qv, qn, qo, diam, cap, mode, value, table, tab_off, s, l_ref, kind,
            forms, vbuf, lbuf, nbuf, ibuf, S_all, V_all, scal, tol, rule,
        )  # fmt: skip


@njit(cache=True, error_model="numpy")
def form_at(kind, form, q):
    """Values (m,) of a density's compiled form at the points q (m, 2), in blocks of 512
    points (the scratch arrays stay in cache)."""
    m = q.shape[0]
    out = np.empty(m)
    blk = 512
    xs = np.empty(blk)
    ys = np.empty(blk)
    phi = np.empty(blk)
    dphi = np.empty(blk)
    ex = np.empty(blk)
    bits = np.empty(blk, dtype=np.int64)
    for b0 in range(0, m, blk):
        c = min(blk, m - b0)
        for r in range(c):
            xs[r] = q[b0 + r, 0]
            ys[r] = q[b0 + r, 1]
        _form_values(kind, form, 0.0, 0.0, xs, ys, c, np.bool_(False), phi, dphi, ex, bits)
        for r in range(c):
            out[b0 + r] = phi[r]
    return out
