"""The coverage env in Tianshou (2.x): its ``PettingZooEnv`` on the AEC env, one shared PPO.

Tianshou's multi-agent path steps the AEC form (one agent at a time) and dispatches each
agent's transitions to that agent's algorithm; passing the *same* algorithm for every agent
trains one shared policy. :func:`make_shared_ppo` builds that:

>>> from coverage_env.integrations.tianshou import make_env, make_shared_ppo  # doctest: +SKIP
>>> env = make_env(scenario="uniform", n_agents=4, max_cycles=50)             # doctest: +SKIP
>>> algo, ppo = make_shared_ppo(env)                                          # doctest: +SKIP

Two details of Tianshou 2.0 that this module works around:

- Its ``MultiAgentPolicy.forward`` reads ``batch.obs_next`` when an observation has no
  ``"mask"`` entry, which a collection batch does not have, so continuous-action envs fail
  at the first collect (``AttributeError: 'dict' object has no attribute 'obs_next'``).
  :class:`CoveragePettingZooEnv` adds an all-True ``"mask"`` (as Tianshou does for discrete
  actions) and the networks below read the ``"obs"`` entry of the observation batch.
- Its buffer stores each step's rewards as one vector over all agents: agents that leave
  the episode (failures) do not fit, so :func:`make_env` refuses failure options.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["make_env", "make_shared_ppo"]  # and CoveragePettingZooEnv (built on first access)


def _pz_env_class() -> Any:
    from tianshou.env import PettingZooEnv

    class _Env(PettingZooEnv):  # type: ignore[misc]
        """``PettingZooEnv`` whose observations carry an all-True action ``"mask"``."""

        def _with_mask(self, obs: dict) -> dict:
            if isinstance(obs, dict) and "mask" not in obs:
                obs = {**obs, "mask": [True] * int(self.action_space.shape[0])}
            return obs

        def reset(self, *args: Any, **kwargs: Any) -> tuple[dict, dict]:
            obs, info = super().reset(*args, **kwargs)
            return self._with_mask(obs), info

        def step(self, action: Any) -> tuple[dict, list[int], bool, bool, dict]:
            obs, rew, term, trunc, info = super().step(action)
            return self._with_mask(obs), rew, term, trunc, info

    _Env.__name__ = _Env.__qualname__ = "CoveragePettingZooEnv"
    return _Env


def __getattr__(name: str) -> Any:
    if name == "CoveragePettingZooEnv":
        return _pz_env_class()
    raise AttributeError(name)


def make_env(**env_kwargs: Any) -> Any:
    """:class:`CoveragePettingZooEnv` around ``voronoi_coverage_v0.env(**env_kwargs)``."""
    if env_kwargs.get("failure_schedule") or env_kwargs.get("failure_prob"):
        raise ValueError(
            "agent failures are not supported through Tianshou's PettingZooEnv (its buffer "
            "holds one reward vector over all agents); drop failure_schedule/failure_prob"
        )
    from coverage_env import voronoi_coverage_v0

    return _pz_env_class()(voronoi_coverage_v0.env(**env_kwargs))


def _obs(batch_obs: Any) -> Any:
    return batch_obs.obs if hasattr(batch_obs, "obs") else batch_obs


def make_shared_ppo(
    env: Any,
    *,
    hidden_sizes: Sequence[int] = (64, 64),
    lr: float = 3e-4,
    device: Any = "cpu",
    **ppo_kwargs: Any,
) -> tuple[Any, Any]:
    """One Tianshou ``PPO`` shared by all agents of ``env`` (a :func:`make_env` env), and the
    ``MultiAgentOnPolicyAlgorithm`` that dispatches every agent's data to it.

    Returns ``(multi_agent_algorithm, ppo)``; ``ppo_kwargs`` go to ``PPO``.
    """
    from tianshou.algorithm import PPO
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.multiagent.marl import MultiAgentOnPolicyAlgorithm
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
    from torch.distributions import Independent, Normal

    class Actor(ContinuousActorProbabilistic):  # type: ignore[misc]
        def forward(self, obs: Any, state: Any = None, info: Any = None) -> Any:
            return super().forward(_obs(obs), state, info)

    class Critic(ContinuousCritic):  # type: ignore[misc]
        def forward(self, obs: Any, act: Any = None, info: Any = None) -> Any:
            return super().forward(_obs(obs), act, info)

    obs_dim = int(env.observation_space.shape[0])
    actor = Actor(
        preprocess_net=Net(state_shape=obs_dim, hidden_sizes=list(hidden_sizes)),
        action_shape=env.action_space.shape,
        unbounded=True,
    ).to(device)
    critic = Critic(preprocess_net=Net(state_shape=obs_dim, hidden_sizes=list(hidden_sizes))).to(
        device
    )

    def dist(loc_scale: tuple[Any, Any]) -> Any:
        loc, scale = loc_scale
        return Independent(Normal(loc, scale), 1)

    policy = ProbabilisticActorPolicy(
        actor=actor,
        dist_fn=dist,
        action_space=env.action_space,
        action_scaling=False,
        action_bound_method="clip",
    )  # unbounded Gaussian means, actions clipped to Box(-1, 1)
    ppo = PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=lr), **ppo_kwargs)
    algo = MultiAgentOnPolicyAlgorithm(algorithms=[ppo] * len(env.agents), env=env)
    return algo, ppo
