"""Environments: one simulation core and its front-ends.

- :mod:`coverage_env.envs.args`: :class:`~coverage_env.envs.args.EnvArgs`, the env's
  arguments declared once (types, defaults, meanings), the one merge of scenario defaults
  (:func:`~coverage_env.envs.args.resolve`), the front-ends' signatures and the docs table;
- :mod:`coverage_env.envs.spec`: :func:`~coverage_env.envs.spec.make_task`, the one
  validation of the env's keyword arguments (a
  :class:`~coverage_env.envs.core.CoverageConfig` of per-step constants and a
  :class:`~coverage_env.envs.spec.TaskSpec` of episode rules);
- :mod:`coverage_env.envs.core`: the pure per-step functions over arrays (the one move,
  partition, sensing, observations, reward formula, convergence rule, reset draw);
- :mod:`coverage_env.envs.batch`: :class:`~coverage_env.envs.batch.BatchCore`, B envs of n
  agents as arrays (state, alive mask, generators, knowledge maps; reset and step);
- :mod:`coverage_env.envs.voronoi_coverage`: the PettingZoo parallel env, the core at
  B = 1 plus per-agent dicts (:mod:`coverage_env.vector` is the core plus auto-reset).
"""

from __future__ import annotations

from coverage_env.envs.args import EnvArgs
from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv

__all__ = ["EnvArgs", "VoronoiCoverageEnv"]
