"""Moments of Gaussian densities over convex polygons by Green's theorem: the engine's
entry for Gaussian forms under error control (mode 4); the edge integrals are
:mod:`._gauss_quad`'s."""

from __future__ import annotations

from coverage_env.geometry._gauss_quad import (  # noqa: F401 (the engine's names)
    N_W,
    SHARE_EDGES,
    SHARE_MAX_TERMS,
    edge_twins,
    gauss_cells,
    gauss_cells_shared,
    label_twins,
    supported,
    whiten,
)
