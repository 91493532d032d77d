"""Quadrature on triangles: the symmetric 16-point degree-8 rule and fan node tables.

The rule is Dunavant's degree-8 rule (Lyness and Jespersen's 16-point formula):
one centroid point, three orbits of type (a, a, 1 - 2a) and one orbit of type
(a, b, 1 - a - b), with positive weights and all points inside the triangle. The
values below were refined to 20 digits by solving the moment equations, so the rule
integrates every monomial of degree <= 8 over a triangle exactly to rounding.

Cells are fan-triangulated from their generator: the triangle (p, v_k, v_k+1) is
written as ``p + la * (v_k - p) + lb * (v_k+1 - p)`` and a node table lists
(la, lb, weight) for all nodes of the s x s subdivision of that triangle, weights
summing to 1 (multiply by the triangle's area).

The error-controlled quadrature of the engine pairs the rule on a triangle with the same
rule on its four midpoint children (:func:`leaf_rule`): their difference estimates the
error of the rule on the triangle.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from coverage_env.densities import MAX_SUBDIVISIONS  # bound of a declared or requested s

__all__ = [
    "triangle_rule",
    "fan_node_table",
    "stacked_tables",
    "leaf_rule",
    "degree4_rule",
    "check_subdivisions",
    "RULE_DEGREE",
    "RULE_SIZE",
    "MAX_SUBDIVISIONS",
]

RULE_DEGREE = 8
RULE_SIZE = 16

_W0 = 0.14431560767778734572
_S21 = (  # (weight, a) for the orbit (a, a, 1 - 2a)
    (0.0950916342672846244, 0.45929258829272325164),
    (0.10321737053471830578, 0.17056930775176021847),
    (0.032458497623198025584, 0.050547228317030936154),
)
_S111 = (0.027230314174434964499, 0.26311282963463774797, 0.0083947774099576162672)


@lru_cache(maxsize=1)
def _rule() -> NDArray[np.float64]:
    rows = [(1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, _W0)]
    for w, a in _S21:
        c = 1.0 - 2.0 * a
        rows += [(a, a, c, w), (a, c, a, w), (c, a, a, w)]
    w, a, b = _S111
    c = 1.0 - a - b
    for l1, l2, l3 in ((a, b, c), (b, a, c), (a, c, b), (c, a, b), (b, c, a), (c, b, a)):
        rows.append((l1, l2, l3, w))
    r = np.array(rows, dtype=np.float64)
    r.setflags(write=False)
    return r


def triangle_rule() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The 16-point degree-8 rule: barycentric coordinates (16, 3) and weights (16,) summing
    to 1 (integral over a triangle T = area(T) * sum_k w_k f(sum_j lambda_kj T_j))."""
    r = _rule()
    return r[:, :3], r[:, 3]


def check_subdivisions(s: object) -> int:
    """``s`` as an int in 1 .. ``MAX_SUBDIVISIONS``.

    The subdivision is a starting hint of the error-controlled quadrature (the engine refines
    further where its error estimate asks for it), so large values buy nothing: they are
    refused instead of building node tables of 16 (4 s)^3 / 3 rows.

    Raises
    ------
    ValueError
        If ``s`` is not an integer in that range.
    """
    if isinstance(s, bool) or not isinstance(s, (int, np.integer, float, np.floating)):
        raise ValueError(f"subdivisions must be a positive integer, got {s!r}")
    if int(s) != s or s < 1:
        raise ValueError(f"subdivisions must be a positive integer, got {s!r}")
    if s > MAX_SUBDIVISIONS:
        raise ValueError(
            f"subdivisions must be at most {MAX_SUBDIVISIONS} (a starting hint: the quadrature "
            f"refines itself to its tolerance), got {s!r}"
        )
    return int(s)


def _sub_corners(s: int) -> NDArray[np.float64]:
    """Corners (s^2, 3, 2) in (la, lb) coordinates of the s x s regular subdivision of the
    triangle (0, e_a, e_b), in the order of the node tables (row i, column j: the upright
    triangle, then the inverted one)."""
    i, j = np.triu_indices(s)  # pairs with i <= j; map to (i, j - i) so that i + j' < s
    jj = j - i
    order = np.lexsort((jj, i))
    i, jj = i[order], jj[order]
    a = np.stack([i, jj], axis=1) / s
    h = 1.0 / s
    up = np.stack([a, a + (h, 0.0), a + (0.0, h)], axis=1)  # (s(s+1)/2, 3, 2)
    has_down = jj < s - i - 1
    down = np.stack([a + (h, 0.0), a + (h, h), a + (0.0, h)], axis=1)
    # interleave: up, down (if any) in row-major order
    out = np.empty((s * s, 3, 2))
    pos = np.arange(i.shape[0]) + np.concatenate([[0], np.cumsum(has_down)[:-1]])
    out[pos] = up
    out[pos[has_down] + 1] = down[has_down]
    return out


