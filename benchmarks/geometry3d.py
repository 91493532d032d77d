"""3-D geometry benchmark: ``python -m benchmarks.geometry3d [--rounds R]``.

Times :func:`coverage_env.geometry.partition` on a :class:`~coverage_env.ConvexPolyhedron`
(uniform density in the unit cube: cells, closed-form moments, neighbours, minimum
enclosing balls; and without the balls) beside ``scipy.spatial.Delaunay`` of the same 3-D
points (the triangulation alone), at n = 64 and n = 1000, in one run: each round times
every case once, in turn (interleaved, so that a drift of the machine hits them alike);
the table gives the median over rounds of this process's CPU time
(``time.process_time``: on a shared machine it leaves out the waits for a core) and the
ratio to Delaunay. A Gaussian row (n = 64, tol = 1e-6, the tetrahedral quadrature) is
given for scale.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from scipy.spatial import Delaunay

from coverage_env import ConvexPolyhedron
from coverage_env.densities3d import Gaussian3D
from coverage_env.geometry import partition

SIZES = (64, 1000)


def _cpu(fn: Callable[[], object], reps: int) -> float:
    t0 = time.process_time()
    for _ in range(reps):
        fn()
    return (time.process_time() - t0) / reps


def cases() -> list[tuple[str, int, Callable[[], object]]]:
    """(name, n, call) of every timed case."""
    Q = ConvexPolyhedron.unit_cube()
    rng = np.random.default_rng(0)
    out: list[tuple[str, int, Callable[[], object]]] = []
    for n in SIZES:
        x = Q.sample_uniform(rng, n)
        out.append(("partition", n, lambda x=x: partition(x, Q)))
        out.append(("partition, no balls", n, lambda x=x: partition(x, Q, compute_mec=False)))
        out.append(("scipy Delaunay", n, lambda x=x: Delaunay(x)))
    x = Q.sample_uniform(rng, 64)
    g = Gaussian3D((0.3, 0.6, 0.5), 0.05)
    out.append(("partition, Gaussian tol=1e-6", 64, lambda: partition(x, Q, g, tol=1e-6)))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.geometry3d", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args(argv)
    todo = cases()
    for _, _, fn in todo:  # compile / load the kernels, warm the caches
        fn()
    reps = {}
    for name, n, fn in todo:  # about 20 ms of work per timed burst
        one = _cpu(fn, 1)
        reps[(name, n)] = max(1, min(50, int(0.02 / max(one, 1e-6))))
    times: dict[tuple[str, int], list[float]] = {(name, n): [] for name, n, _ in todo}
    for _ in range(args.rounds):
        for name, n, fn in todo:
            times[(name, n)].append(_cpu(fn, reps[(name, n)]))
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"3-D partitions, unit cube, median of {args.rounds} interleaved rounds (CPU time)")
    print(f"{'case':32s} {'n':>5s} {'time':>10s} {'/ Delaunay':>11s}")
    for name, n, _ in todo:
        base = med.get(("scipy Delaunay", n)) if "Gaussian" not in name else None
        ratio = f"{med[(name, n)] / base:10.2f}x" if base else f"{'':>11s}"
        print(f"{name:32s} {n:5d} {med[(name, n)] * 1e3:8.2f} ms {ratio}")


if __name__ == "__main__":
    main()
