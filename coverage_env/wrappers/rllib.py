"""A PettingZoo parallel env as a Ray RLlib ``MultiAgentEnv``.

RLlib ships ``ParallelPettingZooEnv``, but it resets the env in its constructor, keeps its
agent ids in a ``set`` (so their order changes with Python's hash seed), never updates
``agents`` while agents fail, and its ``render`` passes an argument that PettingZoo's
``render()`` does not take. :class:`RLlibParallelEnv` is the small adapter used instead:

- ``possible_agents`` keeps the env's order; ``agents`` follows ``env.agents`` (agents that
  fail leave it, as in PettingZoo);
- ``observation_spaces`` / ``action_spaces`` are per-agent dicts (RLlib's new API stack),
  ``observation_space`` / ``action_space`` the matching ``Dict`` spaces;
- ``terminateds["__all__"]`` / ``truncateds["__all__"]`` are set when the env has no agent
  left: truncated when the episode ran out of time (``max_cycles``), terminated otherwise;
- ``render()`` returns the env's frame (``render_mode="rgb_array"``).

Example
-------
>>> from ray.tune.registry import register_env  # doctest: +SKIP
>>> from coverage_env import voronoi_coverage_v0
>>> from coverage_env.wrappers.rllib import RLlibParallelEnv
>>> register_env("coverage", lambda cfg: RLlibParallelEnv(voronoi_coverage_v0.parallel_env(**cfg)))
... # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from ray.rllib.env.multi_agent_env import MultiAgentEnv

__all__ = ["RLlibParallelEnv"]


class RLlibParallelEnv(MultiAgentEnv):
    """RLlib ``MultiAgentEnv`` around a PettingZoo ``ParallelEnv``.

    Parameters
    ----------
    env : a PettingZoo ``ParallelEnv`` (not reset by the constructor).

    Raises
    ------
    ValueError
        If ``env`` has no ``possible_agents``.
    """

    def __init__(self, env: Any) -> None:
        super().__init__()
        if not getattr(env, "possible_agents", None):
            raise ValueError(f"env {env!r} has no possible_agents")
        self.par_env = env
        self.possible_agents = list(env.possible_agents)
        self.agents = list(self.possible_agents)
        self.observation_spaces = {a: env.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: env.action_space(a) for a in self.possible_agents}
        self.observation_space = gym.spaces.Dict(self.observation_spaces)
        self.action_space = gym.spaces.Dict(self.action_spaces)
        self.render_mode = getattr(env, "render_mode", None)
        self.metadata = getattr(env, "metadata", {})

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return dict(obs), {a: infos[a] for a in obs if a in (infos or {})}

    def step(self, action_dict: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        obs, rewards, terminations, truncations, infos = self.par_env.step(action_dict)
        self.agents = list(self.par_env.agents)
        terminateds = dict(terminations)
        truncateds = dict(truncations)
        all_gone = not self.par_env.agents
        out_of_time = all_gone and any(truncations.values())
        terminateds["__all__"] = all_gone and not out_of_time
        truncateds["__all__"] = out_of_time
        infos = {a: infos[a] for a in obs if a in infos}
        return dict(obs), dict(rewards), terminateds, truncateds, infos

    def render(self) -> Any:
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()

    @property
    def get_sub_environments(self) -> Any:
        return self.par_env
