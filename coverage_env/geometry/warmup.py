"""Compile (or load from numba's cache) every geometry kernel ahead of use."""

from __future__ import annotations

import numpy as np

from coverage_env.domain import ConvexPolygon
from coverage_env.geometry.batched import batched_partition
from coverage_env.geometry.engine import (
    adaptive_range_cell,
    cell_integrals,
    density_values,
    limited_range_cell,
    minimum_enclosing_circle,
    partition,
    sensed_cells,
)

__all__ = ["warmup"]


def warmup() -> None:
    """Compile (or load from numba's cache) every kernel by running tiny examples."""
    from coverage_env.densities import Gaussian, MovingTarget

    q = ConvexPolygon.unit_square()
    for n in (3, 40):
        pts = (np.arange(2 * n).reshape(n, 2) * 0.618034 % 1.0) * 0.9 + 0.05
        partition(pts, q)
        partition(pts, q, Gaussian((0.5, 0.5), 0.1))
        partition(pts, q, MovingTarget.circle((0.5, 0.5), 0.2), performance=("power", 3.0))
        partition(pts, q, weights=np.linspace(0.0, 0.01, n))
    v, o, r = sensed_cells(pts, q, 0.3, return_neighbors=True)[:3]
    sensed_cells(pts, q, "adaptive")
    limited_range_cell(0, pts, q, 0.3)
    adaptive_range_cell(0, pts, q)
    cell_integrals(v, o, pts)
    cell_integrals(v, o, pts, Gaussian((0.5, 0.5), 0.1))
    minimum_enclosing_circle(pts)
    density_values(Gaussian((0.5, 0.5), 0.1), pts)
    batch = np.stack([pts, pts[::-1].copy()])
    for threaded in (False, True):
        batched_partition(batch, q, parallel=threaded)
        batched_partition(batch, q, Gaussian((0.5, 0.5), 0.1), parallel=threaded)
