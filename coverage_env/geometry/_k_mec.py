"""Minimum enclosing circles (Welzl's algorithm, numba, cached): of a point set
(:func:`mec`), of a cell's vertex buffer (:func:`_mec_xy`, used by the partition's
assembly) and of flat cells (:func:`mec_cells`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry._k_cells import _sq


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
