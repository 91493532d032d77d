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
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["triangle_rule", "fan_node_table", "stacked_tables", "RULE_DEGREE", "RULE_SIZE"]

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


@lru_cache(maxsize=32)
def fan_node_table(s: int) -> NDArray[np.float64]:
    """Node table (16 s^2, 3) of (la, lb, weight) for the s x s subdivision of the fan triangle
    (p, p + a, p + b): node = p + la * a + lb * b, weights sum to 1.

    Raises
    ------
    ValueError
        If ``s`` is not a positive integer.
    """
    if int(s) != s or s < 1:
        raise ValueError(f"subdivisions must be a positive integer, got {s!r}")
    s = int(s)
    bary, w = triangle_rule()
    # sub-triangle corners in (la, lb) coordinates of the parent triangle
    subs = []
    for i in range(s):
        for j in range(s - i):
            a = np.array([i, j]) / s
            subs.append((a, a + (1.0 / s, 0.0), a + (0.0, 1.0 / s)))
            if j < s - i - 1:
                subs.append((a + (1.0 / s, 0.0), a + (1.0 / s, 1.0 / s), a + (0.0, 1.0 / s)))
    out = np.empty((len(subs) * RULE_SIZE, 3))
    for k, (c0, c1, c2) in enumerate(subs):
        pts = bary[:, :1] * c0 + bary[:, 1:2] * c1 + bary[:, 2:3] * c2  # (16, 2)
        out[k * RULE_SIZE : (k + 1) * RULE_SIZE, :2] = pts
        out[k * RULE_SIZE : (k + 1) * RULE_SIZE, 2] = w / (s * s)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=16)
def stacked_tables(s: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The node tables of subdivisions 0 .. 4 s stacked (M, 3), and offsets (4 s + 2,): the
    table of subdivision k is rows ``offsets[k]:offsets[k + 1]`` (subdivision 0 is empty)."""
    fan_node_table(s)  # validates s
    s = int(s)
    tabs = [np.zeros((0, 3))] + [fan_node_table(k) for k in range(1, 4 * s + 1)]
    off = np.zeros(len(tabs) + 1, dtype=np.int64)
    off[1:] = np.cumsum([t.shape[0] for t in tabs])
    # left writable: the compiled kernels are specialised on array types, read-only included
    return np.ascontiguousarray(np.concatenate(tabs)), off
