"""Power (weighted) cells (numba, cached): :func:`power_cells` (the clipper with weights,
then the partition's assembly without integrals), the fan roots the quadrature of a power
cell starts from (:func:`_fan_roots`), and :func:`power_moments`, which carries the
integrals about the roots to the generators (see :mod:`coverage_env.geometry.power`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry._k_cells import _cell_of, _clip_all, _sq
from coverage_env.geometry._k_layout import I_CELLS
from coverage_env.geometry._k_partition import _assemble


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
        o, k, px, py = _cell_of(points, offsets, i)
        if k < 3:
            continue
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
