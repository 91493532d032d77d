"""Geometry engine benchmark: ``python -m benchmarks.geometry``.

Prints the median time of :func:`coverage_env.geometry.partition` for n = 4 ... 1024
agents with a uniform density, the paper's Figure-1-like Gaussian and the ellipse
ring of Figure 2, beside the shapely reference and the qhull Delaunay floor, then the
accuracy of the fixed rule and of the error-controlled quadrature, and compile times.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
import shapely
from scipy.spatial import Delaunay

from coverage_env import ConvexPolygon
from coverage_env.densities import EllipseRing, Gaussian, Uniform
from coverage_env.geometry import partition, warmup

SIZES = (4, 16, 64, 256, 1024)


def _median_time(fn, repeats: int, budget: float = 1.0) -> float:
    fn()
    times = []
    start = time.perf_counter()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - start > budget and len(times) >= 3:
            break
    return float(np.median(times))


def _fmt(sec: float) -> str:
    if sec < 1e-3:
        return f"{sec * 1e6:7.1f} us"
    return f"{sec * 1e3:7.2f} ms"


def scenarios():
    """(name, domain, density) of the benchmark."""
    fig1 = ConvexPolygon.paper_fig1()
    box = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)
    return [
        ("uniform", fig1, Uniform()),
        ("gaussian", fig1, Gaussian(mean=(0.35, 0.25), cov=0.1)),
        ("ring", box, EllipseRing()),
    ]


def _shapely_cells(p: np.ndarray, dom: ConvexPolygon) -> None:
    """Cells, areas and centroids with shapely: ordered Voronoi polygons clipped to Q."""
    q = shapely.Polygon(dom.vertices)
    cells = shapely.intersection(
        np.asarray(
            shapely.voronoi_polygons(shapely.MultiPoint(p), extend_to=q, ordered=True).geoms
        ),
        q,
    )
    shapely.area(cells)
    shapely.centroid(cells)


def timing_table(repeats: int, sizes=SIZES, reference_max: int = 64) -> None:
    """Median times. ``shapely``: ordered Voronoi polygons clipped to Q with areas and
    centroids only (no integrals of the density); ``reference``: the full shapely oracle
    (every integral, brute-force MECs), up to ``reference_max`` agents."""
    rng = np.random.default_rng(0)
    head = (
        f"{'density':9s} {'n':>5s} {'fast':>10s} {'shapely':>10s} {'reference':>10s} "
        f"{'delaunay':>10s}"
    )
    print(head)
    print("-" * len(head))
    for name, dom, dens in scenarios():
        for n in sizes:
            p = dom.sample_uniform(rng, n)
            fast = _median_time(lambda p=p, d=dens, q=dom: partition(p, q, d), repeats)
            shp = _median_time(lambda p=p, q=dom: _shapely_cells(p, q), repeats) if n >= 2 else 0
            if n <= reference_max:
                ref = _median_time(
                    lambda p=p, d=dens, q=dom: partition(p, q, d, method="reference"),
                    3,
                    budget=2.0,
                )
                ref_s = _fmt(ref)
            else:
                ref_s = "-"
            dl = _median_time(lambda p=p: Delaunay(p), repeats) if n >= 3 else float("nan")
            print(
                f"{name:9s} {n:5d} {_fmt(fast):>10s} {_fmt(shp):>10s} {ref_s:>10s} {_fmt(dl):>10s}"
            )


def accuracy_table() -> None:
    """Relative errors of mass, centroid (over the cell radius) and cost of the fixed rule at
    s = 1..8 (``tol=inf``) and of the default error-controlled quadrature (``tol`` = 1e-6),
    against the engine at tol = 1e-10 (see ``benchmarks.accuracy`` for an independent
    reference)."""
    import math
    import warnings

    rng = np.random.default_rng(1)
    print("\naccuracy vs tol=1e-10 (max over cells with >= 1e-6 of the mass)")
    head = f"{'density':9s} {'n':>4s} {'rule':>9s} {'mass':>9s} {'centroid':>9s} {'cost':>9s}"
    print(head)
    print("-" * len(head))
    for name, dom, dens in scenarios()[1:]:
        for n in (4, 16, 64):
            p = dom.sample_uniform(rng, n)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ref = partition(p, dom, dens, subdivisions=8, tol=1e-10, compute_mec=False)
            size = np.array([np.max(np.linalg.norm(c - p[i], axis=1)) for i, c in enumerate(ref.cells)])  # fmt: skip
            big = ref.mass > 1e-6 * ref.mass.sum()  # cells holding a non-negligible share
            rules = [(f"s={s}", {"subdivisions": s, "tol": math.inf}) for s in (1, 2, 4, 8)]
            for label, kw in rules + [("tol=1e-6", {})]:
                P = partition(p, dom, dens, compute_mec=False, **kw)  # type: ignore[arg-type]
                em = np.max(np.abs(P.mass - ref.mass)[big] / ref.mass[big])
                ec = np.max(np.linalg.norm(P.centroid - ref.centroid, axis=1)[big] / size[big])
                eh = np.max(
                    np.abs(P.cost_per_agent - ref.cost_per_agent)[big] / ref.cost_per_agent[big]
                )
                print(f"{name:9s} {n:4d} {label:>9s} {em:9.2e} {ec:9.2e} {eh:9.2e}")


def compile_times() -> None:
    """Cold compile (empty cache) and cached load of all kernels, in fresh processes."""
    code = (
        "import time; t=time.perf_counter(); from coverage_env.geometry import warmup; warmup(); "
        "print(time.perf_counter()-t)"
    )
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        cold = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        warm = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    print(
        f"\nwarmup(): cold compile {float(cold.stdout):.2f} s, cached load {float(warm.stdout):.2f} s"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.geometry", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--no-reference", action="store_true")
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--no-compile", action="store_true")
    args = ap.parse_args(argv)
    warmup()
    timing_table(args.repeats, reference_max=0 if args.no_reference else 64)
    if not args.no_accuracy:
        accuracy_table()
    if not args.no_compile:
        compile_times()


if __name__ == "__main__":
    main()
