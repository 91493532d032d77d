"""The coverage env in AgileRL: vectorised parallel envs and a ready IPPO.

AgileRL (2.58, which pins pettingzoo < 1.27) trains multi-agent algorithms on its own
vectorised PettingZoo envs. Agents named ``agent_<i>`` form one AgileRL group, so IPPO
shares one policy among them:

>>> from coverage_env.integrations.agilerl import make_vec_env, make_ippo   # doctest: +SKIP
>>> env = make_vec_env(4, scenario="uniform", n_agents=4, max_cycles=50)    # doctest: +SKIP
>>> agent = make_ippo(env, learn_step=256)                                  # doctest: +SKIP
>>> from agilerl.training.train_multi_agent_on_policy import train_multi_agent_on_policy
>>> pop, fitness = train_multi_agent_on_policy(env, "coverage", "IPPO", [agent], ...)  # doctest: +SKIP

AgileRL stacks each info key across its sub-envs, so per-agent infos must have fixed shapes.
"""

from __future__ import annotations

from typing import Any

__all__ = ["make_ippo", "make_vec_env"]


def make_vec_env(num_envs: int = 1, **env_kwargs: Any) -> Any:
    """``num_envs`` parallel envs for AgileRL: its ``AsyncPettingZooVecEnv`` (one
    sub-process per env) for ``num_envs > 1``, its in-process ``PzDummyVecEnv`` for 1."""
    from coverage_env import voronoi_coverage_v0

    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")

    def make() -> Any:
        return voronoi_coverage_v0.parallel_env(**env_kwargs)

    if num_envs == 1:
        from agilerl.vector.dummy_vec_env import PzDummyVecEnv

        return PzDummyVecEnv(make())
    from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

    return AsyncPettingZooVecEnv([make for _ in range(num_envs)])


def make_ippo(env: Any, *, device: str = "cpu", **ippo_kwargs: Any) -> Any:
    """AgileRL ``IPPO`` for the agents of ``env`` (a :func:`make_vec_env` env or a parallel
    env); ``ippo_kwargs`` go to ``IPPO`` (``learn_step``, ``batch_size``, ``lr``, ...)."""
    from agilerl.algorithms import IPPO

    agents = list(env.possible_agents if hasattr(env, "possible_agents") else env.agents)
    single_obs = getattr(env, "single_observation_space", env.observation_space)
    single_act = getattr(env, "single_action_space", env.action_space)
    return IPPO(
        observation_spaces=[single_obs(a) for a in agents],
        action_spaces=[single_act(a) for a in agents],
        agent_ids=agents,
        device=device,
        **ippo_kwargs,
    )
