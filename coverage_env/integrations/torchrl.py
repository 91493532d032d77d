"""The coverage env in TorchRL: ``PettingZooWrapper`` on the parallel env.

>>> from coverage_env.integrations.torchrl import make_env
>>> env = make_env(scenario="paper-fig1", n_agents=8, seed=0)   # doctest: +SKIP
>>> td = env.rollout(10)                                       # doctest: +SKIP
>>> td["agents", "observation"].shape                          # doctest: +SKIP
torch.Size([10, 8, 87])

All agents form one group, ``"agents"`` (TorchRL stacks a group's tensors, so the agents of a
group must share spaces: they do). Actions are continuous (``Box(-1, 1, (2,))``), so
``categorical_actions`` is irrelevant and the wrapper is built with it off.
"""

from __future__ import annotations

from typing import Any

__all__ = ["GROUP", "make_env"]

GROUP = "agents"


def make_env(
    *,
    seed: int | None = None,
    device: Any = "cpu",
    return_state: bool = False,
    done_on_any: bool | None = None,
    **env_kwargs: Any,
) -> Any:
    """A TorchRL ``PettingZooWrapper`` around ``voronoi_coverage_v0.parallel_env(**env_kwargs)``.

    ``return_state=True`` adds the env's global ``state()`` (for centralised critics).
    Failed agents (``failure_schedule``, ``failure_prob``) leave the episode; TorchRL then
    needs ``use_mask``, which this helper turns on when a failure option is given.
    """
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(**env_kwargs)
    failures = bool(env_kwargs.get("failure_schedule")) or bool(env_kwargs.get("failure_prob"))
    return PettingZooWrapper(
        env=env,
        group_map={GROUP: list(env.possible_agents)},
        return_state=return_state,
        use_mask=failures,
        categorical_actions=False,
        seed=seed,
        done_on_any=done_on_any,
        device=device,
    )
