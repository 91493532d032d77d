"""Compiled kernels of the env's hot path (numba, cached on disk, compiled on first use).

- :func:`project_points`: nearest point of a convex polygon, in place;
- :func:`separate`: hold back agents that would coincide;
- :func:`patch_points`: the density patch's sample points and their inside-Q mask;
- :func:`fill_observations`: every observation block of every agent in one pass;
- :func:`egocentric_maps`: the egocentric local maps (partial knowledge) of every agent;
- :func:`advance_points`: one step of a dynamics model, fused with the projection onto Q;
- :func:`step_envs`: the whole move of B envs (finite check, :func:`advance_points`,
  :func:`separate`) in one call.

:mod:`coverage_env.dynamics`, :mod:`coverage_env.observations` and
:mod:`coverage_env.envs.core` import this module on first use only, so importing
``coverage_env`` stays cheap. Each kernel has a plain numpy twin in those modules' tests
(:func:`step_envs`: :meth:`coverage_env.dynamics.Dynamics.step`).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _outside(x, y, normals, offsets):
    """Whether (x, y) lies strictly outside the convex polygon."""
    for e in range(normals.shape[0]):
        if normals[e, 0] * x + normals[e, 1] * y - offsets[e] > 0.0:
            return True
    return False


@njit(cache=True, inline="always")
def _nearest_on_boundary(x, y, verts):
    """Nearest point of the boundary of the polygon (CCW ``verts`` (k, 2)) to (x, y)."""
    k = verts.shape[0]
    best = np.inf
    bx = x
    by = y
    for e in range(k):
        ax = verts[e, 0]
        ay = verts[e, 1]
        f = e + 1 if e + 1 < k else 0
        ex = verts[f, 0] - ax
        ey = verts[f, 1] - ay
        t = ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)
        if t < 0.0:
            t = 0.0
        elif t > 1.0:
            t = 1.0
        qx = ax + t * ex
        qy = ay + t * ey
        d = (qx - x) * (qx - x) + (qy - y) * (qy - y)
        if d < best:
            best = d
            bx = qx
            by = qy
    return bx, by


@njit(cache=True)
def project_points(pts, normals, offsets, verts, moved):
    """Project the rows of ``pts`` (N, 2) onto the convex polygon (CCW ``verts`` (k, 2),
    outward ``normals`` (k, 2), ``offsets`` (k,)) in place; ``moved`` (N,) bool is set for
    rows outside the polygon. Returns the number of moved rows."""
    n = pts.shape[0]
    count = 0
    for i in range(n):
        x = pts[i, 0]
        y = pts[i, 1]
        out = _outside(x, y, normals, offsets)
        moved[i] = out
        if not out:
            continue
        count += 1
        bx, by = _nearest_on_boundary(x, y, verts)
        pts[i, 0] = bx
        pts[i, 1] = by
    return count


SEPARATE_GRID_MIN = 128  # from this many rows separate() finds close pairs on a bucket grid


@njit(cache=True)
def _flag_close_brute(new, thr2, held):
    """Flag (in ``held``) every row not yet held that is closer than sqrt(thr2) to another
    row; all pairs. Returns the number flagged."""
    n = new.shape[0]
    changed = 0
    for i in range(n):
        if held[i]:
            continue
        for j in range(n):
            if j == i:
                continue
            dx = new[i, 0] - new[j, 0]
            dy = new[i, 1] - new[j, 1]
            if dx * dx + dy * dy < thr2:
                held[i] = True
                changed += 1
                break
    return changed


@njit(cache=True)
def _flag_close_grid(new, thr2, held):
    """:func:`_flag_close_brute` in expected O(n): the rows are sorted into a bucket grid
    whose buckets are at least sqrt(thr2) wide, so a close pair lies in adjacent buckets."""
    n = new.shape[0]
    r = np.sqrt(thr2)
    xmin = new[0, 0]
    xmax = new[0, 0]
    ymin = new[0, 1]
    ymax = new[0, 1]
    for i in range(n):
        xmin = min(xmin, new[i, 0])
        xmax = max(xmax, new[i, 0])
        ymin = min(ymin, new[i, 1])
        ymax = max(ymax, new[i, 1])
    w = xmax - xmin
    hgt = ymax - ymin
    h = max(r, np.sqrt(w * hgt / n))  # about one row per bucket, never narrower than r
    gx = max(1, int(min(w / h, 2048.0)))
    gy = max(1, int(min(hgt / h, 2048.0)))
    sx = gx / w if w > 0.0 else 0.0  # buckets are w / gx >= h wide
    sy = gy / hgt if hgt > 0.0 else 0.0
    bucket = np.empty(n, dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for i in range(n):
        bx = min(int((new[i, 0] - xmin) * sx), gx - 1)
        by = min(int((new[i, 1] - ymin) * sy), gy - 1)
        bucket[i] = by * gx + bx
        start[bucket[i] + 1] += 1
    for b in range(gx * gy):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    items = np.empty(n, dtype=np.int64)
    for i in range(n):
        items[fill[bucket[i]]] = i
        fill[bucket[i]] += 1
    changed = 0
    for i in range(n):
        if held[i]:
            continue
        bx0 = bucket[i] % gx
        by0 = bucket[i] // gx
        hit = False
        for by in range(max(0, by0 - 1), min(gy - 1, by0 + 1) + 1):
            for bx in range(max(0, bx0 - 1), min(gx - 1, bx0 + 1) + 1):
                b = by * gx + bx
                for e in range(start[b], start[b + 1]):
                    j = items[e]
                    if j == i:
                        continue
                    dx = new[i, 0] - new[j, 0]
                    dy = new[i, 1] - new[j, 1]
                    if dx * dx + dy * dy < thr2:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        if hit:
            held[i] = True
            changed += 1
    return changed


@njit(cache=True)
def separate(new, old, thr2, held):
    """While two rows of ``new`` (n, 2) are closer than sqrt(thr2), reset both to ``old``
    (those not yet reset); ``held`` (n,) bool marks the reset rows. Returns their count.

    Each round flags, from the positions at its start, every row not yet held that has
    another row that close, then resets the flagged rows. Close pairs are found over all
    pairs for small n and on a bucket grid from :data:`SEPARATE_GRID_MIN` rows (the same
    pairs either way)."""
    n = new.shape[0]
    total = 0
    if not thr2 > 0.0:
        return 0
    for _ in range(n):
        if n >= SEPARATE_GRID_MIN:
            changed = _flag_close_grid(new, thr2, held)
        else:
            changed = _flag_close_brute(new, thr2, held)
        if changed == 0:
            break
        for i in range(n):
            if held[i]:
                new[i, 0] = old[i, 0]
                new[i, 1] = old[i, 1]
        total += changed
    return total


@njit(cache=True, nogil=True)  # callers may run disjoint agent ranges on threads
def patch_points(p, cos, sin, rotates, grid, normals, offsets, tol, q, inside):
    """Sample points q (m * g, 2) = p_i + R(theta_i) grid_j and their inside mask (m * g,).

    A point is outside when ``normals[e] . q - offsets[e] > tol`` for some edge e. Only the
    edges nearer to p_i than the patch's radius (plus a margin far above rounding) can
    exclude a point of p_i's patch, so only those are tested: none for an agent deep inside
    Q, one or two near the boundary."""
    m = p.shape[0]
    g = grid.shape[0]
    k = normals.shape[0]
    rmax = 0.0
    for j in range(g):
        rmax = max(rmax, np.sqrt(grid[j, 0] * grid[j, 0] + grid[j, 1] * grid[j, 1]))
    reach = rmax * (1.0 + 1e-9) + 4.0 * tol
    near = np.empty(k, dtype=np.int64)
    for i in range(m):
        c = cos[i] if rotates else 1.0
        s = sin[i] if rotates else 0.0
        px = p[i, 0]
        py = p[i, 1]
        kn = 0
        for e in range(k):
            if offsets[e] - (normals[e, 0] * px + normals[e, 1] * py) <= reach:
                near[kn] = e
                kn += 1
        for j in range(g):
            x = px + c * grid[j, 0] - s * grid[j, 1]
            y = py + s * grid[j, 0] + c * grid[j, 1]
            r = i * g + j
            q[r, 0] = x
            q[r, 1] = y
            ok = True
            for a in range(kn):
                e = near[a]
                if normals[e, 0] * x + normals[e, 1] * y - offsets[e] > tol:
                    ok = False
                    break
            inside[r] = ok


@njit(cache=True)
def _put(out, i, col, v):
    if v > 1.0:
        v = 1.0
    elif v < -1.0:
        v = -1.0
    out[i, col] = v


@njit(cache=True, nogil=True)  # callers may run disjoint agent ranges on threads
def fill_observations(
    out,
    lay,
    p,
    vel,
    cos,
    sin,
    flags,
    verts,
    voff,
    nbi,
    noff,
    radii,
    mass,
    cen,
    patch,
    inside,
    dom_c,
    inv_pos,
    inv_d,
    inv_v,
    inv_phi,
    total_mass,
):
    """Write all observation blocks (layout in :mod:`coverage_env.observations`).

    ``lay`` int64: [position, velocity, cell, cell_mask, neighbors, neighbor_mask,
    density_patch, mass, centroid] start columns (-1 when absent), then Vmax, Nmax, k^2.
    ``flags`` int64: [has_velocity, rotates, use_radii, include_mass_centroid].
    """
    m = p.shape[0]
    vmax = lay[9]
    nmax = lay[10]
    kk = lay[11]
    has_v = flags[0] != 0
    rot = flags[1] != 0
    use_r = flags[2] != 0
    inc_mc = flags[3] != 0
    for i in range(m):
        px = p[i, 0]
        py = p[i, 1]
        c = cos[i] if rot else 1.0
        s = sin[i] if rot else 0.0
        _put(out, i, lay[0], (px - dom_c[0]) * inv_pos)
        _put(out, i, lay[0] + 1, (py - dom_c[1]) * inv_pos)
        if has_v:
            if rot:
                _put(out, i, lay[1], c)
                _put(out, i, lay[1] + 1, s)
            else:
                _put(out, i, lay[1], vel[i, 0] * inv_v)
                _put(out, i, lay[1] + 1, vel[i, 1] * inv_v)
        # cell: evenly subsampled when longer than vmax
        a = voff[i]
        cnt = voff[i + 1] - a
        for j in range(vmax):
            if j < cnt:
                loc = (j * cnt) // vmax if cnt > vmax else j
                dx = (verts[a + loc, 0] - px) * inv_d
                dy = (verts[a + loc, 1] - py) * inv_d
                _put(out, i, lay[2] + 2 * j, c * dx + s * dy)
                _put(out, i, lay[2] + 2 * j + 1, c * dy - s * dx)
                out[i, lay[3] + j] = 1.0
            else:
                out[i, lay[2] + 2 * j] = 0.0
                out[i, lay[2] + 2 * j + 1] = 0.0
                out[i, lay[3] + j] = 0.0
        # neighbours, nearest first, within the sensing radius
        if nmax > 0:
            a = noff[i]
            cnt = noff[i + 1] - a
            r2 = radii[i] * radii[i] if use_r else np.inf
            j = 0
            for e in range(cnt):
                if j >= nmax:
                    break
                q = nbi[a + e]
                dx = p[q, 0] - px
                dy = p[q, 1] - py
                if dx * dx + dy * dy > r2:
                    continue
                dx *= inv_d
                dy *= inv_d
                _put(out, i, lay[4] + 2 * j, c * dx + s * dy)
                _put(out, i, lay[4] + 2 * j + 1, c * dy - s * dx)
                out[i, lay[5] + j] = 1.0
                j += 1
            while j < nmax:
                out[i, lay[4] + 2 * j] = 0.0
                out[i, lay[4] + 2 * j + 1] = 0.0
                out[i, lay[5] + j] = 0.0
                j += 1
        if kk > 0:
            for j in range(kk):
                r = i * kk + j
                if inside[r]:
                    v = patch[r] * inv_phi
                    if not v > 0.0:  # also catches NaN
                        v = 0.0
                    _put(out, i, lay[6] + j, v)
                else:
                    out[i, lay[6] + j] = -1.0
        if inc_mc:
            fm = mass[i] / total_mass if total_mass > 0 else 0.0
            if not fm > 0.0:
                fm = 0.0
            _put(out, i, lay[7], fm)
            dx = (cen[i, 0] - px) * inv_d
            dy = (cen[i, 1] - py) * inv_d
            _put(out, i, lay[8], c * dx + s * dy)
            _put(out, i, lay[8] + 1, c * dy - s * dx)


@njit(cache=True)
def advance_points(
    kind, p, v, h, a, dt, scale0, scale1, vmax, normals, offsets, verts, out_p, out_v, out_h
):
    """One step of a dynamics model over N agents (any batch flattened), fused: clip the
    actions (N, 2) to [-1, 1], saturate (integrators), scale, integrate, project onto Q.

    ``kind``: 0 single integrator, 1 double integrator, 2 unicycle. ``(scale0, scale1)`` is
    the action scale; ``vmax`` the speed cap. Writes ``out_p`` (N, 2), ``out_v`` (N, 2)
    (realised velocity; the velocity state with the outward part zeroed at the wall for the
    double integrator) and ``out_h`` (N,). Returns the number of projected rows."""
    n = p.shape[0]
    moved = 0
    for i in range(n):
        ax = a[i, 0]
        ay = a[i, 1]
        ax = -1.0 if ax < -1.0 else (1.0 if ax > 1.0 else ax)
        ay = -1.0 if ay < -1.0 else (1.0 if ay > 1.0 else ay)
        if kind != 2:
            nrm = np.sqrt(ax * ax + ay * ay)
            if nrm > 1.0:
                ax /= nrm
                ay /= nrm
        ux = ax * scale0
        uy = ay * scale1
        hh = h[i]
        if kind == 0:
            vx = ux
            vy = uy
        elif kind == 1:
            vx = v[i, 0] + dt * ux
            vy = v[i, 1] + dt * uy
            sp = np.sqrt(vx * vx + vy * vy)
            if sp > vmax:
                vx *= vmax / sp
                vy *= vmax / sp
        else:
            hh = hh + dt * uy
            hh = (hh + np.pi) % (2.0 * np.pi) - np.pi
            vx = ux * np.cos(hh)
            vy = ux * np.sin(hh)
        x = p[i, 0] + dt * vx
        y = p[i, 1] + dt * vy
        out_h[i] = hh
        if _outside(x, y, normals, offsets):
            moved += 1
            bx, by = _nearest_on_boundary(x, y, verts)
            if kind == 1:
                nx = x - bx
                ny = y - by
                nn = np.sqrt(nx * nx + ny * ny)
                if nn > 0.0:
                    nx /= nn
                    ny /= nn
                    vn = vx * nx + vy * ny
                    if vn > 0.0:
                        vx -= vn * nx
                        vy -= vn * ny
            x = bx
            y = by
        out_p[i, 0] = x
        out_p[i, 1] = y
        if kind == 1:
            out_v[i, 0] = vx
            out_v[i, 1] = vy
        else:
            out_v[i, 0] = (x - p[i, 0]) / dt
            out_v[i, 1] = (y - p[i, 1]) / dt
    return moved


@njit(cache=True)
def step_envs(
    kind,
    p,
    v,
    h,
    a,
    dt,
    scale0,
    scale1,
    vmax,
    normals,
    offsets,
    verts,
    thr2,
    out_p,
    out_v,
    out_h,
    held,
):
    """The whole move of B envs in one call (arrays (B, n, ...)): check that every action is
    finite, then per env :func:`advance_points` and (``thr2 > 0``, n > 1) :func:`separate`
    against the old positions ``p[b]``, with the held agents' velocities zeroed (``held``
    (B, n) marks them). The one move of every env front-end.

    Returns -1, or ``b * n + i`` for the first non-finite action (env b, agent i; then
    nothing is written)."""
    B = p.shape[0]
    n = p.shape[1]
    for b in range(B):
        for i in range(n):
            if not (np.isfinite(a[b, i, 0]) and np.isfinite(a[b, i, 1])):
                return b * n + i
    for b in range(B):
        advance_points(
            kind,
            p[b],
            v[b],
            h[b],
            a[b],
            dt,
            scale0,
            scale1,
            vmax,
            normals,
            offsets,
            verts,
            out_p[b],
            out_v[b],
            out_h[b],
        )
        hb = held[b]
        for i in range(n):
            hb[i] = False
        if thr2 > 0.0 and n > 1:
            if separate(out_p[b], p[b], thr2, hb) > 0:
                for i in range(n):
                    if hb[i]:
                        out_v[b, i, 0] = 0.0
                        out_v[b, i, 1] = 0.0
    return -1


@njit(cache=True)
def pad_neighbors(nbi, off, alive, out):
    """Fixed-shape neighbour lists: row i of ``out`` (m, k) holds ``alive[nbi[j]]`` for the
    first k neighbours j of agent i (``nbi[off[i]:off[i + 1]]``, nearest first), then -1."""
    m, k = out.shape
    for i in range(m):
        lo = off[i]
        cnt = off[i + 1] - lo
        for c in range(k):
            out[i, c] = alive[nbi[lo + c]] if c < cnt else -1


@njit(cache=True)
def raster_moments(verts, offs, known, phi, inside, ox, oy, h, unknown, maps, out):
    """Mass and first moments of the believed density over convex CCW cells, by the
    midpoint rule on a raster (pixel centres ``(ox + (c + 0.5) h, oy + (r + 0.5) h)``).

    Cell i is ``verts[offs[i]:offs[i + 1]]``; it reads the map ``known[maps[i]]`` (maps
    (m,) indices into ``known`` (k, H, W)): phi where the map is True, ``unknown`` elsewhere
    inside Q. ``out`` (m, 3) receives (w, w x, w y) sums (times h^2 for the mass)."""
    H = phi.shape[0]
    W = phi.shape[1]
    m = offs.shape[0] - 1
    for i in range(m):
        a = offs[i]
        b = offs[i + 1]
        out[i, 0] = 0.0
        out[i, 1] = 0.0
        out[i, 2] = 0.0
        if b - a < 3:
            continue
        x0 = verts[a, 0]
        x1 = verts[a, 0]
        y0 = verts[a, 1]
        y1 = verts[a, 1]
        for k in range(a, b):
            x0 = min(x0, verts[k, 0])
            x1 = max(x1, verts[k, 0])
            y0 = min(y0, verts[k, 1])
            y1 = max(y1, verts[k, 1])
        c0 = max(0, int(np.ceil((x0 - ox) / h - 0.5)))
        c1 = min(W - 1, int(np.floor((x1 - ox) / h - 0.5)))
        r0 = max(0, int(np.ceil((y0 - oy) / h - 0.5)))
        r1 = min(H - 1, int(np.floor((y1 - oy) / h - 0.5)))
        mp = maps[i]
        for r in range(r0, r1 + 1):
            y = oy + (r + 0.5) * h
            # the row's chord [xl, xr] of the convex cell (scanline): pixels more than one
            # pixel inside it need no test; those near its ends get the exact edge test
            xl = np.inf
            xr = -np.inf
            for k in range(a, b):
                k2 = k + 1 if k + 1 < b else a
                ya = verts[k, 1]
                yb = verts[k2, 1]
                if ya == yb or y < min(ya, yb) or y > max(ya, yb):
                    continue
                x = verts[k, 0] + (y - ya) * (verts[k2, 0] - verts[k, 0]) / (yb - ya)
                xl = min(xl, x)
                xr = max(xr, x)
            if xl > xr:
                continue
            lo = max(c0, int(np.ceil((xl - ox) / h - 0.5)) - 1)
            hi = min(c1, int(np.floor((xr - ox) / h - 0.5)) + 1)
            for c in range(lo, hi + 1):
                if not inside[r, c]:
                    continue
                w = phi[r, c] if known[mp, r, c] else unknown
                if w == 0.0:
                    continue
                x = ox + (c + 0.5) * h
                ok = True
                if c <= lo + 1 or c >= hi - 1:
                    for k in range(a, b):
                        k2 = k + 1 if k + 1 < b else a
                        ex = verts[k2, 0] - verts[k, 0]
                        ey = verts[k2, 1] - verts[k, 1]
                        if ex * (y - verts[k, 1]) - ey * (x - verts[k, 0]) < 0.0:
                            ok = False
                            break
                if ok:
                    out[i, 0] += w
                    out[i, 1] += w * x
                    out[i, 2] += w * y


@njit(cache=True, nogil=True)
def egocentric_maps(
    pos, cos, sin, rotates, envs, known, phi, inside, ox, oy, h, inv_scale, S, K, q, R, out
):
    """The egocentric maps of every agent (see :func:`coverage_env.observations.build_maps`):
    ``out[b, i, c K K + r K + k]`` for channel c, row r (agent-frame y, upwards), column k
    (agent-frame x). Cell (r, k) averages the q x q points at agent-frame offsets
    ``-S / 2 + (r q + a + 1/2) S / (K q)`` (a < q; the same along x); a point off the raster
    counts as outside Q. Neighbour channels: the mean offset / R (agent frame) of the agents
    within R whose offsets fall in the cell (R < 0: none).

    Only the points that may land on the raster are visited (a range of point rows, and for
    each row a range of point columns, from the raster's rectangle, two points wider on
    each side): every other point is outside, so the work is O(K^2 + points on the raster)
    whatever the window's size, and the sums are those of visiting every point."""
    Bs, m = pos.shape[0], pos.shape[1]
    H, W = inside.shape
    KK = K * K
    Kq = K * q
    s = S / K
    d = s / q
    half = 0.5 * S
    qq = float(q) * float(q)  # (q * q in integers may overflow)
    w = 1.0 / qq
    x1 = ox + W * h
    y1 = oy + H * h
    cnt = np.zeros(KK, dtype=np.int64)
    hit = np.zeros(max(1, pos.shape[1]), dtype=np.int64)  # map cells holding a neighbour
    a_phi = np.zeros(KK)
    a_kn = np.zeros(KK)
    a_in = np.zeros(KK)
    for b in range(Bs):
        e = envs[b]
        sc = inv_scale[e]
        for i in range(m):
            px = pos[b, i, 0]
            py = pos[b, i, 1]
            c = cos[b, i] if rotates else 1.0
            sn = sin[b, i] if rotates else 0.0
            kn_i = known[e, i]
            phi_e = phi[e]
            a_phi[:] = 0.0
            a_kn[:] = 0.0
            a_in[:] = 0.0
            # point rows t (offset v = -half + (t + 1/2) d) whose line may meet the raster
            vlo = np.inf
            vhi = -np.inf
            for cx in (ox, x1):
                for cy in (oy, y1):
                    vv = -sn * (cx - px) + c * (cy - py)
                    vlo = min(vlo, vv)
                    vhi = max(vhi, vv)
            # rounding slack, in points, on top of the two points of margin
            sl = 2.5 + 1e-12 * (abs(px) + abs(py) + abs(ox) + abs(oy) + abs(x1) + abs(y1) + S) / d
            t0 = _point_index_range_lo(vlo, half, d, Kq, sl)
            t1 = _point_index_range_hi(vhi, half, d, Kq, sl)
            for t in range(t0, t1):
                v = -half + (t + 0.5) * d
                r = t // q
                if not rotates:
                    row = int(np.floor((py + v - oy) / h))
                    if row < 0 or row >= H:
                        continue
                    u0 = _point_index_range_lo(ox - px, half, d, Kq, sl)
                    u1 = _point_index_range_hi(x1 - px, half, d, Kq, sl)
                else:
                    # the columns u with ox <= px + c u - sn v <= x1, oy <= py + sn u + c v <= y1
                    ulo = -np.inf
                    uhi = np.inf
                    if abs(c) > 1e-12:
                        ea = (ox - px + sn * v) / c
                        eb = (x1 - px + sn * v) / c
                        ulo = max(ulo, min(ea, eb))
                        uhi = min(uhi, max(ea, eb))
                    if abs(sn) > 1e-12:
                        ea = (oy - py - c * v) / sn
                        eb = (y1 - py - c * v) / sn
                        ulo = max(ulo, min(ea, eb))
                        uhi = min(uhi, max(ea, eb))
                    if ulo > uhi + 2.0 * sl * d:
                        continue
                    u0 = _point_index_range_lo(ulo, half, d, Kq, sl)
                    u1 = _point_index_range_hi(uhi, half, d, Kq, sl)
                for uu in range(u0, u1):
                    u = -half + (uu + 0.5) * d
                    if not rotates:
                        row = int(np.floor((py + v - oy) / h))
                        col = int(np.floor((px + u - ox) / h))
                    else:
                        x = px + c * u - sn * v
                        y = py + sn * u + c * v
                        col = int(np.floor((x - ox) / h))
                        row = int(np.floor((y - oy) / h))
                    if 0 <= row < H and 0 <= col < W and inside[row, col]:
                        j0 = r * K + uu // q
                        a_in[j0] += 1.0
                        if kn_i[row, col]:
                            a_kn[j0] += 1.0
                            a_phi[j0] += phi_e[row, col]
            for j0 in range(KK):
                out[b, i, j0] = a_phi[j0] * w * sc
                out[b, i, KK + j0] = a_kn[j0] * w
                out[b, i, 2 * KK + j0] = (qq - a_in[j0]) * w
                out[b, i, 3 * KK + j0] = 0.0
                out[b, i, 4 * KK + j0] = 0.0
            if R <= 0.0:
                continue
            R2 = R * R
            nhit = 0
            for j in range(m):
                if j == i:
                    continue
                dx = pos[b, j, 0] - px
                dy = pos[b, j, 1] - py
                if dx * dx + dy * dy > R2:
                    continue
                u = c * dx + sn * dy
                v = -sn * dx + c * dy
                k = int(np.floor((u + half) / s))
                r = int(np.floor((v + half) / s))
                if 0 <= r < K and 0 <= k < K:
                    j0 = r * K + k
                    if cnt[j0] == 0:
                        hit[nhit] = j0
                        nhit += 1
                    cnt[j0] += 1
                    out[b, i, 3 * KK + j0] += u / R
                    out[b, i, 4 * KK + j0] += v / R
            for ih in range(nhit):  # the mean offset of the neighbours sharing a map cell
                j0 = hit[ih]
                n = cnt[j0]
                if n > 1:
                    out[b, i, 3 * KK + j0] /= n
                    out[b, i, 4 * KK + j0] /= n
                cnt[j0] = 0
    return out


