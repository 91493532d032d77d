"""Gaussian moments by Green's theorem against the 2-D quadrature:
``python -m benchmarks.gauss_moments`` (``--quick``: fewer configurations).

For the ``paper-fig1`` density (n = 16) and the ``lpac`` density (32 Gaussian features,
n = 32), random configurations, every method on the same configuration in turn (one
sitting, alternating): ``partition`` with the fixed rule (``tol=inf``), the error-controlled
2-D quadrature of the compiled form (``engine.GAUSS_MOMENTS = False``) and the edge
integrals (the default) at ``tol`` = 1e-6 and 1e-4, and ``batched_partition`` of B = 64
envs, and the edge integrals alone (``_gauss_kernels.gauss_cells_shared`` on the same cells,
tol = 1e-6) with every cell integrating all its edges and with the two sides of each Voronoi
edge sharing its integrals, paired by their endpoints (``edge_twins``, a sort; ``partition``
shares too, paired by the clipper's edge labels, which costs almost nothing). Times: medians of this process's CPU time per call. Accuracy: the worst error over
the cells (the engine's measure: mass, first moments over M R_i, H_i, cells below 1e-12 of
the total mass against 1e-12 of it) against the collapsed Gauss product rule of
``benchmarks.accuracy`` (k = 16, independent of both methods), on the first configurations.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.accuracy import duffy_integrals, measures
from coverage_env.geometry import _gauss_kernels as gk
from coverage_env.geometry import engine, partition
from coverage_env.geometry.batched import batched_partition
from coverage_env.scenarios import get_scenario

METHODS = [
    ("fixed rule, tol=inf", np.inf, False),
    ("2-D quadrature, tol=1e-6", 1e-6, False),
    ("edge integrals, tol=1e-6", 1e-6, True),
    ("2-D quadrature, tol=1e-4", 1e-4, False),
    ("edge integrals, tol=1e-4", 1e-4, True),
]


def _cpu(fn, args: tuple, kw: dict, reps: int) -> float:
    out = []
    for _ in range(reps):
        t0 = time.process_time()
        fn(*args, **kw)
        out.append(time.process_time() - t0)
    return float(np.median(out))


def _reference(P, dens, k: int = 16) -> np.ndarray:
    rows = []
    for i in range(P.n):
        cell = P.cell(i)
        rows.append(
            duffy_integrals(cell, P.points[i], dens, 0.0, k) if cell.shape[0] >= 3 else np.zeros(4)
        )
    return np.array(rows)


def run(name: str, n: int, configs: int, checked: int, reps: int) -> None:
    sc = get_scenario(name)
    dom = sc.make_domain()
    dens = sc.make_density()
    rng = np.random.default_rng(0)
    pts = [dom.sample_uniform(rng, n) for _ in range(configs)]
    times: dict[str, list[float]] = {m[0]: [] for m in METHODS}
    worst = {m[0]: 0.0 for m in METHODS}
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
                    ref = _reference(P, dens)
                worst[label] = max(worst[label], float(measures(P, ref)[1].max()))
    print(f"\n{name}, n = {n}: partition, {configs} configurations ({checked} checked)")
    print(f"{'method':28s} {'us/call':>9s} {'worst error':>12s}")
    for label, _, _ in METHODS:
        print(f"{label:28s} {1e6 * float(np.median(times[label])):9.1f} {worst[label]:12.2e}")
    share: dict[bool, list[float]] = {False: [], True: []}
    form = np.ascontiguousarray(dens.compiled_form()[1])
    for p in pts:
        P = partition(p, dom, dens, tol=np.inf, compute_mec=False)
        v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
        raw, est = np.zeros((n, 10)), np.zeros(n)
        for s in (False, True):
            args = (p, v, o, form, False, 1e-6, raw, est, s)
            gk.gauss_cells_shared(*args)
            share[s].append(_cpu(gk.gauss_cells_shared, args, {}, reps))
    for s, label in ((False, "edge integrals alone"), (True, "  with shared edges")):
        print(f"{label:28s} {1e6 * float(np.median(share[s])):9.1f}")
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
        print(f"{label:28s} {1e6 * t / B:9.1f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    configs, checked, reps = (6, 2, 5) if args.quick else (20, 5, 15)
    run("paper-fig1", 16, configs, checked, reps)
    run("lpac", 32, configs, checked, max(3, reps // 3))


if __name__ == "__main__":
    main()
