"""The result type of :func:`coverage_env.geometry.partition`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Partition"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Partition:
    """A bounded Voronoi partition of a convex domain and its integrals, in agent order.

    From ``partition(..., weights=w)`` the cells are power cells (possibly empty, not always
    holding their generator) and H_i integrates the power distance ||q - p_i||^2 - w_i; what
    each field then means (cost_lower_bound, covering_radius, empty cells) is listed in
    :mod:`coverage_env.geometry.power`.

    Cells are stored flat for speed: cell i is ``vertices[offsets[i]:offsets[i+1]]``,
    counter-clockwise; :attr:`cells` gives the list view. Neighbours likewise:
    ``neighbor_index[neighbor_offsets[i]:neighbor_offsets[i+1]]``, nearest first.

    Attributes
    ----------
    points : (n, 2) generators p_i.
    t : time at which the density was integrated.
    vertices : (V, 2) all cell vertices, flat; offsets : (n + 1,) int64.
    mass : (n,) M_i = integral of phi over V_i.
    centroid : (n, 2) C_i; for a zero-mass cell (M_i == 0) C_i := p_i.
    cost_per_agent : (n,) H_i = integral of f(||q - p_i||) phi over V_i.
    cost : H_V = sum of cost_per_agent.
    polar_moment : (n,) J_{V_i, C_i}, the polar moment about the centroid.
    cost_lower_bound : H_V,1 = sum of polar_moment (critical value of H_V for f = d^2).
    gradient : (n, 2) dH_V/dp_i, eq. (2); 2 M_i (p_i - C_i) for f = d^2.
    mass_rate : (n,) dM_i/dt at fixed cells; centroid_rate : (n, 2) dC_i/dt at fixed cells.
    mec_center : (n, 2), mec_radius : (n,) minimum enclosing circle of each cell.
    covering_radius : max over q in Q of min_i ||q - p_i|| (the p-center cost).
    neighbor_index : (E,) int64, neighbor_offsets : (n + 1,) int64 Voronoi adjacency.
    integration_error : (n,) estimated relative error of each cell's integrals (the largest
        over mass, first moments and cost; see :mod:`coverage_env.geometry.engine`): 0 for
        closed forms, ``inf`` where not estimated (``tol=inf``); None from the shapely
        reference, which integrates with the fixed rule.
    """

    points: _F
    t: float
    vertices: _F
    offsets: _I
    mass: _F
    centroid: _F
    cost_per_agent: _F
    cost: float
    polar_moment: _F
    cost_lower_bound: float
    gradient: _F
    mass_rate: _F
    centroid_rate: _F
    mec_center: _F
    mec_radius: _F
    covering_radius: float
    neighbor_index: _I
    neighbor_offsets: _I
    integration_error: _F | None = None

    @property
    def n(self) -> int:
        return int(self.points.shape[0])

    @property
    def cells(self) -> list[_F]:
        """List of n CCW vertex arrays (k_i, 2) (views into :attr:`vertices`)."""
        o = self.offsets
        return [self.vertices[o[i] : o[i + 1]] for i in range(self.n)]

    @property
    def neighbors(self) -> list[_I]:
        """List of n arrays of Voronoi neighbour indices, nearest first."""
        o = self.neighbor_offsets
        return [self.neighbor_index[o[i] : o[i + 1]] for i in range(self.n)]

    def cell(self, i: int) -> _F:
        return self.vertices[self.offsets[i] : self.offsets[i + 1]]
