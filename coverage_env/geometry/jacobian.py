"""How the centroids of a Voronoi partition move when the generators move: dC/dP.

The centroid C_i = L_i / M_i of cell V_i (M_i = integral of phi over V_i, L_i = integral
of q phi) depends on the generators only through the boundary of V_i, and only through its
bisector edges: the edge e_ij shared with neighbour j lies on
{q : ||q - p_i||^2 = ||q - p_j||^2}. By Leibniz' rule (Cortes et al., Section 3; Lee,
Diaz-Mercado and Egerstedt, IEEE T-RO 2015, "Multirobot control using time-varying density
functions") with d_ij = ||p_j - p_i|| the outward normal speed of e_ij is
(p_j - q) . dp_j / d_ij for a motion of p_j and (q - p_i) . dp_i / d_ij for one of p_i, so

    dC_i/dp_j = (1 / M_i) integral over e_ij of phi(q) (q - C_i) (p_j - q)^T / d_ij  ds,
    dC_i/dp_i = (1 / M_i) sum over neighbours j of
                integral over e_ij of phi(q) (q - C_i) (q - p_i)^T / d_ij  ds,

and dC_i/dp_j = 0 for agents that are not Voronoi neighbours. The edges of Q do not move.
The line integrals use a composite Gauss-Legendre rule along each edge, for any density.
Together with the rate at fixed cells ``Partition.centroid_rate`` this gives the total
derivative dC/dt = dC/dP P_dot + dC/dt|_cells used by exact tracking laws.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from coverage_env.densities import Density, as_density
from coverage_env.geometry.engine import density_values
from coverage_env.geometry.types import Partition

__all__ = ["centroid_jacobian", "bisector_edges"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]

EDGE_TOLERANCE = 1e-8  # an edge is on a bisector if both ends are this close (x diameter)
REFERENCE_EDGE_FRACTION = 0.25  # as in the engine: a quarter of the bounding-box diagonal


@lru_cache(maxsize=16)
def _gauss_legendre(order: int) -> tuple[_F, _F]:
    """Nodes in [0, 1] and weights summing to 1."""
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * (x + 1.0), 0.5 * w


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def bisector_edges(partition: Partition) -> tuple[_I, _I, _F, _F]:
    """The bisector edges of every cell: which neighbour each is shared with.

    An edge of cell i lies on the bisector of (p_i, p_j) when both its ends are within
    ``1e-8 * diameter`` of that line, for a Voronoi neighbour j; the other edges lie on the
    boundary of Q.

    Returns
    -------
    owner : (m,) int64 cell i of each edge.
    other : (m,) int64 the neighbour j across it.
    start, end : (m, 2) its end points, in the CCW order of cell i.
    """
    if not isinstance(partition, Partition):
        raise ValueError(f"partition must be a Partition, got {type(partition).__name__}")
    p = partition.points
    verts = partition.vertices
    if verts.shape[0]:
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        diam = float(np.hypot(*(hi - lo)))
    else:
        diam = 1.0
    tol = EDGE_TOLERANCE * max(diam, 1e-300)
    owners: list[_I] = []
    others: list[_I] = []
    starts: list[_F] = []
    ends: list[_F] = []
    off, nbo, nbi = partition.offsets, partition.neighbor_offsets, partition.neighbor_index
    for i in range(partition.n):
        cell = verts[off[i] : off[i + 1]]
        nb = nbi[nbo[i] : nbo[i + 1]]
        if cell.shape[0] < 3 or nb.size == 0:
            continue
        a, b = cell, np.roll(cell, -1, axis=0)  # edges a[k] -> b[k]
        dp = p[nb] - p[i]  # (m, 2)
        dn = np.linalg.norm(dp, axis=1)
        unit = dp / dn[:, None]
        mid = 0.5 * (p[nb] + p[i])
        # signed distances of both ends of every edge to every bisector: (k, m)
        da = np.abs(np.einsum("kmc,mc->km", a[:, None, :] - mid[None], unit))
        db = np.abs(np.einsum("kmc,mc->km", b[:, None, :] - mid[None], unit))
        res = np.maximum(da, db)
        best = np.argmin(res, axis=1)
        hit = res[np.arange(cell.shape[0]), best] <= tol
        if not hit.any():
            continue
        owners.append(np.full(int(hit.sum()), i, dtype=np.int64))
        others.append(nb[best[hit]].astype(np.int64))
        starts.append(a[hit])
        ends.append(b[hit])
    if not owners:
        z = np.zeros(0, dtype=np.int64)
        return z, z.copy(), np.zeros((0, 2)), np.zeros((0, 2))
    return (
        np.concatenate(owners),
        np.concatenate(others),
        np.concatenate(starts),
        np.concatenate(ends),
    )


def centroid_jacobian(
    partition: Partition,
    density: Density | None = None,
    t: float | None = None,
    *,
    order: int = 8,
    subdivisions: int | None = None,
) -> _F:
    """The Jacobian dC/dP of the Voronoi centroids with respect to all generators.

    Parameters
    ----------
    partition : Partition
        The Voronoi partition (from :func:`coverage_env.geometry.partition`) whose masses
        and centroids are differentiated; it must have been computed with ``density``.
    density : Density, optional
        phi(q, t) (None: uniform 1), evaluated along the edges as the engine evaluates it.
    t : float, optional
        Time of the density; default ``partition.t``.
    order : int
        Gauss-Legendre nodes per edge piece (exact for polynomials of degree 2 order - 1
        times the integrand's degree-2 factor; the default 8 integrates a uniform density
        exactly and smooth densities to ~1e-12).
    subdivisions : int, optional
        Each edge is cut into max(1, ceil(s * length / l)) pieces, l a quarter of the
        bounding box diagonal (the engine's reference length); default
        ``density.subdivisions``. Raise it for sharply peaked densities.

    Returns
    -------
    (n, 2, n, 2) array J with ``J[i, :, j, :] = dC_i/dp_j`` (a 2 x 2 block: row = component
    of C_i, column = component of p_j); ``J.reshape(2 n, 2 n)`` is the matrix acting on the
    stacked positions (x_0, y_0, x_1, ...). Block (i, j) is zero unless j = i or j is a
    Voronoi neighbour of i. A cell of zero mass has C_i := p_i (the engine's convention),
    whose derivative is ``J[i, :, i, :] = I`` and zero elsewhere.

    Raises
    ------
    ValueError
        If ``partition`` is not a Partition, ``t`` is not finite, ``order`` or
        ``subdivisions`` is not a positive integer, or the density returns a bad value.
    """
    if not isinstance(partition, Partition):
        raise ValueError(f"partition must be a Partition, got {type(partition).__name__}")
    dens = as_density(density)
    tt = float(partition.t if t is None else t)
    if not math.isfinite(tt):
        raise ValueError(f"t must be finite, got {t!r}")
    order = _positive_int("order", order)
    s = _positive_int("subdivisions", dens.subdivisions if subdivisions is None else subdivisions)
    n = partition.n
    p = partition.points
    mass = partition.mass
    cen = partition.centroid
    J = np.zeros((n, 2, n, 2))
    dead = mass <= 0.0
    J[dead, :, dead, :] = np.eye(2)  # C_i := p_i for a zero-mass cell
    owner, other, a, b = bisector_edges(partition)
    keep = ~dead[owner]
    owner, other, a, b = owner[keep], other[keep], a[keep], b[keep]
    if owner.size == 0:
        return J
    verts = partition.vertices
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    l_ref = max(REFERENCE_EDGE_FRACTION * float(np.hypot(*(hi - lo))), 1e-300)
    length = np.linalg.norm(b - a, axis=1)
    pieces = np.maximum(1, np.ceil(s * length / l_ref)).astype(np.int64)
    x, w = _gauss_legendre(order)
    # nodes of every edge: piece k of edge e covers [k, k + 1] / pieces[e]
    edge_of_piece = np.repeat(np.arange(owner.size), pieces)
    first = np.cumsum(pieces) - pieces
    k = np.arange(edge_of_piece.size) - first[edge_of_piece]
    frac = (k[:, None] + x[None, :]) / pieces[edge_of_piece][:, None]  # (P, order)
    e = np.repeat(edge_of_piece, order)  # edge of each node
    frac = frac.ravel()
    q = a[e] + frac[:, None] * (b[e] - a[e])  # (N, 2)
    wt = np.tile(w, edge_of_piece.size) * (length[e] / pieces[e])
    phi = density_values(dens, q, tt)
    i, j = owner[e], other[e]
    d_ij = np.linalg.norm(p[j] - p[i], axis=1)
    scale = wt * phi / (d_ij * mass[i])
    r = q - cen[i]  # (N, 2) q - C_i
    blk_j = np.einsum("n,na,nb->nab", scale, r, p[j] - q)
    blk_i = np.einsum("n,na,nb->nab", scale, r, q - p[i])
    blocks = np.zeros((n, n, 2, 2))  # blocks[i, j] = dC_i/dp_j
    np.add.at(blocks, (i, j), blk_j)
    np.add.at(blocks, (i, i), blk_i)
    J += blocks.transpose(0, 2, 1, 3)
    return J
