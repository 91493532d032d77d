"""Adapters from the PettingZoo environment to learning libraries.

- :class:`coverage_env.wrappers.sb3.SharedPolicyVecEnv`: a stable-baselines3 ``VecEnv``
  for parameter sharing (one slot per (env copy, agent) pair). Needs ``stable-baselines3``.
- :class:`coverage_env.wrappers.rllib.RLlibParallelEnv`: a Ray RLlib ``MultiAgentEnv``.
  Needs ``ray[rllib]``.

Both are imported lazily so that the package itself needs neither library.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SharedPolicyVecEnv", "RLlibParallelEnv"]


def __getattr__(name: str) -> Any:
    if name == "SharedPolicyVecEnv":
        from coverage_env.wrappers.sb3 import SharedPolicyVecEnv

        return SharedPolicyVecEnv
    if name == "RLlibParallelEnv":
        from coverage_env.wrappers.rllib import RLlibParallelEnv

        return RLlibParallelEnv
    raise AttributeError(f"module 'coverage_env.wrappers' has no attribute {name!r}")
