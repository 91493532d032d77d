"""coverage-env: coverage control of mobile sensor networks as a multi-agent RL benchmark.

Implements Cortes, Martinez, Karatas and Bullo, "Coverage control for mobile
sensing networks: variations on a theme": exact bounded Voronoi partitions of a
convex polygon, the locational cost H_V and its gradient, the paper's densities,
a PettingZoo parallel environment (``coverage_env.voronoi_coverage_v0``) and its
centralized Gymnasium twin (``coverage_env/CoverageCentralized-v0``).
"""

from __future__ import annotations

from coverage_env import (
    _numba_setup,  # noqa: F401  (first: numba's cache rules, before numba loads)
    densities,
)
from coverage_env._version import __version__
from coverage_env.domain import ConvexPolygon
from coverage_env.polyhedron import ConvexPolyhedron

__all__ = ["ConvexPolygon", "ConvexPolyhedron", "densities", "__version__"]


def _register() -> None:
    # String entry points: nothing heavy is imported until an env is made.
    import gymnasium
    import pettingzoo

    # pettingzoo.make and its registry are new in pettingzoo 1.27; older releases (e.g. the
    # one AgileRL pins) still get the env through voronoi_coverage_v0.parallel_env().
    registry = getattr(pettingzoo, "parallel_registry", None)
    for version in ("v0", "v1"):
        name = f"coverage_env/voronoi_coverage-{version}"
        if registry is not None and name not in registry:
            module = f"coverage_env.voronoi_coverage_{version}"
            pettingzoo.register(
                "parallel", name, entry_point=f"{module}:parallel_env", max_cycles=None
            )
            pettingzoo.register("aec", name, entry_point=f"{module}:env", max_cycles=None)
    if "coverage_env/CoverageCentralized-v0" not in gymnasium.registry:
        gymnasium.register(
            id="coverage_env/CoverageCentralized-v0",
            entry_point="coverage_env.centralized:CoverageCentralizedEnv",
        )


_register()
