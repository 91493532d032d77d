"""The fixed fan quadrature of the cells and the raster nodes (numba, cached).

Each cell is fan-triangulated from its generator; a fan triangle gets the s x s rule of
:func:`_subdivision`. :func:`fan_nodes` lays out those nodes for a density the caller
evaluates (mode 1); :func:`_integrate_form` sums them with a compiled form evaluated here
(mode 2, ``tol = inf``). :func:`raster_nodes` splits cells along a raster's grid lines for
its exact integrals. Shared with the error-controlled quadrature (:mod:`._k_adaptive`): the
per-edge fan triangle (:func:`_fan_edge`), the node sums (:func:`_node_sums`,
:func:`_rate_sums`), their raw layout (:func:`_store_raw`) and the density check
(:func:`_first_bad`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry._k_cells import _cell_of, _sq
from coverage_env.geometry._k_forms import _form_values, _scratch


@njit(cache=True, error_model="numpy", inline="always")
def _fan_edge(vertices, o, k, a, px, py):
    """Corners v_a and v_a+1 (cyclic) of the fan triangle (p, v_a, v_a+1) of the cell
    vertices[o : o + k], relative to p = (px, py): (x0, y0, x1, y1)."""
    b = o + (a + 1 if a + 1 < k else 0)
    return (
        vertices[o + a, 0] - px,
        vertices[o + a, 1] - py,
        vertices[b, 0] - px,
        vertices[b, 1] - py,
    )


@njit(cache=True, error_model="numpy", inline="always")
def _fan_count(vertices, o, k, px, py, s, l_ref, tab_off):
    """Nodes of the fixed fan rule on the cell vertices[o : o + k] (k >= 3) of p = (px, py)."""
    c = 0
    for a in range(k):
        x0, y0, x1, y1 = _fan_edge(vertices, o, k, a, px, py)
        sub = _subdivision(x0, y0, x1, y1, s, l_ref)
        c += tab_off[sub + 1] - tab_off[sub]
    return c


@njit(cache=True, error_model="numpy")
def _subdivision(x0, y0, x1, y1, s, l_ref):
    """Subdivision of the fan triangle (0, a, b): s, raised in proportion to its longest
    edge beyond l_ref, max(s, ceil(s * edge / l_ref)), at most 4 s."""
    e = np.sqrt(max(x0 * x0 + y0 * y0, x1 * x1 + y1 * y1, _sq(x1 - x0) + _sq(y1 - y0)))
    k = int(np.ceil(s * e / l_ref))
    return min(max(k, s), 4 * s)


@njit(cache=True, error_model="numpy")
def _integrate_form(points, vertices, offsets, kind, form, rates, table, tab_off, s, l_ref, raw):
    """Raw sums (n, 10) (see reduce_nodes, f = d^2) of the fan quadrature with the density's
    compiled form: cell by cell, the nodes of all its fan triangles are generated into
    scratch arrays, the form is evaluated on them in one vectorised pass, and the sums run
    over the nodes in the order of the node path (mode 1 + reduce_nodes)."""
    n = points.shape[0]
    size = 0
    xs, ys, ws, phi, dphi, ex, bits = _scratch(size)
    for i in range(n):
        o, k, px, py = _cell_of(points, offsets, i)
        if k < 3:
            continue
        need = _fan_count(vertices, o, k, px, py, s, l_ref, tab_off)
        if need > size:
            size = 2 * need
            xs, ys, ws, phi, dphi, ex, bits = _scratch(size)
        c = _fan_fill(vertices, o, k, px, py, s, l_ref, table, tab_off, False, xs, ys, ws, 0)
        _form_values(kind, form, px, py, xs, ys, c, rates, phi, dphi, ex, bits)
        r = (0.0, 0.0, 0.0)
        if rates:
            r = _rate_sums(xs, ys, ws, dphi, 0, c, 0.0, 0.0)
        _store_raw(raw, i, _node_sums(xs, ys, ws, phi, 0, c, 0.0, 0.0, 2.0), r)


@njit(cache=True, error_model="numpy", inline="always")
def _fan_fill(vertices, o, k, px, py, s, l_ref, table, tab_off, absolute, xs, ys, ws, c):
    """Write the nodes of the fixed fan rule on the cell vertices[o : o + k] of p = (px, py)
    at xs, ys, ws [c:] (coordinates relative to p, or absolute); returns the next free
    index."""
    for a in range(k):
        x0, y0, x1, y1 = _fan_edge(vertices, o, k, a, px, py)
        area = 0.5 * (x0 * y1 - x1 * y0)
        sub = _subdivision(x0, y0, x1, y1, s, l_ref)
        for r in range(tab_off[sub], tab_off[sub + 1]):
            la = table[r, 0]
            lb = table[r, 1]
            if absolute:
                xs[c] = px + la * x0 + lb * x1
                ys[c] = py + la * y0 + lb * y1
            else:
                xs[c] = la * x0 + lb * x1
                ys[c] = la * y0 + lb * y1
            ws[c] = area * table[r, 2]
            c += 1
    return c


@njit(cache=True, error_model="numpy")
def fan_nodes(points, vertices, offsets, table, tab_off, s, l_ref):
    """Nodes (3, N) (rows x, y, weight) and node offsets (n + 1,) of the fixed fan rule on
    the flat cells (mode 1): the fan triangle (p_i, v_a, v_a+1) gets the node table of its
    subdivision (:func:`_subdivision`)."""
    n = points.shape[0]
    node_off = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        o = offsets[i]
        k = offsets[i + 1] - o
        c = 0
        if k >= 3:
            c = _fan_count(vertices, o, k, points[i, 0], points[i, 1], s, l_ref, tab_off)
        node_off[i + 1] = node_off[i] + c
    nodes = np.empty((3, node_off[n]))
    for i in range(n):
        o, k, px, py = _cell_of(points, offsets, i)
        if k < 3:
            continue
        _fan_fill(vertices, o, k, px, py, s, l_ref, table, tab_off, True, nodes[0], nodes[1],
                  nodes[2], node_off[i])  # fmt: skip
    return nodes, node_off


@njit(cache=True, error_model="numpy", inline="always")
def _node_sums(xs, ys, ws, phi, lo, hi, ox, oy, alpha):
    """Sums over the nodes lo .. hi - 1, (x, y) = (xs - ox, ys - oy) relative to the
    generator, w = ws phi, f = d^alpha: (mass, first moments x, y, J = sum w d^2, cost
    sum w f, its gradient in p: -alpha sum w d^(alpha - 2) (x, y))."""
    d2_only = alpha == 2.0
    half = 0.5 * alpha
    s0 = 0.0
    sx = 0.0
    sy = 0.0
    sj = 0.0
    sc = 0.0
    gx = 0.0
    gy = 0.0
    for q in range(lo, hi):
        w = ws[q] * phi[q]
        x = xs[q] - ox
        y = ys[q] - oy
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
        return s0, sx, sy, sj, sj, -2.0 * sx, -2.0 * sy
    return s0, sx, sy, sj, sc, gx * -alpha, gy * -alpha


@njit(cache=True, error_model="numpy", inline="always")
def _rate_sums(xs, ys, ws, dphi, lo, hi, ox, oy):
    """Sums over the nodes lo .. hi - 1 of w dphi and w dphi (x, y), (x, y) = (xs - ox,
    ys - oy): the mass rate and the first-moment rates."""
    r0 = 0.0
    rx = 0.0
    ry = 0.0
    for q in range(lo, hi):
        wd = ws[q] * dphi[q]
        r0 += wd
        rx += wd * (xs[q] - ox)
        ry += wd * (ys[q] - oy)
    return r0, rx, ry


@njit(cache=True, error_model="numpy", inline="always")
def _store_raw(raw, i, sums, rates):
    """Row i of raw sums from the 7 sums of :func:`_node_sums` and the 3 of
    :func:`_rate_sums`."""
    for c in range(7):
        raw[i, c] = sums[c]
    for c in range(3):
        raw[i, 7 + c] = rates[c]


@njit(cache=True, error_model="numpy")
def _first_bad(phi, dphi):
    """-1 - q for the first node q whose density value is negative or not finite (or whose
    d(phi)/dt, when dphi is not empty, is not finite), else 0."""
    rates = dphi.shape[0] > 0
    for q in range(phi.shape[0]):
        if not (np.isfinite(phi[q]) and phi[q] >= 0.0):
            return -1 - q
        if rates and not np.isfinite(dphi[q]):
            return -1 - q
    return 0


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
def _clip_band(xs, ys, m, axis, cuts, j, j0, j1, ox, oy, sx, sy):
    """The convex polygon (xs, ys)[:m] clipped to band j of the sorted ``cuts`` along
    coordinate ``axis`` (cuts[j - 1] <= u <= cuts[j], the side beyond the first or the last
    cut j0, j1 of the polygon left open), written to (ox, oy) (scratch sx, sy); returns its
    vertex count."""
    for a in range(m):
        ox[a] = xs[a]
        oy[a] = ys[a]
    if j > j0:
        m = _clip_axis(ox, oy, m, axis, cuts[j - 1], True, sx, sy)
        for a in range(m):
            ox[a] = sx[a]
            oy[a] = sy[a]
    if j < j1 and m >= 3:
        m = _clip_axis(ox, oy, m, axis, cuts[j], False, sx, sy)
        for a in range(m):
            ox[a] = sx[a]
            oy[a] = sy[a]
    return m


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
                m = _clip_band(ax, ay, k, 0, gx, js, j0, j1, bx, by, sx, sy)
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
                    q = _clip_band(bx, by, m, 1, gy, rs, r0, r1, px_, py_, sx, sy)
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
