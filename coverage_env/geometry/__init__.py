"""Bounded Voronoi partitions of a convex polygon, density integrals and the paper's costs.

The main entry point is :func:`partition`, which returns a :class:`Partition` (cells,
masses, centroids, H_V and its gradient, rates, minimum enclosing circles, neighbours)
in agent order; the density integrals are error-controlled to ``tol`` (default
``DEFAULT_TOL`` = 1e-6, see :mod:`coverage_env.geometry.engine`).
:mod:`coverage_env.geometry.reference` holds the slow shapely oracle.
"""

from __future__ import annotations

from coverage_env.geometry.engine import (
    DEFAULT_TOL,
    IntegrationWarning,
    adaptive_range_cell,
    cell_integrals,
    density_values,
    limited_range_cell,
    minimum_enclosing_circle,
    partition,
    sensed_cells,
    warmup,
)
from coverage_env.geometry.performance import Performance
from coverage_env.geometry.quadrature import fan_node_table, triangle_rule
from coverage_env.geometry.types import Partition

__all__ = [
    "Partition",
    "IntegrationWarning",
    "DEFAULT_TOL",
    "Performance",
    "partition",
    "limited_range_cell",
    "adaptive_range_cell",
    "sensed_cells",
    "cell_integrals",
    "minimum_enclosing_circle",
    "density_values",
    "warmup",
    "triangle_rule",
    "fan_node_table",
]