def _rule_on(corners: NDArray[np.float64], scale: float) -> NDArray[np.float64]:
    """The 16-point rule mapped onto each triangle of ``corners`` (m, 3, 2): rows (la, lb, w)
    with weights ``w * scale`` (m * 16, 3)."""
    bary, w = triangle_rule()
    pts = np.einsum("rk,mkd->mrd", bary, corners)  # (m, 16, 2)
    out = np.empty((corners.shape[0], RULE_SIZE, 3))
    out[:, :, :2] = pts
    out[:, :, 2] = w * scale
    return out.reshape(-1, 3)


@lru_cache(maxsize=MAX_SUBDIVISIONS * 4)
def fan_node_table(s: int) -> NDArray[np.float64]:
    """Node table (16 s^2, 3) of (la, lb, weight) for the s x s subdivision of the fan triangle
    (p, p + a, p + b): node = p + la * a + lb * b, weights sum to 1.

    ``s`` may be up to ``4 * MAX_SUBDIVISIONS`` (the engine raises the subdivision of long
    triangles up to 4 s).

    Raises
    ------
    ValueError
        If ``s`` is not a positive integer of at most ``4 * MAX_SUBDIVISIONS``.
    """
    if isinstance(s, bool) or not isinstance(s, (int, np.integer, float, np.floating)):
        raise ValueError(f"subdivisions must be a positive integer, got {s!r}")
    if int(s) != s or s < 1 or s > 4 * MAX_SUBDIVISIONS:
        raise ValueError(
            f"subdivisions must be a positive integer of at most {4 * MAX_SUBDIVISIONS}, got {s!r}"
        )
    s = int(s)
    out = _rule_on(_sub_corners(s), 1.0 / (s * s))
    out.setflags(write=False)
    return out


_P4 = ((0.223381589678011, 0.445948490915965), (0.109951743655322, 0.091576213509771))


@lru_cache(maxsize=1)
def degree4_rule() -> NDArray[np.float64]:
    """Dunavant's 6-point degree-4 rule (Strang and Fix) as a fan table (6, 3) of
    (la, lb, weight), weights summing to 1: exact for the polynomial pieces of a raster's
    bilinear interpolant times |q - p|^2 (degree 4)."""
    rows = []
    for w, a in _P4:
        c = 1.0 - 2.0 * a
        rows += [(a, a, w), (a, c, w), (c, a, w)]
    out = np.array(rows, dtype=np.float64)
    out[:, 2] /= out[:, 2].sum()  # the published weights sum to 1 within 1e-15
    return np.ascontiguousarray(out)


@lru_cache(maxsize=1)
def leaf_rule() -> NDArray[np.float64]:
    """The rule pair of the error estimate (80, 3) of (la, lb, weight) on a triangle
    (A, B, C), node = A + la (B - A) + lb (C - A): rows 0..15 the 16-point rule on the
    triangle, rows 16..79 the same rule on its four midpoint children (weights summing to 1
    in each half). The children are, in this order, (A, mAB, mCA), (mAB, B, mBC),
    (mCA, mBC, C), (mBC, mCA, mAB), all counter-clockwise like the parent."""
    A, B, C = np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])
    mab, mbc, mca = 0.5 * (A + B), 0.5 * (B + C), 0.5 * (C + A)
    kids = np.array([(A, mab, mca), (mab, B, mbc), (mca, mbc, C), (mbc, mca, mab)])
    parent = _rule_on(np.array([(A, B, C)]), 1.0)
    out = np.ascontiguousarray(np.concatenate([parent, _rule_on(kids, 0.25)]))
    return out


@lru_cache(maxsize=16)
def stacked_tables(s: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The node tables of subdivisions 0 .. 4 s stacked (M, 3), and offsets (4 s + 2,): the
    table of subdivision k is rows ``offsets[k]:offsets[k + 1]`` (subdivision 0 is empty)."""
    s = check_subdivisions(s)
    tabs = [np.zeros((0, 3))] + [fan_node_table(k) for k in range(1, 4 * s + 1)]
    off = np.zeros(len(tabs) + 1, dtype=np.int64)
    off[1:] = np.cumsum([t.shape[0] for t in tabs])
    # left writable: the compiled kernels are specialised on array types, read-only included
    return np.ascontiguousarray(np.concatenate(tabs)), off
