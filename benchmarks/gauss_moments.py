"""Gaussian cell moments in closed form against quadrature, and the speed goals:
``python -m benchmarks.gauss_moments`` (``--quick``: fewer configurations; ``--mpmath``:
accuracy against the mpmath reference too, slow; ``--goals``: only the goals table).

1. For the ``paper-fig1`` density (n = 16) and 32 Gaussian features on CoverageControl's
   1024 square (``scenarios.GaussianFeatures``, n = 32), random configurations, every
   method on the same configuration in turn: ``partition`` with the fixed rule
   (``tol=inf``), the error-controlled 2-D quadrature of the compiled form
   (``engine.GAUSS_MOMENTS = False``) and the engine's Gaussian mode (closed forms,
   ``_gauss_kernels``) at ``tol`` = 1e-6 and 1e-4; then the kernels alone on the same
   cells: the closed forms (each Voronoi edge once for both its cells, or every cell all its
   edges) and the edge quadrature they fall back to (``_k_gauss_quad``, the engine's Gaussian
   mode before the closed forms). Times: medians of this process's CPU time per call.
   Accuracy: the worst error over the cells in the engine's measure (mass over M, first
   moments over M R_i, H_i over H_i; cells below 1e-12 of the total against 1e-12 of it)
   against the collapsed Gauss product rule of ``benchmarks.accuracy`` (k = 16, its own
   error about 1e-10) and, with ``--mpmath``, against :func:`cell_moments_ref`.
2. The goals of issue 24, interleaved in one process (each case in turn per round, so that
   the machine's drift cancels in the per-round ratios): ``partition`` n = 16 paper-fig1
   Gaussian at tol 1e-6, the uniform density, qhull's Delaunay of the same points, and
   ``batched_partition`` of B = 256 envs (one thread) Gaussian at tol 1e-6 and uniform, per
   env. The ratios: Gaussian partition / Delaunay (goal 0.5) and batched Gaussian /
   uniform (goal 1.3), medians of the per-round ratios with their quartiles; and the
   Gaussian at tol 1e-6 over the fixed rule (``tol=inf``, the smooth scenarios' default),
   single and batched.

The reference (:func:`cell_moments_ref`, used by ``tests/coverage_env/geometry/
test_gauss_kernels_closed_forms.py``): Green's theorem along the edges in mpmath from the same
double inputs (the whitening too), the first and second moments from erf and exp at 40
digits (and more for cells far out, where the edges' terms cancel), each edge's shadow
int E d(theta) by mpmath's quadrature on pieces along which the exponent changes by at
most 1, scaled to its largest value.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from benchmarks.accuracy import duffy_integrals, measures
from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian, Uniform
from coverage_env.geometry import _gauss_kernels as gk
from coverage_env.geometry import _k_gauss_quad as gq
from coverage_env.geometry import engine, partition
from coverage_env.geometry.batched import batched_partition
from coverage_env.scenarios import GaussianFeatures

METHODS = [
    ("fixed rule, tol=inf", np.inf, False),
    ("2-D quadrature, tol=1e-6", 1e-6, False),
    ("closed forms, tol=1e-6", 1e-6, True),
    ("2-D quadrature, tol=1e-4", 1e-4, False),
    ("closed forms, tol=1e-4", 1e-4, True),
]


# --- the mpmath reference -----------------------------------------------------------------


def owen_t_ref(h: float, a: float):
    """2 pi T(h, a) in mpmath (40 digits): (exp(-h^2 / 2) / h) int_0^(a h) exp(-t^2 / 2) /
    (1 + t^2 / h^2) dt, breakpoints at the integers of t."""
    import mpmath as mp

    with mp.workdps(40):
        h = mp.mpf(h)
        a = mp.mpf(a)
        if h == 0:
            return mp.atan(a)
        b = a * h

        def f(t):
            return mp.exp(-t * t / 2) / (1 + t * t / (h * h))

        pts = [mp.mpf(0)] + [mp.mpf(k) for k in range(1, 40) if k < b] + [b]
        return mp.exp(-h * h / 2) * mp.quad(f, pts) / h


def shadow_ref(h, s0, s1):
    """int_s0^s1 h exp(-(h^2 + s^2) / 2) / (h^2 + s^2) ds in mpmath (h >= 0, s0 <= s1),
    where the integrand is within exp(-60) of its largest value on the segment, on pieces
    along which the exponent changes by at most about 1, scaled to that largest value
    (mpmath's quadrature stops on absolute errors)."""
    import mpmath as mp

    with mp.workdps(40):
        h = mp.mpf(h)
        s0 = mp.mpf(s0)
        s1 = mp.mpf(s1)
        smin = mp.mpf(0) if s0 <= 0 <= s1 else min(abs(s0), abs(s1))
        w = mp.sqrt(smin * smin + 120)
        a, b = max(s0, -w), min(s1, w)
        if a >= b or h == 0:
            return mp.mpf(0)

        def f(s):
            return h * mp.exp((smin * smin - s * s) / 2) / (h * h + s * s)

        pts = [a]
        while pts[-1] < b:
            pts.append(min(b, pts[-1] + 1 / (1 + abs(pts[-1]))))
        return mp.exp(-(h * h + smin * smin) / 2) * mp.quad(f, pts)


def edge_ref(A, B):
    """Whitened edge terms in mpmath (A, B pairs of mpf): (its angle, its shadow
    int E d(theta), int E ds, int s E ds, h, t_x, t_y) of the edge A -> B, or None when it
    has no length (erfc differences for ends on one side of the foot)."""
    import mpmath as mp

    lx, ly = B[0] - A[0], B[1] - A[1]
    L = mp.sqrt(lx * lx + ly * ly)
    if L == 0:
        return None
    tx, ty = lx / L, ly / L
    h = A[0] * ty - A[1] * tx
    s0 = A[0] * tx + A[1] * ty
    s1 = B[0] * tx + B[1] * ty
    G = mp.exp(-h * h / 2)
    r2 = mp.sqrt(2)
    if s0 >= 0:
        d0 = mp.erfc(s0 / r2) - mp.erfc(s1 / r2)
    elif s1 <= 0:
        d0 = mp.erfc(-s1 / r2) - mp.erfc(-s0 / r2)
    else:
        d0 = mp.erf(s1 / r2) - mp.erf(s0 / r2)
    zE = G * mp.sqrt(mp.pi / 2) * d0
    zS = G * (mp.exp(-s0 * s0 / 2) - mp.exp(-s1 * s1 / 2))
    ang = mp.atan2(A[0] * B[1] - A[1] * B[0], A[0] * B[0] + A[1] * B[1])
    sh = mp.sign(h) * shadow_ref(abs(h), s0, s1) if h != 0 else mp.mpf(0)
    return ang, sh, zE, zS, h, tx, ty


def _seg_d2(A, B):
    ex, ey = B[0] - A[0], B[1] - A[1]
    ll = ex * ex + ey * ey
    t = 0 if ll == 0 else min(1, max(0, -(A[0] * ex + A[1] * ey) / ll))
    x, y = A[0] + t * ex, A[1] + t * ey
    return x * x + y * y


def _whiten_mp(row):
    import mpmath as mp

    mx, my, a, b, c, amp = [mp.mpf(float(v)) for v in row[:6]]
    ev, V = mp.eigsy(mp.matrix([[a, b], [b, c]]))
    i1 = 0 if ev[0] >= ev[1] else 1
    e1 = (V[0, i1], V[1, i1])
    return (mx, my), ev[i1], ev[1 - i1], e1, (-e1[1], e1[0]), amp


def cell_moments_ref(verts, p, form) -> np.ndarray:
    """(mass, first moments about p, H about p) of the Gaussian form's full-rank terms over
    the convex CCW polygon ``verts``, by Green's theorem in mpmath from the double inputs:
    40 digits, and 40 + d^2 / (2 ln 10) for a term whose mean lies at whitened distance d
    from the cell (where the edges' terms cancel); terms that stay below the double range
    on the cell (d^2 > 1400) are left out."""
    import mpmath as mp

    out = np.zeros(4)
    for row in form:
        with mp.workdps(40):
            (mx, my), l1, l2, e1, e2, _ = _whiten_mp(row)
            zz = [(mp.sqrt(l1) * (e1[0] * (x - mx) + e1[1] * (y - my)),
                   mp.sqrt(l2) * (e2[0] * (x - mx) + e2[1] * (y - my))) for x, y in verts]  # fmt: skip
            k = len(zz)
            d2 = min(float(_seg_d2(zz[i], zz[(i + 1) % k])) for i in range(k))
        if d2 > 1400.0:
            continue
        with mp.workdps(int(40 + d2 / (2 * math.log(10)))):
            (mx, my), l1, l2, e1, e2, amp = _whiten_mp(row)
            s1, s2 = mp.sqrt(l1), mp.sqrt(l2)
            Z = [(s1 * (e1[0] * (mp.mpf(float(x)) - mx) + e1[1] * (mp.mpf(float(y)) - my)),
                  s2 * (e2[0] * (mp.mpf(float(x)) - mx) + e2[1] * (mp.mpf(float(y)) - my)))
                 for x, y in verts]  # fmt: skip
            M = X = Y = XX = YY = XY = mp.mpf(0)
            for i in range(len(Z)):
                r = edge_ref(Z[i], Z[(i + 1) % len(Z)])
                if r is None:
                    continue
                ang, sh, zE, zS, h, tx, ty = r
                M += ang - sh
                X += -ty * zE
                Y += tx * zE
                XX += -ty * (h * ty * zE + tx * zS)
                YY += tx * (-h * tx * zE + ty * zS)
                XY += -ty * (-h * tx * zE + ty * zS)
            XX += M
            YY += M
            cx, cy = mx - mp.mpf(float(p[0])), my - mp.mpf(float(p[1]))
            a1 = (e1[0] / s1, e1[1] / s1)
            a2 = (e2[0] / s2, e2[1] / s2)
            jac = amp / (s1 * s2)
            fx = cx * M + a1[0] * X + a2[0] * Y
            fy = cy * M + a1[1] * X + a2[1] * Y
            H = ((cx * cx + cy * cy) * M + 2 * (cx * a1[0] + cy * a1[1]) * X
                 + 2 * (cx * a2[0] + cy * a2[1]) * Y + (a1[0] ** 2 + a1[1] ** 2) * XX
                 + (a2[0] ** 2 + a2[1] ** 2) * YY + 2 * (a1[0] * a2[0] + a1[1] * a2[1]) * XY)  # fmt: skip
            out += np.array([float(jac * M), float(jac * fx), float(jac * fy), float(jac * H)])
    return out


def engine_errors(raw: np.ndarray, ref: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The engine's measure of raw sums (n, >= 4) against ref (n, 4) per cell: mass over M,
    first moments over M R_i, H_i over H_i; cells below 1e-12 of the total against 1e-12 of
    it (R: the cells' radii)."""
    floor = 1e-12 * ref[:, 0].sum()
    m = np.maximum(ref[:, 0], floor)
    return np.maximum.reduce([
        np.abs(raw[:, 0] - ref[:, 0]) / m,
        np.abs(raw[:, 1] - ref[:, 1]) / (m * R),
        np.abs(raw[:, 2] - ref[:, 2]) / (m * R),
        np.abs(raw[:, 3] - ref[:, 3]) / np.maximum(ref[:, 3], floor * R**2),
    ])  # fmt: skip


# --- timings ------------------------------------------------------------------------------


def _cpu(fn, args: tuple, kw: dict, reps: int) -> float:
    out = []
    for _ in range(reps):
        t0 = time.process_time()
        fn(*args, **kw)
        out.append(time.process_time() - t0)
    return float(np.median(out))


def _duffy(P, dens, k: int = 16) -> np.ndarray:
    rows = []
    for i in range(P.n):
        cell = P.cell(i)
        rows.append(
            duffy_integrals(cell, P.points[i], dens, 0.0, k) if cell.shape[0] >= 3 else np.zeros(4)
        )
    return np.array(rows)


def _mp_worst(P, dens) -> float:
    form = np.ascontiguousarray(dens.compiled_form()[1])
    ref = np.array([cell_moments_ref(P.cell(i), P.points[i], form) for i in range(P.n)])
    R = np.array([np.max(np.linalg.norm(P.cell(i) - P.points[i], axis=1)) for i in range(P.n)])
    raw = np.column_stack([P.mass, P.mass[:, None] * (P.centroid - P.points), P.cost_per_agent])
    return float(engine_errors(raw, ref, R).max())


def run(name: str, dom, dens, n: int, configs: int, checked: int, reps: int, mpm: bool) -> None:
    rng = np.random.default_rng(0)
    pts = [dom.sample_uniform(rng, n) for _ in range(configs)]
    times: dict[str, list[float]] = {m[0]: [] for m in METHODS}
    worst = {m[0]: 0.0 for m in METHODS}
    worst_mp = {m[0]: 0.0 for m in METHODS}
    for c, p in enumerate(pts):
        ref = None
        for label, tol, gauss in METHODS:
            engine.GAUSS_MOMENTS = gauss
            try:
                kw = {"tol": tol, "compute_mec": False}
                P = partition(p, dom, dens, **kw)
                times[label].append(_cpu(partition, (p, dom, dens), kw, reps))
            finally:
                engine.GAUSS_MOMENTS = True
            if c < checked:
                if ref is None:
                    ref = _duffy(P, dens)
                worst[label] = max(worst[label], float(measures(P, ref)[1].max()))
                if mpm:
                    worst_mp[label] = max(worst_mp[label], _mp_worst(P, dens))
    print(f"\n{name}, n = {n}: partition, {configs} configurations ({checked} checked)")
    head = f"{'method':34s} {'us/call':>9s} {'vs Duffy k=16':>14s}"
    print(head + (f" {'vs mpmath':>10s}" if mpm else ""))
    for label, _, _ in METHODS:
        row = f"{label:34s} {1e6 * float(np.median(times[label])):9.1f} {worst[label]:14.2e}"
        print(row + (f" {worst_mp[label]:10.2e}" if mpm else ""))
    form = np.ascontiguousarray(dens.compiled_form()[1])
    kernels = {
        "closed forms, shared edges": lambda *a: gk.gauss_cells_shared(*a, True),
        "closed forms, every edge": lambda *a: gk.gauss_cells_shared(*a, False),
        "edge quadrature, shared edges": lambda *a: gq.gauss_cells_shared(*a, True),
    }
    kt: dict[str, list[float]] = {k: [] for k in kernels}
    for p in pts:
        P = partition(p, dom, tol=np.inf, compute_mec=False)
        v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
        raw, est = np.zeros((n, 10)), np.zeros(n)
        args = (p, v, o, form, False, 1e-6, raw, est)
        for label, fn in kernels.items():
            fn(*args)
            kt[label].append(_cpu(fn, args, {}, reps))
    print("the kernels alone, tol = 1e-6 (us/call)")
    for label in kernels:
        print(f"  {label:32s} {1e6 * float(np.median(kt[label])):9.1f}")
    B = 64
    batch = np.stack([dom.sample_uniform(rng, n) for _ in range(B)])
    print(f"batched_partition, B = {B}, 1 thread (us per env)")
    for label, tol, gauss in METHODS:
        engine.GAUSS_MOMENTS = gauss
        try:
            kw = {"tol": tol, "parallel": False}
            batched_partition(batch, dom, dens, **kw)
            t = _cpu(batched_partition, (batch, dom, dens), kw, 3)
        finally:
            engine.GAUSS_MOMENTS = True
        print(f"  {label:32s} {1e6 * t / B:9.1f}")


def goals(rounds: int) -> None:
    """The speed goals of issue 24, interleaved in one process (see the module docstring)."""
    from scipy.spatial import Delaunay

    dom = ConvexPolygon.paper_fig1()
    g = Gaussian((0.35, 0.25), 0.1)
    u = Uniform()
    rng = np.random.default_rng(0)
    confs = [dom.sample_uniform(rng, 16) for _ in range(8)]
    batch = np.stack([dom.sample_uniform(rng, 16) for _ in range(256)])
    kw = {"compute_mec": False, "compute_rates": False}
    reps = 40

    def each(fn):
        def burst():
            t0 = time.process_time()
            for _ in range(reps):
                for c in confs:
                    fn(c)
            return (time.process_time() - t0) / (reps * len(confs))

        return burst

    def per_env(dens, tol):
        def burst():
            t0 = time.process_time()
            batched_partition(batch, dom, dens, tol=tol, parallel=False)
            return (time.process_time() - t0) / batch.shape[0]

        return burst

    cases = {
        "partition n=16 Gaussian, tol 1e-6": each(
            lambda c: partition(c, dom, g, 0.0, tol=1e-6, **kw)
        ),
        "partition n=16 uniform": each(lambda c: partition(c, dom, u, 0.0, **kw)),
        "qhull Delaunay n=16": each(Delaunay),
        "batched B=256 Gaussian, tol 1e-6 (per env)": per_env(g, 1e-6),
        "batched B=256 uniform (per env)": per_env(u, 1e-6),
        "partition n=16 Gaussian, fixed rule": each(
            lambda c: partition(c, dom, g, 0.0, tol=math.inf, **kw)
        ),
        "batched B=256 Gaussian, fixed rule (per env)": per_env(g, math.inf),
    }
    for fn in cases.values():  # compile, warm
        fn()
    got: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(rounds):
        for k, fn in cases.items():
            got[k].append(fn())
    print(f"\ninterleaved, {rounds} rounds (CPU us, paper-fig1 heptagon, 8 configurations)")
    print("| case | median | fastest |")
    print("|---|---|---|")
    for k, v in got.items():
        print(f"| {k} | {1e6 * float(np.median(v)):.1f} | {1e6 * min(v):.1f} |")
    keys = list(cases)
    for label, a, b, goal in (
        ("Gaussian partition / Delaunay", keys[0], keys[2], 0.5),
        ("uniform partition / Delaunay", keys[1], keys[2], None),
        ("batched Gaussian / uniform", keys[3], keys[4], 1.3),
        ("Gaussian partition, tol 1e-6 / fixed rule", keys[0], keys[5], None),
        ("batched Gaussian, tol 1e-6 / fixed rule", keys[3], keys[6], None),
    ):
        r = np.array(got[a]) / np.array(got[b])
        q1, q3 = np.quantile(r, [0.25, 0.75])
        tail = f" (goal {goal})" if goal is not None else ""
        print(f"{label}: median {np.median(r):.3f}, quartiles {q1:.3f} - {q3:.3f}{tail}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.gauss_moments", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--mpmath", action="store_true", help="accuracy against mpmath (slow)")
    ap.add_argument("--goals", action="store_true", help="only the goals table")
    ap.add_argument("--rounds", type=int, default=15, help="rounds of the goals table")
    args = ap.parse_args(argv)
    if not args.goals:
        configs, checked, reps = (6, 2, 5) if args.quick else (20, 5, 15)
        fig1 = ConvexPolygon.paper_fig1()
        run("paper-fig1", fig1, Gaussian((0.35, 0.25), 0.1), 16, configs, checked, reps,
            args.mpmath)  # fmt: skip
        box = ConvexPolygon.box(0.0, 0.0, 1024.0, 1024.0)
        feats = GaussianFeatures()(np.random.default_rng(5))
        run("32 Gaussian features", box, feats, 32, configs, min(checked, 2),
            max(3, reps // 3), args.mpmath)  # fmt: skip
    goals(args.rounds)


if __name__ == "__main__":
    main()
