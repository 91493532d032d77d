"""The tetrahedral rule of the 3-D engine on Gaussian mixtures, compiled (numba, cached).

:func:`gauss_leaf_sums` and :func:`gauss_leaf_pairs` are the compiled twins of
``partition3d._leaf_sums`` / ``_leaf_pairs`` for a density given by its terms (rows
(mx, my, mz, p00, p01, p02, p11, p12, p22, amp): amp exp(-(q - m)' P (q - m) / 2), P the
precision matrix), evaluated on the nodes inline: the raw sums of each leaf (mass, first
moments and int ||q - p||^2 phi about the leaf's base point p; no rates, the form is
static) and, for pairs, those on its 8 red-refinement children with the estimate
``factor`` |Q - Q2|.
"""

from __future__ import annotations

import numpy as np
from numba import njit

N_RAW3 = 9  # as partition3d._NR: mass, first moments (3), second moment, rates (4)


@njit(cache=True, error_model="numpy")
def _phi(form, x, y, z):
    v = 0.0
    for r in range(form.shape[0]):
        dx = x - form[r, 0]
        dy = y - form[r, 1]
        dz = z - form[r, 2]
        e = (
            form[r, 3] * dx * dx + form[r, 6] * dy * dy + form[r, 8] * dz * dz
            + 2.0 * (form[r, 4] * dx * dy + form[r, 5] * dx * dz + form[r, 7] * dy * dz)
        )  # fmt: skip
        v += form[r, 9] * np.exp(-0.5 * e)
    return v


@njit(cache=True, error_model="numpy")
def _tet_sums(V, px, py, pz, form, bary, w, out):
    """Add the rule's sums on the tetrahedron V (4, 3) (relative to p) to out[:5]."""
    ax = V[1, 0] - V[0, 0]
    ay = V[1, 1] - V[0, 1]
    az = V[1, 2] - V[0, 2]
    bx = V[2, 0] - V[0, 0]
    by = V[2, 1] - V[0, 1]
    bz = V[2, 2] - V[0, 2]
    cx = V[3, 0] - V[0, 0]
    cy = V[3, 1] - V[0, 1]
    cz = V[3, 2] - V[0, 2]
    vol = abs(ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)) / 6.0
    m = 0.0
    fx = 0.0
    fy = 0.0
    fz = 0.0
    s2 = 0.0
    for k in range(bary.shape[0]):
        x = (
            bary[k, 0] * V[0, 0]
            + bary[k, 1] * V[1, 0]
            + bary[k, 2] * V[2, 0]
            + bary[k, 3] * V[3, 0]
        )
        y = (
            bary[k, 0] * V[0, 1]
            + bary[k, 1] * V[1, 1]
            + bary[k, 2] * V[2, 1]
            + bary[k, 3] * V[3, 1]
        )
        z = (
            bary[k, 0] * V[0, 2]
            + bary[k, 1] * V[1, 2]
            + bary[k, 2] * V[2, 2]
            + bary[k, 3] * V[3, 2]
        )
        f = w[k] * _phi(form, px + x, py + y, pz + z)
        m += f
        fx += f * x
        fy += f * y
        fz += f * z
        s2 += f * (x * x + y * y + z * z)
    out[0] += vol * m
    out[1] += vol * fx
    out[2] += vol * fy
    out[3] += vol * fz
    out[4] += vol * s2


@njit(cache=True, error_model="numpy")
def gauss_leaf_sums(T, base, form, bary, w):
    """The rule's raw sums (L, N_RAW3) on tetrahedra T (L, 4, 3) relative to base (L, 3)."""
    L = T.shape[0]
    out = np.zeros((L, N_RAW3))
    for l in range(L):
        _tet_sums(T[l], base[l, 0], base[l, 1], base[l, 2], form, bary, w, out[l])
    return out


@njit(cache=True, error_model="numpy")
def gauss_leaf_pairs(T, base, form, bary, w, mid, child, factor):
    """(Q2 (L, N_RAW3), estimates (L, 3)): the sums on each leaf's 8 children and factor
    |Q - Q2| for the mass, the first moments (norm) and the second moment."""
    L = T.shape[0]
    Q2 = np.zeros((L, N_RAW3))
    E = np.zeros((L, 3))
    q = np.zeros(N_RAW3)
    pts = np.empty((10, 3))
    kid = np.empty((4, 3))
    for l in range(L):
        px, py, pz = base[l, 0], base[l, 1], base[l, 2]
        q[:] = 0.0
        _tet_sums(T[l], px, py, pz, form, bary, w, q)
        for v in range(4):
            for c in range(3):
                pts[v, c] = T[l, v, c]
        for e in range(6):
            for c in range(3):
                pts[4 + e, c] = 0.5 * (T[l, mid[e, 0], c] + T[l, mid[e, 1], c])
        for k in range(8):
            for v in range(4):
                for c in range(3):
                    kid[v, c] = pts[child[k, v], c]
            _tet_sums(kid, px, py, pz, form, bary, w, Q2[l])
        E[l, 0] = factor * abs(q[0] - Q2[l, 0])
        E[l, 1] = factor * np.sqrt(
            (q[1] - Q2[l, 1]) ** 2 + (q[2] - Q2[l, 2]) ** 2 + (q[3] - Q2[l, 3]) ** 2
        )
        E[l, 2] = factor * abs(q[4] - Q2[l, 4])
    return Q2, E
