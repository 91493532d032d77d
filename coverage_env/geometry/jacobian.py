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
The line integrals use a composite Gauss-Legendre rule along each edge, for any density;
for a :class:`~coverage_env.densities.Raster` the pieces also end at its grid lines (between
them the integrand is a polynomial, which the rule integrates exactly).
Together with the rate at fixed cells ``Partition.centroid_rate`` this gives the total
derivative dC/dt = dC/dP P_dot + dC/dt|_cells used by exact tracking laws.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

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
MAX_ORDER = 64  # Gauss-Legendre nodes per edge piece


@lru_cache(maxsize=16)
def _gauss_legendre(order: int) -> tuple[_F, _F]:
    """Nodes in [0, 1] and weights summing to 1."""
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * (x + 1.0), 0.5 * w


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def bisector_edges(partition: Partition, weights: Any = None) -> tuple[_I, _I, _F, _F]:
    """The bisector edges of every cell: which neighbour each is shared with.

    An edge of cell i lies on the bisector of (p_i, p_j) when both its ends are within
    ``1e-8 * diameter`` of that line, for a Voronoi neighbour j (the closest such line when
    several are that close); the other edges lie on the boundary of Q. With ``weights`` (the
    power weights the partition was computed with) the lines are the power bisectors
    ``(q - (p_i + p_j) / 2) . (p_j - p_i) = (w_i - w_j) / 2``.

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
    off = np.asarray(partition.offsets, dtype=np.int64)
    nbo = np.asarray(partition.neighbor_offsets, dtype=np.int64)
    nbi = np.asarray(partition.neighbor_index, dtype=np.int64)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    if verts.shape[0] == 0 or nbi.size == 0:
        return empty
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    tol = EDGE_TOLERANCE * max(float(np.hypot(*(hi - lo))), 1e-300)
    # every edge k -> k + 1 of every cell (cyclically), with its cell
    count = np.diff(off)
    cell_of = np.repeat(np.arange(partition.n), count)
    nxt = np.arange(verts.shape[0]) + 1
    last = off[1:] - 1
    nxt[last[count > 0]] = off[:-1][count > 0]
    a, b = verts, verts[nxt]
    # (edge, candidate neighbour) pairs: each edge against every neighbour of its cell
    deg = np.diff(nbo)[cell_of]
    pair_edge = np.repeat(np.arange(verts.shape[0]), deg)
    if pair_edge.size == 0:
        return empty
    first = np.cumsum(deg) - deg
    rank = np.arange(pair_edge.size) - first[pair_edge]
    i = cell_of[pair_edge]
    j = nbi[nbo[i] + rank]
    dp = p[j] - p[i]
    dist = np.linalg.norm(dp, axis=1)
    unit = dp / dist[:, None]
    mid = 0.5 * (p[j] + p[i])
    if weights is not None:  # the power bisector is the midpoint line moved along unit
        w = _check_jacobian_weights(weights, partition.n)
        mid = mid + ((w[i] - w[j]) / (2.0 * dist))[:, None] * unit
    da = np.abs(np.einsum("mc,mc->m", a[pair_edge] - mid, unit))
    db = np.abs(np.einsum("mc,mc->m", b[pair_edge] - mid, unit))
    res = np.maximum(da, db)
    # the best candidate of each edge (the pairs of one edge are contiguous)
    has = deg > 0
    best = np.minimum.reduceat(res, first[has])
    full = np.full(verts.shape[0], np.inf)
    full[has] = best
    at_best = np.flatnonzero(res == full[pair_edge])
    _, pick = np.unique(pair_edge[at_best], return_index=True)
    head = at_best[pick]
    hit = head[res[head] <= tol]
    e = pair_edge[hit]
    return (
        cell_of[e].astype(np.int64),
        j[hit].astype(np.int64),
        np.ascontiguousarray(a[e]),
        np.ascontiguousarray(b[e]),
    )


def _check_jacobian_weights(weights: Any, n: int) -> _F:
    from coverage_env.geometry.power import check_weights

    return check_weights(weights, n)


def _grid_pieces(a: _F, b: _F, pieces: _I, grid: tuple[_F, _F]) -> tuple[_I, _F, _F]:
    """The pieces [s0, s1] (fractions of each edge a -> b) of the uniform split into
    ``pieces`` further cut where the edge crosses a grid line x = X or y = Y: every piece
    lies between consecutive lines. Returns (edge of each piece, s0, s1), edges in order."""
    gx, gy = grid
    owners, lo, hi = [], [], []
    for i in range(a.shape[0]):
        cuts = [np.arange(int(pieces[i]) + 1) / pieces[i]]
        for c, lines in ((0, gx), (1, gy)):
            d = b[i, c] - a[i, c]
            if d != 0.0:
                s = (lines - a[i, c]) / d
                cuts.append(s[(s > 0.0) & (s < 1.0)])
        bp = np.unique(np.concatenate(cuts))
        bp = bp[np.r_[True, np.diff(bp) > 1e-14]]
        bp[-1] = 1.0
        owners.append(np.full(bp.size - 1, i, dtype=np.int64))
        lo.append(bp[:-1])
        hi.append(bp[1:])
    return np.concatenate(owners), np.concatenate(lo), np.concatenate(hi)


def _check_every_neighbour_has_an_edge(
    partition: Partition, owner: _I, other: _I, weighted: bool
) -> None:
    """``ValueError`` when a neighbour pair (i, j) of cells of positive mass shares no
    edge on the bisector of (p_i, p_j): the cells are not those of the points (a power
    partition needs its weights)."""
    n = partition.n
    nbo = np.asarray(partition.neighbor_offsets, dtype=np.int64)
    nbi = np.asarray(partition.neighbor_index, dtype=np.int64)
    i = np.repeat(np.arange(n), np.diff(nbo))
    ok = (partition.mass[i] > 0.0) & (partition.mass[nbi] > 0.0)
    want = np.unique(i[ok] * n + nbi[ok])
    have = np.unique(owner * n + other)
    missing = np.setdiff1d(want, have)
    if missing.size:
        a, b = divmod(int(missing[0]), n)
        hint = (
            "the weights do not match the partition"
            if weighted
            else "a power partition (partition(..., weights=w)) needs weights=w here"
        )
        raise ValueError(
            f"cells {a} and {b} are neighbours but share no edge on the bisector of their "
            f"points: {hint}"
        )


def centroid_jacobian(
    partition: Partition,
    density: Density | None = None,
    t: float | None = None,
    *,
    order: int = 8,
    subdivisions: int | None = None,
    sparse: bool = False,
    weights: Any = None,
) -> Any:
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
    sparse : bool
        Return the (2 n, 2 n) matrix as a ``scipy.sparse.csr_array`` (about 14 n 2 x 2
        blocks are non-zero) instead of the dense (n, 2, n, 2) array.
    weights : array_like, shape (n,), optional
        The power weights of a power partition (``partition(..., weights=w)``): its edges
        lie on the power bisectors, whose normal speeds are those of the bisectors (the
        formulas above hold unchanged). A partition whose cells are not bounded by the
        bisectors of its points (a power partition without its ``weights``) is refused.

    Returns
    -------
    (n, 2, n, 2) array J with ``J[i, :, j, :] = dC_i/dp_j`` (a 2 x 2 block: row = component
    of C_i, column = component of p_j); ``J.reshape(2 n, 2 n)`` is the matrix acting on the
    stacked positions (x_0, y_0, x_1, ...), which ``sparse=True`` returns in CSR form.
    Block (i, j) is zero unless j = i or j is a Voronoi neighbour of i. A cell of zero mass
    has C_i := p_i (the engine's convention), whose derivative is ``J[i, :, i, :] = I`` and
    zero elsewhere.

    Raises
    ------
    ValueError
        If ``partition`` is not a Partition, ``t`` is not finite, ``order`` or
        ``subdivisions`` is not a positive integer (``order`` at most ``MAX_ORDER``), the
        weights are not (n,) finite numbers, a neighbour pair shares no bisector edge, or
        the density returns a bad value.
    """
    if not isinstance(partition, Partition):
        raise ValueError(f"partition must be a Partition, got {type(partition).__name__}")
    dens = as_density(density)
    tt = float(partition.t if t is None else t)
    if not math.isfinite(tt):
        raise ValueError(f"t must be finite, got {t!r}")
    order = _positive_int("order", order)
    if order > MAX_ORDER:
        raise ValueError(f"order must be at most {MAX_ORDER} (nodes per edge piece), got {order}")
    s = _positive_int("subdivisions", dens.subdivisions if subdivisions is None else subdivisions)
    n = partition.n
    rows, cols, blocks = _blocks(partition, dens, tt, order, s, weights)
    if sparse:
        from scipy.sparse import coo_array

        r = (2 * rows[:, None, None] + np.arange(2)[None, :, None]).repeat(2, axis=2)
        c = (2 * cols[:, None, None] + np.arange(2)[None, None, :]).repeat(2, axis=1)
        m = coo_array((blocks.ravel(), (r.ravel(), c.ravel())), shape=(2 * n, 2 * n))
        return m.tocsr()  # duplicates summed
    J = np.zeros((n, 2, n, 2))  # J[i, :, j, :] = dC_i/dp_j
    flat = rows * n + cols
    for u in range(2):
        for v in range(2):
            J[:, u, :, v] = np.bincount(flat, weights=blocks[:, u, v], minlength=n * n).reshape(
                n, n
            )
    return J


