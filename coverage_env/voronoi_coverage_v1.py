"""Versioned entry point of the coverage env, version 1 (``coverage_env/voronoi_coverage-v1``).

The same environment as :mod:`coverage_env.voronoi_coverage_v0` (same arguments, dynamics,
rewards, infos) with observations whose scale does not depend on the size of Q or on the
team size: relative vectors (cell vertices, neighbours, centroid offset) and the density
patch are measured in units of ``3 sqrt(area(Q) / n)`` (about three cell widths of a
centroidal configuration) instead of the diameter of Q (``observation_scale="local"``), and
the patch reaches half of that (``patch_extent=0.5``). A policy trained on 8 agents then
sees observations of the same scale with 64 agents or on a domain ten times larger. The own
position stays ``(p - centroid(Q)) / D``. Either default can still be overridden.

- ``parallel_env(**kwargs)``: the native PettingZoo parallel env.
- ``env(**kwargs)``: the AEC version.
- ``raw_env``: the unwrapped env class.

Version History
---------------
* v1: observations in units of the local length scale; v0 keeps the diameter of Q.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec

from coverage_env.envs.args import signature
from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv

__all__ = ["env", "parallel_env", "raw_env", "V1_DEFAULTS"]

V1_DEFAULTS: dict[str, Any] = {"observation_scale": "local", "patch_extent": 0.5}


class VoronoiCoverageEnvV1(VoronoiCoverageEnv):
    """:class:`VoronoiCoverageEnv` with the v1 defaults (:data:`V1_DEFAULTS`)."""

    metadata = {**VoronoiCoverageEnv.metadata, "name": "voronoi_coverage_v1"}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**{**V1_DEFAULTS, **kwargs})


raw_env = VoronoiCoverageEnvV1


def parallel_env(**kwargs: Any) -> VoronoiCoverageEnvV1:
    """The v1 parallel env; keyword arguments as :class:`VoronoiCoverageEnv`."""
    return VoronoiCoverageEnvV1(**kwargs)


def env(**kwargs: Any):
    """The v1 AEC env (PettingZoo ``parallel_to_aec`` of :func:`parallel_env`)."""
    return parallel_to_aec(VoronoiCoverageEnvV1(**kwargs))


VoronoiCoverageEnvV1.__init__.__signature__ = signature(  # type: ignore[attr-defined]
    defaults=V1_DEFAULTS, self=True
)
parallel_env.__signature__ = env.__signature__ = signature(  # type: ignore[attr-defined]
    defaults=V1_DEFAULTS
)
