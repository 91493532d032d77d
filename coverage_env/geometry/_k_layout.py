"""Constants shared by the compiled kernels (``_k_*`` modules) and their Python callers.

Plain Python (no numba): the engine imports it at import time to unpack the kernels'
packed results by name. Status codes of the clipper, the integration modes, the compiled
density kinds (those of :mod:`coverage_env.densities`), the rows of the packed per-agent
outputs S (N_S, n), V (4, n, 2) and offsets I (3, n + 1), and the sizes of the raw sums
and of the quadrature's leaves.
"""

from __future__ import annotations

from coverage_env.densities import KIND_DISK, KIND_GAUSSIANS, KIND_NORMAL_FEATURES, KIND_RING

__all__ = [
    "OK", "OVERFLOW", "SMALL_TEAM",
    "MODE_UNIFORM", "MODE_NODES", "MODE_FORM", "MODE_SKIP", "MODE_GAUSS",
    "KIND_GAUSSIANS", "KIND_RING", "KIND_DISK", "KIND_NORMAL_FEATURES",
    "S_MASS", "S_COST", "S_POLAR", "S_MRATE", "S_MECR", "S_JP", "S_RADIUS", "S_ERR", "N_S",
    "V_CENTROID", "V_GRAD", "V_CRATE", "V_MEC", "N_V",
    "I_CELLS", "I_NEIGHBORS", "I_NODES",
    "N_RAW", "N_EST", "LEAF_NODES", "RULE_SIZE",
]  # fmt: skip

# status codes of the clipper (per cell)
OK = 0
OVERFLOW = 1  # the cell has more vertices than the buffer holds
SMALL_TEAM = 32  # up to this many agents the clipper uses one bucket (all candidates sorted)

# integration modes of _integrate / _assemble
MODE_UNIFORM = 0  # closed-form uniform moments
MODE_NODES = 1  # quadrature nodes out, the density is evaluated by the caller
MODE_FORM = 2  # quadrature with the density's compiled form, evaluated here
MODE_SKIP = 3  # no integrals (the caller integrates the leaves itself)
MODE_GAUSS = 4  # Gaussian forms by Green's theorem (_gauss_kernels), to a finite tol

# Rows of the packed per-agent outputs. S (N_S, n): scalars; V (N_V, n, 2): vectors.
S_MASS, S_COST, S_POLAR, S_MRATE, S_MECR, S_JP, S_RADIUS, S_ERR = range(8)
N_S = 8
V_CENTROID, V_GRAD, V_CRATE, V_MEC = range(4)
N_V = 4
# Rows of the packed offsets I (3, n + 1): cell vertices, neighbour lists, quadrature nodes.
I_CELLS, I_NEIGHBORS, I_NODES = range(3)

# Raw sums per cell or leaf (n, N_RAW), see _k_moments.reduce_nodes: mass, first moments
# about p_i, J about p_i, cost, cost gradient (2), mass rate, first-moment rates (2).
N_RAW = 10
N_EST = 5  # components with an error estimate: mass, first moments, J about p, cost
LEAF_NODES = 80  # nodes of a leaf of the error-controlled quadrature: the rule, its 4 children
RULE_SIZE = 16  # nodes of the rule on one triangle
