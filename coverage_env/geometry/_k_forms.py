"""Densities' compiled forms evaluated in the kernels (numba, cached).

:func:`_form_values` gives phi (and d(phi)/dt) of a compiled form
(``coverage_env.densities.KIND_*``) on a block of nodes in vectorised passes, with the
exponential of :func:`_exp_inplace` (which ``_gauss_kernels`` uses too); :func:`form_at` is
the entry point for values at given points (``geometry.density_values``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coverage_env.geometry._k_layout import KIND_GAUSSIANS, KIND_NORMAL_FEATURES, KIND_RING

_LOG2E = 1.4426950408889634
_LN2_HI = 0.6931471803691238  # ln 2 split for the range reduction (Cody and Waite)
_LN2_LO = 1.9082149292705877e-10
_EXP_MIN = -708.0  # below this exp() returns 0 (the true value is < 3.3e-308)
_EXP_MAX = 709.0


@njit(cache=True, error_model="numpy", inline="always")
def _scratch(size):
    """Scratch arrays of ``size`` nodes for :func:`_form_values`: coordinates xs, ys, weights
    ws, values phi, dphi, and the exponent buffers ex, bits."""
    return (np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size),
            np.empty(size), np.empty(size, dtype=np.int64))  # fmt: skip


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _exp_inplace(x, bits, m):
    """x[:m] <- exp(x[:m]) (relative error ~2e-16; 0 below ``_EXP_MIN``), in two loops that
    the compiler vectorises: exp(x) = 2^k exp(r), r = x - k ln 2 in [-ln2/2, ln2/2] by a
    degree-13 Taylor polynomial, 2^k built in the exponent bits of ``bits`` (int64 scratch).
    Only FMA contraction is allowed (no reassociation), so the result is the same however
    the loops are vectorised."""
    for q in range(m):
        xi = min(max(x[q], _EXP_MIN), _EXP_MAX)
        kf = np.floor(xi * _LOG2E + 0.5)
        r = (xi - kf * _LN2_HI) - kf * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        x[q] = p if x[q] >= _EXP_MIN else 0.0
        bits[q] = (np.int64(kf) + 1023) << 52
    scale = bits.view(np.float64)
    for q in range(m):
        x[q] *= scale[q]


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _form_values(kind, form, px, py, xs, ys, m, rates, phi, dphi, ex, bits):
    """phi and (when ``rates``) d(phi)/dt at the m nodes (px + xs, py + ys) of a density's
    compiled form (see ``coverage_env.densities.KIND_*``; form (rows, 8))."""
    if kind == KIND_GAUSSIANS or kind == KIND_NORMAL_FEATURES:
        # sums of Gaussian terms; KIND_NORMAL_FEATURES terms are static and vanish beyond the
        # Mahalanobis distance sqrt(form[r, 6]) of their mean
        cut_terms = kind == KIND_NORMAL_FEATURES
        for q in range(m):
            phi[q] = 0.0
            dphi[q] = 0.0
        for r in range(form.shape[0]):
            mx = px - form[r, 0]
            my = py - form[r, 1]
            p00 = form[r, 2]
            p01 = form[r, 3]
            p11 = form[r, 4]
            for q in range(m):
                dx = xs[q] + mx
                dy = ys[q] + my
                ex[q] = -0.5 * (dx * (p00 * dx + p01 * dy) + dy * (p01 * dx + p11 * dy))
            if cut_terms:
                cut = -0.5 * form[r, 6]
                for q in range(m):
                    bits[q] = ex[q] < cut
                for q in range(m):
                    if bits[q] != 0:
                        ex[q] = _EXP_MIN - 1.0
            _exp_inplace(ex, bits, m)
            amp = form[r, 5]
            for q in range(m):
                phi[q] += amp * ex[q]
            if rates and not cut_terms:
                vx = form[r, 6]
                vy = form[r, 7]
                for q in range(m):
                    dx = xs[q] + mx
                    dy = ys[q] + my
                    u = (p00 * dx + p01 * dy) * vx + (p01 * dx + p11 * dy) * vy  # (P d) . v
                    dphi[q] += amp * ex[q] * u
        return
    k = form[0, 0]
    a = form[0, 1]
    b = form[0, 2]
    mx = px - form[0, 3]
    my = py - form[0, 4]
    r2 = form[0, 5]
    for q in range(m):
        dx = xs[q] + mx
        dy = ys[q] + my
        e = a * dx * dx + b * dy * dy - r2
        if kind == KIND_RING:
            ex[q] = -k * e * e
        else:  # KIND_DISK: exp(-k SR_k(e))
            ex[q] = -k * (e * (np.arctan(k * e) / np.pi + 0.5))
        dphi[q] = 0.0
    _exp_inplace(ex, bits, m)
    for q in range(m):
        phi[q] = ex[q]


@njit(cache=True, error_model="numpy")
def form_at(kind, form, q):
    """Values of a density's compiled form at the points q (m, 2), in blocks of 512 points
    (the scratch arrays stay in cache): (-1, values (m,)), or (r, empty) when q[r] is the
    first point that is not finite."""
    m = q.shape[0]
    for r in range(m):
        if not (np.isfinite(q[r, 0]) and np.isfinite(q[r, 1])):
            return r, np.empty(0)
    out = np.empty(m)
    blk = 512
    xs, ys, _, phi, dphi, ex, bits = _scratch(blk)
    for b0 in range(0, m, blk):
        c = min(blk, m - b0)
        for r in range(c):
            xs[r] = q[b0 + r, 0]
            ys[r] = q[b0 + r, 1]
        _form_values(kind, form, 0.0, 0.0, xs, ys, c, np.bool_(False), phi, dphi, ex, bits)
        for r in range(c):
            out[b0 + r] = phi[r]
    return -1, out
