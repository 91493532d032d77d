"""The error-controlled quadrature of the cells (numba, cached).

A leaf is a triangle (A, B, C) of a cell, corners relative to the cell's generator, CCW.
It is integrated with the 16-point rule (the value Q) and with the same rule on its four
midpoint children (Q2, :func:`coverage_env.geometry.quadrature.leaf_rule`); |Q - Q2| is
the error estimate of Q. Leaves whose estimate is too large for their cell's tolerance are
split into those four children (:func:`refine`) until every cell meets it or the budget is
spent. :func:`_adaptive_form` runs the rounds with a compiled form; the engine runs them
for a density called on arrays (:func:`leaf_nodes`, :func:`leaf_sums`).
:func:`_gauss_fallback` redoes the cells that the Gaussian edge integrals
(``_gauss_kernels``) left above tol.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry._k_cells import _cell_of, _sq
from coverage_env.geometry._k_forms import _form_values, _scratch
from coverage_env.geometry._k_layout import (
    KIND_GAUSSIANS,
    KIND_NORMAL_FEATURES,
    LEAF_NODES,
    N_EST,
    N_RAW,
    RULE_SIZE,
)
from coverage_env.geometry._k_quad import (
    _fan_edge,
    _first_bad,
    _node_sums,
    _rate_sums,
    _store_raw,
    _subdivision,
)

MASS_FLOOR = 1e-12  # cells holding less than this share of the total mass: absolute error
MAX_LEAVES_PER_CELL = 65536  # refinement budget per cell (leaves, starting ones included)
MAX_LEAVES_TOTAL = 1 << 20  # and per call
_TINY_AREA = 1e-15  # a leaf below this fraction of R_i^2 is not split further
# the estimate is 1.25 |Q - Q2|: an upper bound of |Q - I| whenever Q2 is at least 5 times
# more accurate than Q (|Q - I| <= |Q - Q2| + |Q2 - I|); for smooth integrands it is ~500 times
EST_FACTOR = 1.25
RESOLVE_SIGMAS = 4.0  # a leaf near a Gaussian term is split until it spans at most 4 sigma
FAR_SIGMAS = 8.0  # ... unless all of it lies beyond 8 sigma of its centre


@njit(cache=True, error_model="numpy")
def initial_leaves(points, vertices, offsets, s, l_ref):
    """The starting leaves: every fan triangle (p_i, v_a, v_a+1) subdivided as the fixed
    rule does (:func:`_subdivision`), in cell order. Returns corners (T, 6) relative to the
    generator and the cell of each leaf (T,)."""
    n = points.shape[0]
    total = 0
    for i in range(n):
        o, k, px, py = _cell_of(points, offsets, i)
        if k < 3:
            continue
        for a in range(k):
            sub = _subdivision(*_fan_edge(vertices, o, k, a, px, py), s, l_ref)
            total += sub * sub
    LV = np.empty((total, 6))
    LC = np.empty(total, dtype=np.int64)
    c = 0
    for i in range(n):
        o, k, px, py = _cell_of(points, offsets, i)
        if k < 3:
            continue
        for a in range(k):
            x0, y0, x1, y1 = _fan_edge(vertices, o, k, a, px, py)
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


@njit(cache=True, error_model="numpy", inline="always")
def _leaf_sums(li, xs, ys, ws, phi, dphi, c, alpha, rates, LQ, LE):
    """Q (the rule on the leaf: all N_RAW sums) and the estimates |Q - Q2| of its first N_EST
    sums, from values at the leaf's 80 nodes at xs[c:]."""
    q1 = _node_sums(xs, ys, ws, phi, c, c + RULE_SIZE, 0.0, 0.0, alpha)
    r = (0.0, 0.0, 0.0)
    if rates:
        r = _rate_sums(xs, ys, ws, dphi, c, c + RULE_SIZE, 0.0, 0.0)
    _store_raw(LQ, li, q1, r)
    q2 = _node_sums(xs, ys, ws, phi, c + RULE_SIZE, c + LEAF_NODES, 0.0, 0.0, alpha)
    for e in range(N_EST):
        LE[li, e] = EST_FACTOR * abs(q2[e] - q1[e])


@njit(cache=True, error_model="numpy")
def leaf_sums(points, LV, LC, todo, rule, phi, dphi, alpha, LQ, LE):
    """Sums and estimates of the leaves ``todo`` from density values at their nodes (as laid
    out by :func:`leaf_nodes`). Returns -1 - q for the first node q whose value is
    negative or not finite (or whose d(phi)/dt is not finite; nothing is then written), else 0."""
    rates = dphi.shape[0] > 0
    bad = _first_bad(phi, dphi)
    if bad < 0:
        return bad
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
        kids = (
            (ax, ay, abx, aby, cax, cay),
            (abx, aby, bx, by, bcx, bcy),
            (cax, cay, bcx, bcy, cx, cy),
            (bcx, bcy, cax, cay, abx, aby),
        )
        for kid in range(4):
            corners = kids[kid]
            for e in range(6):
                LV2[c, e] = corners[e]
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
    xs, ys, ws, phi, dphi, ex, bits = _scratch(size)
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
            _leaf_sums(todo[e], xs, ys, ws, phi, dphi, (e - e0) * LEAF_NODES, 2.0, rates, LQ, LE)
        e0 = e1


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
    if kind == KIND_GAUSSIANS or kind == KIND_NORMAL_FEATURES:  # every term visible to the nodes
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
