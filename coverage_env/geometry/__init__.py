"""Bounded Voronoi partitions of a convex polygon, density integrals and the paper's costs.

The main entry point is :func:`partition`, which returns a :class:`Partition` (cells,
masses, centroids, H_V and its gradient, rates, minimum enclosing circles, neighbours)
in agent order; the density integrals are error-controlled to ``tol`` (default
``DEFAULT_TOL`` = 1e-6, see :mod:`coverage_env.geometry.engine`).
:mod:`coverage_env.geometry.reference` holds the slow shapely oracle. Imports go one way:
``types``, ``quadrature``, ``performance`` -> ``engine`` -> ``batched``, ``jacobian``,
``cost`` -> ``warmup``.
"""

from __future__ import annotations

from coverage_env.geometry.cost import cost_of_partition, triangulate_polygon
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
)
from coverage_env.geometry.jacobian import bisector_edges, centroid_jacobian
from coverage_env.geometry.performance import Performance
from coverage_env.geometry.prepared import Prepared
from coverage_env.geometry.quadrature import fan_node_table, triangle_rule
from coverage_env.geometry.types import Partition
from coverage_env.geometry.warmup import warmup

__all__ = [
    "Partition",
    "IntegrationWarning",
    "DEFAULT_TOL",
    "Performance",
    "Prepared",
    "partition",
    "limited_range_cell",
    "adaptive_range_cell",
    "sensed_cells",
    "cell_integrals",
    "minimum_enclosing_circle",
    "density_values",
    "warmup",
    "centroid_jacobian",
    "bisector_edges",
    "cost_of_partition",
    "triangulate_polygon",
    "triangle_rule",
    "fan_node_table",
]