@njit(cache=True, inline="always")
def _point_index_range_lo(lo, half, d, n, slack):
    """The first point index t (offset ``-half + (t + 1/2) d``) that may lie at or above the
    offset ``lo``, ``slack`` points early, clipped to [0, n]."""
    f = (lo + half) / d - slack
    if not f > 0.0:  # NaN or negative
        return 0
    if f >= n:
        return n
    return int(np.floor(f))


@njit(cache=True, inline="always")
def _point_index_range_hi(hi, half, d, n, slack):
    """One past the last point index that may lie at or below the offset ``hi``, ``slack``
    points late, clipped to [0, n]."""
    f = (hi + half) / d + slack
    if not f < n:  # NaN or beyond
        return n
    if f <= 0.0:
        return 0
    return int(np.ceil(f))


@njit(cache=True)
def sense_footprints(known, positions, inside, centers, ox, oy, h, half, disk, team, phi):
    """Mark in ``known`` (m, H, W) the pixels inside Q whose centres lie in each agent's
    footprint (a square of half-side ``half`` around ``positions[i]``, or with ``disk`` the
    disk of radius ``half``); with a non-empty ``team`` (H, W) also the team's map, returning
    the sum of ``phi`` over the pixels the team had not sensed before (the agents in order)."""
    H, W = inside.shape
    has_team = team.shape[0] > 0
    gained = 0.0
    hh = half * half
    for i in range(positions.shape[0]):
        x = positions[i, 0]
        y = positions[i, 1]
        # clipped as floats: a footprint far larger than the raster overflows int64
        c0 = int(min(max(np.ceil((x - half - ox) / h - 0.5), 0.0), W))
        c1 = int(max(min(np.floor((x + half - ox) / h - 0.5), W - 1.0), -1.0))
        r0 = int(min(max(np.ceil((y - half - oy) / h - 0.5), 0.0), H))
        r1 = int(max(min(np.floor((y + half - oy) / h - 0.5), H - 1.0), -1.0))
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                if not inside[r, c]:
                    continue
                if disk:
                    dx = centers[r, c, 0] - x
                    dy = centers[r, c, 1] - y
                    if not dx * dx + dy * dy <= hh:
                        continue
                known[i, r, c] = True
                if has_team and not team[r, c]:
                    team[r, c] = True
                    gained += phi[r, c]
    return gained