def _blocks(
    partition: Partition, dens: Density, t: float, order: int, s: int, weights: Any = None
) -> tuple[_I, _I, _F]:
    """The non-zero 2 x 2 blocks (rows i, columns j, values (m, 2, 2)); repeated (i, j)
    pairs are to be summed."""
    p = partition.points
    mass = partition.mass
    cen = partition.centroid
    dead = np.flatnonzero(mass <= 0.0)  # C_i := p_i for a zero-mass cell
    rows, cols, vals = [dead], [dead], [np.broadcast_to(np.eye(2), (dead.size, 2, 2))]
    owner, other, a, b = bisector_edges(partition, weights)
    _check_every_neighbour_has_an_edge(partition, owner, other, weights is not None)
    keep = mass[owner] > 0.0
    owner, other, a, b = owner[keep], other[keep], a[keep], b[keep]
    if owner.size:
        verts = partition.vertices
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        l_ref = max(REFERENCE_EDGE_FRACTION * float(np.hypot(*(hi - lo))), 1e-300)
        length = np.linalg.norm(b - a, axis=1)
        pieces = np.maximum(1, np.ceil(s * length / l_ref)).astype(np.int64)
        x, w = _gauss_legendre(order)
        # nodes of every edge: piece k of edge e covers [k, k + 1] / pieces[e]
        grid = dens.grid_lines() if hasattr(dens, "grid_lines") else None
        if grid is None:
            edge_of_piece = np.repeat(np.arange(owner.size), pieces)
            first = np.cumsum(pieces) - pieces
            k = np.arange(edge_of_piece.size) - first[edge_of_piece]
            frac = ((k[:, None] + x[None, :]) / pieces[edge_of_piece][:, None]).ravel()
            e = np.repeat(edge_of_piece, order)  # edge of each node
            wt = np.tile(w, edge_of_piece.size) * (length[e] / pieces[e])
        else:  # a raster: pieces also end at the grid lines (smooth between them)
            edge_of_piece, s0, s1 = _grid_pieces(a, b, pieces, grid)
            first = np.flatnonzero(np.r_[True, edge_of_piece[1:] != edge_of_piece[:-1]])
            frac = (s0[:, None] + x[None, :] * (s1 - s0)[:, None]).ravel()
            e = np.repeat(edge_of_piece, order)
            wt = np.tile(w, edge_of_piece.size) * length[e] * np.repeat(s1 - s0, order)
        q = a[e] + frac[:, None] * (b[e] - a[e])  # (N, 2)
        phi = density_values(dens, q, t)
        i, j = owner[e], other[e]
        scale = wt * phi / (np.linalg.norm(p[j] - p[i], axis=1) * mass[i])
        r = (q - cen[i]) * scale[:, None]  # (N, 2) weighted q - C_i
        # sum the nodes of each edge (contiguous): one block per (edge, side)
        starts = (first * order).astype(np.intp)
        blk_j = np.add.reduceat(r[:, :, None] * (p[j] - q)[:, None, :], starts, axis=0)
        blk_i = np.add.reduceat(r[:, :, None] * (q - p[i])[:, None, :], starts, axis=0)
        rows += [owner, owner]
        cols += [other, owner]
        vals += [blk_j, blk_i]
    return (
        np.concatenate(rows).astype(np.int64),
        np.concatenate(cols).astype(np.int64),
        np.concatenate(vals),
    )
