"""Public geometry API (reference-backed while the compiled engine lands)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry.performance import PerformanceLike
from coverage_env.geometry.reference import (
    fan_integrals,
    reference_cells,
    reference_mec,
    reference_partition,
)
from coverage_env.geometry.types import Partition

_F = NDArray[np.float64]


def partition(
    points: ArrayLike,
    domain: ConvexPolygon,
    density: Density | None = None,
    t: float = 0.0,
    *,
    performance: PerformanceLike = "d2",
    subdivisions: int | None = None,
    method: str = "fast",
    compute_mec: bool = True,
    compute_rates: bool = True,
) -> Partition:
    """Bounded Voronoi partition of ``domain`` by ``points`` and its integrals."""
    if method not in ("fast", "reference"):
        raise ValueError(f"method must be 'fast' or 'reference', got {method!r}")
    return reference_partition(
        np.asarray(points, dtype=np.float64),
        domain,
        density,
        t,
        performance=performance,
        subdivisions=subdivisions,
        compute_mec=compute_mec,
        compute_rates=compute_rates,
    )


def limited_range_cell(i: int, points: ArrayLike, domain: ConvexPolygon, radius: float) -> _F:
    """W(p_i, R) of eq. (5)."""
    return reference_cells(
        np.asarray(points, dtype=np.float64), domain, radius=radius, algorithm="halfplanes"
    )[i]


def adaptive_range_cell(
    i: int, points: ArrayLike, domain: ConvexPolygon, r0: float | None = None
) -> tuple[_F, float]:
    """Grow R from r0 by doubling until R >= 2 max_v ||p_i - v||; returns (cell, R)."""
    R = float(r0) if r0 is not None else 0.1 * domain.diameter
    p = domain.validate_points(points)
    while True:
        cell = limited_range_cell(i, p, domain, R)
        rho = float(np.max(np.linalg.norm(cell - p[i], axis=1))) if cell.shape[0] else 0.0
        if R >= 2.0 * rho:
            return cell, R
        R *= 2.0


def sensed_cells(
    points: ArrayLike, domain: ConvexPolygon, radius: float | str
) -> tuple[_F, NDArray[np.int64], _F]:
    """All cells W(p_i, R): (vertices (V, 2), offsets (n + 1,), radii (n,))."""
    p = domain.validate_points(points)
    cells, radii = [], []
    for i in range(p.shape[0]):
        if radius == "adaptive":
            c, r = adaptive_range_cell(i, p, domain)
        else:
            c, r = limited_range_cell(i, p, domain, float(radius)), float(radius)
        cells.append(c)
        radii.append(r)
    offsets = np.zeros(p.shape[0] + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([c.shape[0] for c in cells])
    return np.concatenate(cells), offsets, np.array(radii)


def cell_integrals(
    vertices: ArrayLike,
    offsets: ArrayLike,
    generators: ArrayLike,
    density: Density | None = None,
    t: float = 0.0,
    subdivisions: int | None = None,
) -> tuple[_F, _F, _F, _F, _F]:
    """mass (n,), centroid (n, 2), second moment about the generator (n,), mass_rate (n,),
    centroid_rate (n, 2) of given CCW cells."""
    dens = as_density(density)
    v = np.asarray(vertices, dtype=np.float64)
    o = np.asarray(offsets, dtype=np.int64)
    g = np.asarray(generators, dtype=np.float64)
    s = int(dens.subdivisions if subdivisions is None else subdivisions)
    n = g.shape[0]
    mass, cen, polar, mr, cr = np.zeros(n), g.copy(), np.zeros(n), np.zeros(n), np.zeros((n, 2))
    for i in range(n):
        m, first, pol, _, _, md, fd = fan_integrals(v[o[i] : o[i + 1]], g[i], dens, t, s, 2.0)
        mass[i], polar[i] = m, pol
        if m > 0:
            cen[i] = g[i] + first / m
            mr[i] = md
            cr[i] = (fd - md * first / m) / m
    return mass, cen, polar, mr, cr


def minimum_enclosing_circle(points: ArrayLike) -> tuple[_F, float]:
    """Exact minimum enclosing circle (center (2,), radius)."""
    return reference_mec(np.asarray(points, dtype=np.float64))


def warmup() -> None:
    """Compile the engine's kernels (no-op for the reference)."""
