"""Power (weighted) partitions: the weights' check and the conventions under weights.

With weights w_i the cell of agent i is its power cell clipped to Q,

    W_i = {q in Q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j for all j},

Q cut by the power bisectors (straight lines, so the cells are convex polygons). A cell
may be empty, and a generator may lie outside its own cell. Only weight differences
matter for the cells: adding a constant c to every weight leaves them unchanged (and
lowers the cost by c times the total mass). Equal weights give the Voronoi partition.

Under weights, the fields of :class:`~coverage_env.geometry.Partition` mean:

- ``mass``, ``centroid``, ``polar_moment``, rates: those of the power cell W_i; an empty
  cell has mass 0, centroid = generator, zero rates (the zero-mass convention of
  :mod:`coverage_env.geometry.engine`), MEC = generator with radius 0, and no
  neighbours;
- ``cost_per_agent``: H_i = integral over W_i of (||q - p_i||^2 - w_i) phi, the power
  distance (f = d^2 only: weights with ``performance`` other than d^2 are rejected);
  ``cost`` their sum. The gradient is still dH/dp_i = 2 M_i (p_i - C_i): the power
  distance is continuous across cell boundaries, so the boundary terms cancel;
- ``cost_lower_bound``: sum_i (J_{W_i, C_i} - w_i M_i), the cost at p = C with the cells
  held fixed (the minimum of H over p for these cells);
- ``covering_radius``: max_i max_{q in W_i} ||q - p_i||, the farthest any point of Q is
  from the agent whose cell holds it (not the p-center cost of the points, which ignores
  weights);
- neighbours: the agents whose power bisector bounds the cell by an edge longer than
  ``1e-10 * diameter(Q)``, nearest (in distance) first;
- coincident generators (closer than ``1e-9 * diameter(Q)``): the one with the largest
  weight owns the cell (ties to the lowest index), the others get an empty cell.

The fan quadrature of a cell is rooted at the point of W_i nearest to p_i (p_i when the
cell holds it), so its triangles cover the cell once; the moments are carried over to
p_i exactly (J_{p} = J_{r} + 2 (r - p) . F_r + M ||r - p||^2). The error control of
``tol`` applies to the mass, the first moments and the second moment about that root;
the cost H_i, which may be near zero or negative, inherits an absolute error of about
``tol`` (J_i + |w_i| M_i).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["check_weights"]


def check_weights(weights: Any, n: int, alpha: float = 2.0) -> NDArray[np.float64]:
    """The weights as a contiguous (n,) float64 array (an own copy).

    Parameters
    ----------
    weights : array_like, shape (n,)
        Finite real numbers (Python or numpy scalars).
    n : int
        The number of generators.
    alpha : float
        The exponent of the performance function: weights need f = d^2.

    Raises
    ------
    ValueError
        If the weights are not (n,) finite real numbers, naming the value, or alpha != 2.
    """
    if alpha != 2.0:
        raise ValueError(
            "weights define power cells for the performance d^2 only, got performance "
            f"d^{alpha:g}; pass performance='d2' or weights=None"
        )
    try:
        raw = np.asarray(weights)
    except (TypeError, ValueError):  # ragged nested sequences
        raise ValueError(
            f"weights must be an array of {n} finite numbers, got {weights!r}"
        ) from None
    if raw.dtype.kind not in "iuf":
        raise ValueError(
            f"weights must be real numbers (an array of {n} floats), got {weights!r} "
            f"(dtype {raw.dtype})"
        )
    if raw.shape != (n,):
        raise ValueError(f"weights must have shape ({n},) (one per agent), got shape {raw.shape}")
    w = np.array(raw, dtype=np.float64, order="C", copy=True)
    bad = np.flatnonzero(~np.isfinite(w))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"weights must be finite, got weights[{i}] = {float(w[i])!r}")
    return w
