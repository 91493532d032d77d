"""Versioned entry point of the coverage env (``coverage_env/voronoi_coverage-v0``).

- ``parallel_env(**kwargs)``: the native PettingZoo parallel env
  (:class:`coverage_env.envs.voronoi_coverage.VoronoiCoverageEnv`).
- ``env(**kwargs)``: the AEC version (``parallel_to_aec``, order-enforcing wrapper).
- ``raw_env``: the unwrapped env class.

The documentation of the environment is the docstring of
:mod:`coverage_env.envs.voronoi_coverage`.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec

from coverage_env.envs.args import signature
from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv
from coverage_env.envs.voronoi_coverage import __doc__ as _env_doc

__all__ = ["env", "parallel_env", "raw_env"]
__doc__ = (__doc__ or "") + "\n" + (_env_doc or "")

raw_env = VoronoiCoverageEnv


def parallel_env(**kwargs: Any) -> VoronoiCoverageEnv:
    """The parallel env; keyword arguments as :class:`VoronoiCoverageEnv`."""
    return VoronoiCoverageEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC env (PettingZoo ``parallel_to_aec`` of :func:`parallel_env`)."""
    return parallel_to_aec(VoronoiCoverageEnv(**kwargs))


parallel_env.__signature__ = env.__signature__ = signature()  # type: ignore[attr-defined]
