"""A whole partition in one compiled call (numba, cached): the cells (:mod:`._k_cells`)
flattened, their Voronoi neighbours, minimum enclosing circles and covering radius
(:func:`_assemble`), and the integrals (:mod:`._k_moments`), packed per agent (rows in
:mod:`._k_layout`). Entry points: :func:`cells_and_integrals` (one env) and
:func:`batched_cells` with :func:`batch_stack` (B envs, GIL released).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry._k_cells import _cell_buffers, _clip, _clip_all, _sq
from coverage_env.geometry._k_layout import (
    I_CELLS,
    I_NEIGHBORS,
    MODE_FORM,
    MODE_GAUSS,
    N_S,
    OK,
    S_ERR,
    S_MECR,
    S_RADIUS,
    V_MEC,
)
from coverage_env.geometry._k_mec import _mec_xy
from coverage_env.geometry._k_moments import _finish, _integrate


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
    S[S_RADIUS], and the largest estimated relative error of a cell (max of S[S_ERR], 0 for
    no agents)."""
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
    worst = 0.0
    for i in range(n):
        worst = max(worst, S[S_ERR, i])
    return bad, verts, I, nb_idx, nodes, S, V, cover, total, lower, worst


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
    labels = np.empty(nv if mode == MODE_GAUSS else 0, dtype=np.int64)  # edge labels, flat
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
            if mode == MODE_GAUSS:
                labels[o + a] = cell_lab[i, a]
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
        rule, S[S_ERR], labels,
    )  # fmt: skip
    I[2, :] = node_off
    total, lower = _finish(points, raw, rates and (mode == MODE_FORM or mode == MODE_GAUSS), S, V)
    return vertices, I, nb_idx, nodes, S, V, cover, total, lower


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
    cx, cy, cl, cnt, used, status = _cell_buffers(n, cap)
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
