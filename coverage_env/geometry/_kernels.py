"""Compiled kernels of the geometry engine (numba, cached on disk, compiled on first use).

The kernels live in modules by concern; this module gathers their entry points (the
engine, the batched partition and the envs call them through it):

- :mod:`._k_layout`: the constants they share with Python (status codes, integration
  modes, density kinds, rows of the packed outputs; no numba);
- :mod:`._k_cells`: the cells W(p_i, R) of eq. (5) (Q clipped by bisector half-planes of
  candidate neighbours in order of distance, from a bucket grid), Voronoi or power cells:
  :func:`clip_cells` (single-cell queries);
- :mod:`._k_partition`: a whole partition short of the density, :func:`cells_and_integrals`
  (the cells, Voronoi neighbours, minimum enclosing circles, the covering radius, and
  either the closed-form uniform integrals or the quadrature nodes), and its batched form
  :func:`batched_cells` / :func:`batch_stack`;
- :mod:`._k_power`: :func:`power_cells` (power cells, neighbours, MEC and fan roots, no
  integrals) and :func:`power_moments` (the integrals about the roots carried to the
  generators);
- :mod:`._k_moments`: :func:`integrate_cells` (closed-form moments or quadrature nodes of
  given cells), :func:`reduce_nodes` (the integrals from density values on the nodes),
  :func:`finish`;
- :mod:`._k_quad`: the fixed fan rule and :func:`raster_nodes`; :mod:`._k_adaptive`: the
  error-controlled quadrature's leaves (:func:`initial_leaves`, :func:`refine`, ...);
  :mod:`._k_forms`: the densities' compiled forms (:func:`form_at`, ``_exp_inplace``);
- :mod:`._k_mec`: :func:`mec`, the minimum enclosing circle of a point set (Welzl), and
  :func:`mec_cells`.

The Gaussian moments by Green's theorem (mode 4) are :mod:`._gauss_kernels`'s, called from
:mod:`._k_moments`.

Nothing here is imported by ``coverage_env`` at import time; numba compiles (or loads
from its cache) on the first call. numba's cache of a kernel does not notice edits of
another module it calls into: clear the cache folder after editing any ``_k_*`` module.

Compile time: numba specialises a compiled callee on the *literal* type of a constant
argument (``False``, or a counter still at ``0`` when the call is first typed), so one
constant at a call site compiles a second copy of the callee's whole call tree. Call sites
pass variables instead (``np.bool_(False)``, counters started at ``np.int64(0)``), and the
two entry points that share the clipper and integrals (:func:`cells_and_integrals`,
:func:`batched_cells`) reuse the same compiled callees.
"""

from __future__ import annotations

from coverage_env.geometry._k_adaptive import (
    MAX_LEAVES_PER_CELL,
    MAX_LEAVES_TOTAL,
    cell_radius,
    initial_leaves,
    leaf_nodes,
    leaf_sums,
    presplit_gaussians,
    refine,
)
from coverage_env.geometry._k_cells import clip_cells
from coverage_env.geometry._k_forms import _exp_inplace, form_at
from coverage_env.geometry._k_layout import *  # noqa: F403 (the constants, by their names)
from coverage_env.geometry._k_layout import __all__ as _layout_names
from coverage_env.geometry._k_mec import mec, mec_cells
from coverage_env.geometry._k_moments import finish, integrate_cells, reduce_nodes
from coverage_env.geometry._k_partition import batch_stack, batched_cells, cells_and_integrals
from coverage_env.geometry._k_power import power_cells, power_moments
from coverage_env.geometry._k_quad import raster_nodes

__all__ = [
    *_layout_names,
    "MAX_LEAVES_PER_CELL",
    "MAX_LEAVES_TOTAL",
    "batch_stack",
    "batched_cells",
    "cell_radius",
    "cells_and_integrals",
    "clip_cells",
    "finish",
    "form_at",
    "initial_leaves",
    "integrate_cells",
    "leaf_nodes",
    "leaf_sums",
    "mec",
    "mec_cells",
    "power_cells",
    "power_moments",
    "presplit_gaussians",
    "raster_nodes",
    "reduce_nodes",
    "refine",
    "_exp_inplace",  # used by _gauss_kernels
]
