"""Cell integrals (numba, cached): the closed-form uniform moments, the dispatch over the
integration modes (:func:`_integrate`), the reduction of density values on nodes
(:func:`reduce_nodes`) and the raw per-cell sums to the packed per-agent outputs
(:func:`_finish`). Entry points: :func:`integrate_cells` (given cells), :func:`reduce_nodes`,
:func:`finish`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry import _gauss_kernels as _gk  # resolved when compiled
from coverage_env.geometry._k_adaptive import _adaptive_form, _gauss_fallback
from coverage_env.geometry._k_cells import _cell_of
from coverage_env.geometry._k_layout import (
    MODE_FORM,
    MODE_GAUSS,
    MODE_SKIP,
    MODE_UNIFORM,
    N_RAW,
    N_S,
    S_COST,
    S_ERR,
    S_JP,
    S_MASS,
    S_MRATE,
    S_POLAR,
    V_CENTROID,
    V_CRATE,
    V_GRAD,
)
from coverage_env.geometry._k_quad import (
    _fan_edge,
    _first_bad,
    _integrate_form,
    _node_sums,
    _rate_sums,
    _store_raw,
    fan_nodes,
)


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
def finish(points, raw, err, rates, S, V):
    """:func:`_finish` of raw sums computed from leaves, with the error estimates err (n,)."""
    S[S_ERR, :] = err
    return _finish(points, raw, rates, S, V)


@njit(cache=True, error_model="numpy", inline="always")
def _store_d2(raw, i, s0, sx, sy, sj):
    """Row i of raw sums (see ``_k_moments.reduce_nodes``) for f = d^2 from the mass s0,
    first moments (sx, sy) and J = sj about the generator: the cost is J, its gradient
    -2 (sx, sy)."""
    raw[i, 0] = s0
    raw[i, 1] = sx
    raw[i, 2] = sy
    raw[i, 3] = sj
    raw[i, 4] = sj
    raw[i, 5] = -2.0 * sx
    raw[i, 6] = -2.0 * sy


@njit(cache=True, error_model="numpy")
def _uniform_moments(points, vertices, offsets, value, raw):
    """Raw sums (n, 10) of the closed-form moments of a uniform density ``value`` over the
    flat cells about their generators, f = d^2 (polygon moments by the shoelace formulas)."""
    n = points.shape[0]
    for i in range(n):
        o, k, px, py = _cell_of(points, offsets, i)
        if k < 3:
            continue
        a0 = 0.0
        sx = 0.0
        sy = 0.0
        jj = 0.0
        for a in range(k):
            x0, y0, x1, y1 = _fan_edge(vertices, o, k, a, px, py)
            cr = x0 * y1 - x1 * y0
            a0 += cr
            sx += (x0 + x1) * cr
            sy += (y0 + y1) * cr
            jj += cr * (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1)
        _store_d2(raw, i, value * a0 / 2.0, value * sx / 6.0, value * sy / 6.0, value * jj / 12.0)


@njit(cache=True, error_model="numpy")
def _integrate(
    points, vertices, offsets, mode, value, table, tab_off, s, l_ref, kind, form, rates, tol, rule,
    err, labels,
):  # fmt: skip
    """mode 0: raw sums (n, 10) of the closed-form uniform moments (density ``value``,
    :func:`_uniform_moments`), f = d^2. mode 1: fan quadrature nodes (3, N) (rows x, y,
    weight), node offsets (n + 1,) (:func:`._k_quad.fan_nodes`). mode 2: raw sums of that
    quadrature with the compiled form (kind, form) of the density
    (:func:`._k_quad._integrate_form`; rates too when ``rates``), or with a finite ``tol`` the
    error-controlled quadrature (:func:`._k_adaptive._adaptive_form`). mode 3: nothing.
    mode 4: raw sums of a Gaussian form by Green's theorem to ``tol`` (:mod:`._gauss_kernels`).

    err (n,) receives the relative error estimate of each cell: 0 for the closed form, inf
    for a fixed rule (not estimated). labels (V,): the clipper's edge labels of the flat
    cells (mode 4 shares each Voronoi edge's integrals between its two cells), or (0,)."""
    n = points.shape[0]
    raw = np.zeros((n, N_RAW))
    node_off = np.zeros(n + 1, dtype=np.int64)
    nodes = np.empty((3, 0))
    if mode == MODE_SKIP:
        err[:] = 0.0
    elif mode == MODE_GAUSS:
        if _gk.gauss_cells(points, vertices, offsets, form, rates, tol, raw, err, labels) > 0:
            _gauss_fallback(points, vertices, offsets, form, rates, s, l_ref, tol, rule, raw, err)
    elif mode == MODE_FORM:
        if np.isfinite(tol):
            _adaptive_form(points, vertices, offsets, kind, form, rates, s, l_ref, tol, rule, raw,
                           err)  # fmt: skip
        else:
            err[:] = np.inf
            _integrate_form(points, vertices, offsets, kind, form, rates, table, tab_off, s, l_ref,
                            raw)  # fmt: skip
    elif mode == MODE_UNIFORM:
        err[:] = 0.0
        _uniform_moments(points, vertices, offsets, value, raw)
    else:  # MODE_NODES
        err[:] = np.inf
        nodes, node_off = fan_nodes(points, vertices, offsets, table, tab_off, s, l_ref)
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
        rule, S[S_ERR], np.zeros(0, dtype=np.int64),
    )  # fmt: skip
    V = np.zeros((4, n, 2))
    _finish(points, raw, rates, S, V)
    return nodes, node_off, S, V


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
    bad = _first_bad(phi, dphi)
    if bad < 0:
        return bad, 0.0, 0.0
    raw = np.zeros((n, N_RAW))
    xs = nodes[0]
    ys = nodes[1]
    ws = nodes[2]
    for i in range(n):
        px = points[i, 0]
        py = points[i, 1]
        lo = node_off[i]
        hi = node_off[i + 1]
        r = (0.0, 0.0, 0.0)
        if rates:
            r = _rate_sums(xs, ys, ws, dphi, lo, hi, px, py)
        _store_raw(raw, i, _node_sums(xs, ys, ws, phi, lo, hi, px, py, alpha), r)
    total, lower = _finish(points, raw, rates, S, V)
    return 0, total, lower
