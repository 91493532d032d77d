"""Compiled kernels of the sensed-knowledge step (:mod:`coverage_env.knowledge`): the raster
moments of convex cells clipped to a window about each agent, the density patch masked by
the agents' maps, and the merge of maps along the communication graph.

Every kernel does, value for value, what the array code it replaces does (the same
operations in the same order), so results are unchanged to the last bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["window_moments", "clip_squares", "mask_patch", "merge_along"]


@njit(cache=True, inline="always")
def _clip_side(xs, ys, k, cx, cy, half, axis, sign, ox_, oy_):
    """One Sutherland-Hodgman pass: the convex polygon (xs[:k], ys[:k]) clipped to the
    half-plane ``sign (v[axis] - c[axis]) <= half``, written to (ox_, oy_). Returns the new
    vertex count, or -1 when every vertex is inside (nothing written)."""
    c = cx if axis == 0 else cy
    allin = True
    for j in range(k):
        v = xs[j] if axis == 0 else ys[j]
        if sign * (v - c) - half > 0.0:
            allin = False
            break
    if allin:
        return -1
    n = 0
    for j in range(k):
        jn = j + 1 if j + 1 < k else 0
        va = xs[j] if axis == 0 else ys[j]
        vb = xs[jn] if axis == 0 else ys[jn]
        d = sign * (va - c) - half
        dn = sign * (vb - c) - half
        if d <= 0.0:
            ox_[n] = xs[j]
            oy_[n] = ys[j]
            n += 1
        if (d < 0.0 and dn > 0.0) or (d > 0.0 and dn < 0.0):
            t = d / (d - dn)
            ox_[n] = xs[j] + t * (xs[jn] - xs[j])
            oy_[n] = ys[j] + t * (ys[jn] - ys[j])
            n += 1
    return n


@njit(cache=True, inline="always")
def _scan_moments(xs, ys, k, known, bits, mp, phi, inside, ox, oy, h, unknown, out, i):
    """(w, w x, w y) sums over the pixel centres in the convex CCW polygon (xs[:k], ys[:k])
    of the density phi where ``known[mp]`` is True, ``unknown`` elsewhere inside Q, added to
    ``out[i]`` (the scanline pass of ``_env_kernels.raster_moments``); ``bits`` is ``known``
    seen as bytes."""
    H = phi.shape[0]
    W = phi.shape[1]
    x0 = xs[0]
    x1 = xs[0]
    y0 = ys[0]
    y1 = ys[0]
    for j in range(k):
        x0 = min(x0, xs[j])
        x1 = max(x1, xs[j])
        y0 = min(y0, ys[j])
        y1 = max(y1, ys[j])
    c0 = max(0, int(np.ceil((x0 - ox) / h - 0.5)))
    c1 = min(W - 1, int(np.floor((x1 - ox) / h - 0.5)))
    r0 = max(0, int(np.ceil((y0 - oy) / h - 0.5)))
    r1 = min(H - 1, int(np.floor((y1 - oy) / h - 0.5)))
    for r in range(r0, r1 + 1):
        y = oy + (r + 0.5) * h
        xl = np.inf
        xr = -np.inf
        for j in range(k):
            j2 = j + 1 if j + 1 < k else 0
            ya = ys[j]
            yb = ys[j2]
            if ya == yb or y < min(ya, yb) or y > max(ya, yb):
                continue
            x = xs[j] + (y - ya) * (xs[j2] - xs[j]) / (yb - ya)
            xl = min(xl, x)
            xr = max(xr, x)
        if xl > xr:
            continue
        lo = max(c0, int(np.ceil((xl - ox) / h - 0.5)) - 1)
        hi = min(c1, int(np.floor((xr - ox) / h - 0.5)) + 1)
        first = lo
        last = hi
        if unknown == 0.0:  # only known pixels weigh: from the row's first to its last
            while first <= hi and bits[mp, r, first] == 0:
                first += 1
            if first > hi:
                continue
            while bits[mp, r, last] == 0:
                last -= 1
        for c in range(first, last + 1):
            if not inside[r, c]:
                continue
            w = phi[r, c] if known[mp, r, c] else unknown
            if w == 0.0:
                continue
            x = ox + (c + 0.5) * h
            ok = True
            if c <= lo + 1 or c >= hi - 1:
                for j in range(k):
                    j2 = j + 1 if j + 1 < k else 0
                    ex = xs[j2] - xs[j]
                    ey = ys[j2] - ys[j]
                    if ex * (y - ys[j]) - ey * (x - xs[j]) < 0.0:
                        ok = False
                        break
            if ok:
                out[i, 0] += w
                out[i, 1] += w * x
                out[i, 2] += w * y


@njit(cache=True, nogil=True)
def window_moments(
    verts, offs, centers, half, known, maps, phi, inside, ox, oy, h, unknown, out, vmean
):
    """Raster moments of convex CCW cells, each first clipped to the square of half-side
    ``half`` about ``centers[i]`` (``half = inf``: not clipped).

    Cell i is ``verts[offs[i]:offs[i + 1]]`` and reads the map ``known[maps[i]]``: phi where
    it is True, ``unknown[i]`` elsewhere inside Q. ``out`` (m, 3) receives the (w, w x, w y)
    sums over the pixel centres in the clipped cell (times h^2 for the mass) and ``vmean``
    (m, 2) the mean of the clipped cell's vertices (NaN for a cell left without any). The
    clip is Sutherland-Hodgman on the sides x <= c_x + half, x >= c_x - half, y <= c_y +
    half, y >= c_y - half in that order, a vertex on a side kept once."""
    m = offs.shape[0] - 1
    bits = known.view(np.uint8)
    kmax = 0
    for i in range(m):
        kmax = max(kmax, offs[i + 1] - offs[i])
    cap = kmax + 5  # each pass adds at most one vertex to a convex polygon
    ax = np.empty(cap)
    ay = np.empty(cap)
    bx = np.empty(cap)
    by = np.empty(cap)
    for i in range(m):
        out[i, 0] = 0.0
        out[i, 1] = 0.0
        out[i, 2] = 0.0
        a = offs[i]
        k = offs[i + 1] - a
        for j in range(k):
            ax[j] = verts[a + j, 0]
            ay[j] = verts[a + j, 1]
        if half != np.inf and k > 0:
            k = _clip_square(ax, ay, bx, by, k, centers[i, 0], centers[i, 1], half)
        if k == 0:
            vmean[i, 0] = np.nan
            vmean[i, 1] = np.nan
            continue
        sx = 0.0
        sy = 0.0
        for j in range(k):
            sx += ax[j]
            sy += ay[j]
        vmean[i, 0] = sx / k
        vmean[i, 1] = sy / k
        if k >= 3:
            _scan_moments(
                ax, ay, k, known, bits, maps[i], phi, inside, ox, oy, h, unknown[i], out, i
            )


@njit(cache=True, nogil=True)
def mask_patch(obs, p0, k0, positions, headings, rotates, grid, known, ox, oy, h):
    """Hide, in the density patch ``obs[:, p0:p0 + k2]`` (k2 = len(grid)), the sample points
    the agent has not sensed: point g of agent i lies at ``positions[i] + R(heading_i)
    grid[g]`` (R the identity unless ``rotates``), in the raster pixel (clipped to the
    raster) whose ``known[i]`` value is ``seen``; a point not seen gets 0 unless its value
    is negative (outside Q), and ``obs[:, k0 + g]`` gets ``seen`` and not outside."""
    m = positions.shape[0]
    k2 = grid.shape[0]
    H = known.shape[1]
    W = known.shape[2]
    for i in range(m):
        px = positions[i, 0]
        py = positions[i, 1]
        c = 1.0
        s = 0.0
        if rotates:
            c = np.cos(headings[i])
            s = np.sin(headings[i])
        for g in range(k2):
            gx = grid[g, 0]
            gy = grid[g, 1]
            if rotates:
                qx = px + (c * gx - s * gy)
                qy = py + (s * gx + c * gy)
            else:
                qx = px + gx
                qy = py + gy
            col = int(np.floor((qx - ox) / h))
            row = int(np.floor((qy - oy) / h))
            col = min(max(col, 0), W - 1)
            row = min(max(row, 0), H - 1)
            seen = known[i, row, col]
            outside = obs[i, p0 + g] < 0
            if not (seen or outside):
                obs[i, p0 + g] = 0.0
            obs[i, k0 + g] = 1.0 if (seen and not outside) else 0.0


@njit(cache=True, nogil=True)
def merge_along(known, out, starts, index):
    """``out[i] = known[i] | known[j]`` over the neighbours j of i (``index[starts[i]:
    starts[i + 1]]``), reading ``known`` only (one hop). ``out`` must not be ``known``."""
    m = known.shape[0]
    n = known.shape[1] * known.shape[2]
    src = known.reshape(m, n).view(np.uint8)
    dst = out.reshape(m, n).view(np.uint8)
    for i in range(m):
        row = dst[i]
        row[:] = src[i]
        for e in range(starts[i], starts[i + 1]):
            nb = src[index[e]]
            for q in range(n):
                row[q] |= nb[q]


@njit(cache=True, inline="always")
def _clip_square(ax, ay, bx, by, k, cx, cy, half):
    """The polygon (ax[:k], ay[:k]) clipped in place to the square of half-side ``half``
    about (cx, cy) (the four passes of :func:`window_moments`); returns its vertex count."""
    for side in range(4):
        axis = 0 if side < 2 else 1
        sign = 1.0 if side % 2 == 0 else -1.0
        n = _clip_side(ax, ay, k, cx, cy, half, axis, sign, bx, by)
        if n < 0:
            continue
        for j in range(n):
            ax[j] = bx[j]
            ay[j] = by[j]
        k = n
        if k == 0:
            break
    return k


@njit(cache=True, nogil=True)
def clip_squares(verts, offs, centers, half):
    """Convex polygons (polygon i: ``verts[offs[i]:offs[i + 1]]``) each clipped to the
    square of half-side ``half`` about ``centers[i]``, the clip of :func:`window_moments`.
    Returns the clipped polygons, flat, and their offsets."""
    m = offs.shape[0] - 1
    kmax = 0
    for i in range(m):
        kmax = max(kmax, offs[i + 1] - offs[i])
    cap = kmax + 5
    ax = np.empty(cap)
    ay = np.empty(cap)
    bx = np.empty(cap)
    by = np.empty(cap)
    out = np.empty((offs[m] + 4 * m, 2))
    oo = np.zeros(m + 1, dtype=np.int64)
    for i in range(m):
        a = offs[i]
        k = offs[i + 1] - a
        for j in range(k):
            ax[j] = verts[a + j, 0]
            ay[j] = verts[a + j, 1]
        if k > 0:
            k = _clip_square(ax, ay, bx, by, k, centers[i, 0], centers[i, 1], half)
        for j in range(k):
            out[oo[i] + j, 0] = ax[j]
            out[oo[i] + j, 1] = ay[j]
        oo[i + 1] = oo[i] + k
    return out[: oo[m]].copy(), oo
