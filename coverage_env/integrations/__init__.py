"""Ready-made adapters of the coverage env for MARL libraries.

Each submodule imports its library only when called, so ``import coverage_env.integrations``
needs none of them:

- :mod:`coverage_env.integrations.torchrl`: :func:`~coverage_env.integrations.torchrl.make_env`,
  the parallel env in TorchRL's ``PettingZooWrapper`` with one group of all agents;
- :mod:`coverage_env.integrations.benchmarl`: a BenchMARL task
  (:class:`~coverage_env.integrations.benchmarl.CoverageTask`) and
  :func:`~coverage_env.integrations.benchmarl.make_experiment`;
- :mod:`coverage_env.integrations.tianshou`: the AEC env in Tianshou's ``PettingZooEnv``;
- :mod:`coverage_env.integrations.agilerl`: vectorised parallel envs for AgileRL's
  multi-agent algorithms.

Every adapter passes the env's keyword arguments through. These libraries stack per-agent
infos into tensors: the default infos have fixed shapes; ``info_level="ragged"`` does not fit.
"""

from __future__ import annotations

__all__ = ["agilerl", "benchmarl", "tianshou", "torchrl"]
