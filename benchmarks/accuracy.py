"""Accuracy of the density integrals: ``python -m benchmarks.accuracy``.

For each density of the table and n = 4, 16, 64 agents at random positions, the partition
at the default tolerance (``tol`` = 1e-6) against a reference computed independently of
the engine's quadrature:

- analytic densities and callables: a collapsed (Duffy) Gauss-Legendre product rule on a
  fan of each cell from its *first vertex* (not the generator), each triangle split into
  k x k squares of m x m nodes in the collapsed coordinates, the density called through
  its plain numpy ``__call__`` (not the compiled form). Its own error is reported: the
  largest difference between k and k / 2 (column ``ref``);
- rasters: exact. The bilinear interpolant is a polynomial of degree 2 on each raster
  square, so each cell is clipped to every square it meets (shapely) and the pieces are
  integrated with a degree-8 rule (exact for the degree-4 integrands).

Columns: the worst relative error over the cells (holding >= 1e-6 of the total mass) and
configurations of the mass, the centroid (distance over the cell radius R_i = max
||v - p_i||), the cost H_i = integral of ||q - p_i||^2 phi; ``est`` the worst estimated error
(``Partition.integration_error``); ``warned`` the cells that missed the tolerance (with a
warning) over all cells; ``true/est`` the largest ratio of the true error (the engine's
measure: mass, first moments over M R, H; cells below 1e-12 of the mass against 1e-12 of
it) to the estimate, over the cells that met the tolerance and whose error or estimate is at
least 1e-9 (below that the reference's own error and rounding dominate).

``--quick`` runs fewer configurations.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import shapely

from coverage_env import ConvexPolygon
from coverage_env.densities import (
    DensityFunction,
    EllipseRing,
    Gaussian,
    GaussianMixture,
    Line,
    MovingTarget,
    Raster,
)
from coverage_env.geometry import IntegrationWarning, partition, triangle_rule

FIG1 = ConvexPolygon.paper_fig1()
BOX = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)
PENTAGON = ConvexPolygon.regular(5, 1.0)
MASS_SHARE = 1e-6  # relative errors over cells holding at least this share of the mass
FLOOR = 1e-12  # the engine's MASS_FLOOR
RATIO_FLOOR = 1e-9  # true/est over cells whose error or estimate reaches this (below it the
# reference's own error and rounding dominate)


def _gl(m: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(m)
    return 0.5 * (x + 1.0), 0.5 * w


def duffy_integrals(cell: np.ndarray, p: np.ndarray, dens, t: float, k: int, m: int = 8):
    """Mass, first moment about p (2,), integral of ||q - p||^2 phi over a convex cell: a fan
    from the cell's first vertex, each triangle (A, B, C) mapped from the unit square by
    q = A + u (B - A) + u v (C - B) (Jacobian u * 2 area), k x k squares of m x m
    Gauss-Legendre nodes."""
    x, w = _gl(m)
    edges = np.arange(k + 1) / k
    lo, h = edges[:-1], 1.0 / k
    u = (lo[:, None] + h * x[None, :]).ravel()  # (k m,)
    wu = np.tile(w * h, k)
    U, Vv = np.meshgrid(u, u, indexing="ij")
    W = np.outer(wu, wu) * U
    U, Vv, W = U.ravel(), Vv.ravel(), W.ravel()
    out = np.zeros(4)
    a = cell[0]
    for j in range(1, cell.shape[0] - 1):
        b, c = cell[j], cell[j + 1]
        det = (b - a)[0] * (c - b)[1] - (b - a)[1] * (c - b)[0]
        q = a + U[:, None] * (b - a) + (U * Vv)[:, None] * (c - b)
        phi = np.asarray(dens(q, t), dtype=np.float64) * W * det
        r = q - p
        out += [phi.sum(), phi @ r[:, 0], phi @ r[:, 1], phi @ np.einsum("ij,ij->i", r, r)]
    return out


def raster_integrals(cell: np.ndarray, p: np.ndarray, ras: Raster):
    """The same integrals, exact for a Raster (bilinear on each grid square) whose bounds
    contain the cell: the cell clipped to each grid square, a degree-8 rule on a fan of each
    piece."""
    xmin, ymin, xmax, ymax = ras.bounds
    ny, nx = ras.values.shape
    gx = np.linspace(xmin, xmax, nx)
    gy = np.linspace(ymin, ymax, ny)
    poly = shapely.Polygon(cell)
    c0, r0, c1, r1 = poly.bounds
    i0 = max(0, int(np.searchsorted(gx, c0)) - 1)
    i1 = min(nx - 1, int(np.searchsorted(gx, c1)) + 1)
    j0 = max(0, int(np.searchsorted(gy, r0)) - 1)
    j1 = min(ny - 1, int(np.searchsorted(gy, r1)) + 1)
    boxes = [
        shapely.box(gx[i], gy[j], gx[i + 1], gy[j + 1])
        for j in range(j0, j1)
        for i in range(i0, i1)
    ]
    pieces = shapely.intersection(np.array(boxes), poly)
    bary, wts = triangle_rule()
    out = np.zeros(4)
    for pc in pieces:
        if pc.is_empty or pc.area == 0.0 or pc.geom_type != "Polygon":
            continue
        v = np.asarray(pc.exterior.coords)[:-1]
        if shapely.Polygon(v).exterior.is_ccw is False:
            v = v[::-1]
        for j in range(1, v.shape[0] - 1):
            tri = np.stack([v[0], v[j], v[j + 1]])
            area = 0.5 * (
                (tri[1] - tri[0])[0] * (tri[2] - tri[0])[1]
                - (tri[1] - tri[0])[1] * (tri[2] - tri[0])[0]
            )
            q = bary @ tri
            # the piece lies in one grid square; evaluate inside it (clamping-safe)
            phi = ras(q) * wts * area
            r = q - p
            out += [phi.sum(), phi @ r[:, 0], phi @ r[:, 1], phi @ np.einsum("ij,ij->i", r, r)]
    return out


def reference(P, dens, t: float, k: int):
    """Per-cell reference (n, 4) and, for the analytic densities, its own error (the largest
    relative difference between k and k / 2, over the measures of the table)."""
    n = P.n
    ref = np.zeros((n, 4))
    half = np.zeros((n, 4))
    for i in range(n):
        c = P.cell(i)
        if c.shape[0] < 3:
            continue
        if isinstance(dens, Raster):
            ref[i] = raster_integrals(c, P.points[i], dens)
            half[i] = ref[i]
        else:
            ref[i] = duffy_integrals(c, P.points[i], dens, t, k)
            half[i] = duffy_integrals(c, P.points[i], dens, t, max(1, k // 2))
    return ref, half


def measures(P, ref):
    """Relative errors per cell: mass, centroid / R, H (n, 3), and the engine's combined
    measure (n,) (mass, first moments over M R, J; floored at FLOOR of the total mass)."""
    n = P.n
    R = np.array([np.max(np.linalg.norm(P.cell(i) - P.points[i], axis=1)) if P.cell(i).shape[0] else 0.0 for i in range(n)])  # fmt: skip
    M = ref[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        cen_ref = P.points + ref[:, 1:3] / M[:, None]
        em = np.abs(P.mass - M) / M
        ec = np.linalg.norm(P.centroid - cen_ref, axis=1) / R
        eh = np.abs(P.cost_per_agent - ref[:, 3]) / ref[:, 3]
        floor = FLOOR * M.sum()
        mm = np.maximum(M, floor)
        first = P.mass[:, None] * (P.centroid - P.points)
        comb = np.maximum.reduce(
            [
                np.abs(P.mass - M) / mm,
                np.abs(first[:, 0] - ref[:, 1]) / (mm * R),
                np.abs(first[:, 1] - ref[:, 2]) / (mm * R),
                np.abs(P.cost_per_agent - ref[:, 3]) / np.maximum(ref[:, 3], floor * R * R),
            ]
        )
    return np.stack([em, ec, eh], axis=1), np.nan_to_num(comb, nan=0.0)


def _ring_fn(q):
    e = 1.4 * q[:, 0] ** 2 + 0.6 * q[:, 1] ** 2 - 0.3
    return np.exp(-500.0 * e * e)


def scenarios(seed: int = 0):
    """(name, domain, density, t, reference k)."""
    rng = np.random.default_rng(seed)
    means = rng.uniform(-0.8, 0.8, (32, 2))
    covs = list(rng.uniform(0.003, 0.05, 32))
    checker = (np.indices((64, 64)).sum(axis=0) % 2).astype(float)
    noise = rng.uniform(0.0, 1.0, (256, 256))
    v0 = FIG1.vertices[0]
    near_vertex = 0.97 * v0 + 0.03 * FIG1.centroid
    return [
        ("ring (callable)", PENTAGON, DensityFunction(_ring_fn), 0.0, 48),
        ("EllipseRing", BOX, EllipseRing(), 0.0, 48),
        ("paper-fig1 Gaussian", FIG1, Gaussian((0.35, 0.25), 0.1), 0.0, 8),
        ("Gaussian cov 1e-2", BOX, Gaussian((0.0, 0.0), 1e-2), 0.0, 16),
        ("Gaussian cov 1e-3", BOX, Gaussian((0.0, 0.0), 1e-3), 0.0, 32),
        ("Gaussian cov 1e-4", BOX, Gaussian((0.0, 0.0), 1e-4), 0.0, 64),
        ("Gaussian 1e-3 off-centre", BOX, Gaussian((0.55, -0.3), 1e-3), 0.0, 32),
        ("Gaussian 1e-4 off-centre", BOX, Gaussian((0.3, 0.2), 1e-4), 0.0, 64),
        ("Gaussian 1e-3 near vertex", FIG1, Gaussian(near_vertex, 1e-3), 0.0, 32),
        ("mixture of 32", BOX, GaussianMixture(means, covs), 0.0, 32),
        ("MovingTarget k=500", BOX, MovingTarget.circle(k=500.0), 0.7, 48),
        ("Line k=50", BOX, Line(), 0.0, 16),
        ("Line k=500", BOX, Line(k=500.0), 0.0, 48),
        ("Raster checker 64", BOX, Raster(checker, BOX.bounds), 0.0, 0),
        ("Raster noise 256", BOX, Raster(noise, BOX.bounds), 0.0, 0),
    ]


def run(configs: dict[int, int], only: str | None = None) -> None:
    head = (
        f"{'density':26s} {'n':>3s} {'cfg':>3s} {'mass':>8s} {'centroid':>8s} {'H_i':>8s} "
        f"{'est':>8s} {'warned':>9s} {'true/est':>8s} {'ref':>8s} {'s/part':>7s}"
    )
    print(head)
    print("-" * len(head))
    for name, dom, dens, t, k in scenarios():
        if only and only not in name:
            continue
        for n, cfgs in configs.items():
            rng = np.random.default_rng(1000 + n)
            worst = np.zeros(3)
            est = 0.0
            warned = total = 0
            ratio = 0.0
            ref_err = 0.0
            secs = 0.0
            for _ in range(cfgs):
                p = dom.sample_uniform(rng, n)
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always", IntegrationWarning)
                    t0 = time.process_time()
                    P = partition(p, dom, dens, t, compute_mec=False)
                    secs += time.process_time() - t0
                ref, half = reference(P, dens, t, k)
                rel, comb = measures(P, ref)
                big = ref[:, 0] >= MASS_SHARE * ref[:, 0].sum()
                worst = np.maximum(worst, np.nanmax(rel[big], axis=0))
                err = P.integration_error
                ok = err <= 1e-6
                warned += int((~ok).sum())
                total += n
                assert (len(caught) > 0) == bool((~ok).any())
                est = max(est, float(err.max()))
                sel = ok & (np.maximum(comb, err) >= RATIO_FLOOR)
                if sel.any():
                    ratio = max(ratio, float(np.max(comb[sel] / err[sel])))
                if k:
                    d = np.abs(ref - half)[big] / np.maximum(np.abs(ref[big]), 1e-300)
                    ref_err = max(ref_err, float(np.max(d[:, [0, 3]])))
            ref_s = f"{ref_err:8.1e}" if k else "   exact"
            print(
                f"{name:26s} {n:3d} {cfgs:3d} {worst[0]:8.1e} {worst[1]:8.1e} {worst[2]:8.1e} "
                f"{est:8.1e} {warned:4d}/{total:<4d} {ratio:8.2f} {ref_s} {secs / cfgs:7.3f}",
                flush=True,
            )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.accuracy", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true", help="2 configurations per n")
    ap.add_argument("--configs", type=int, default=10, help="configurations per n (n = 4, 16)")
    ap.add_argument("--only", default=None, help="run only densities whose name contains this")
    args = ap.parse_args(argv)
    c = 2 if args.quick else args.configs
    run({4: c, 16: c, 64: max(1, c // 2)}, args.only)


if __name__ == "__main__":
    main()
