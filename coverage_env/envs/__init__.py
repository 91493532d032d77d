"""Environments: the PettingZoo parallel coverage env and the per-step array functions it
composes (:mod:`coverage_env.envs.core`)."""

from __future__ import annotations

from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv

__all__ = ["VoronoiCoverageEnv"]
