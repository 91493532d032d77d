"""The centralized twin of the coverage env: one Gymnasium agent commands the whole team.

Registered as ``coverage_env/CoverageCentralized-v0``::

    import gymnasium, coverage_env
    env = gymnasium.make("coverage_env/CoverageCentralized-v0", scenario="paper-fig1")

=================== ===========================================================
Action space        ``Box(-1, 1, (2 n,), float32)``: agent i's action is
                    ``action[2 i : 2 i + 2]``, with the meaning of the parallel env
Observation space   the parallel env's global ``state()`` (``state_space``)
Reward              the team reward ``-H_V n / (M_total area(Q))`` (or its per-step
                    improvement with ``reward="improvement"``)
Episode end         truncation after ``max_cycles`` steps; termination only with
                    ``terminate_on_convergence``
Info                ``cost`` (H_V), ``cost_lower_bound`` (H_V,1), ``covering_radius``
=================== ===========================================================

It runs exactly the same dynamics, geometry and reward as
:class:`~coverage_env.envs.voronoi_coverage.VoronoiCoverageEnv` (it wraps one), without
agent failures (the team size is fixed).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from numpy.typing import ArrayLike, NDArray

from coverage_env.envs.args import check_names, signature
from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv
from coverage_env.rewards import REWARDS, make_reward

__all__ = ["CoverageCentralizedEnv", "TEAM_ARGS"]

TEAM_ARGS: tuple[str, ...] = (
    "scenario", "n_agents", "domain", "density", "max_cycles", "dt", "max_speed",
    "dynamics", "max_accel", "max_turn_rate", "initial_positions", "cluster_corner",
    "reward", "terminate_on_convergence", "subdivisions", "geometry_method",
)  # fmt: skip
"""The :class:`~coverage_env.envs.args.EnvArgs` the twin takes (those of a fixed team whose
observation is the global state), besides ``render_mode`` and ``render_size``."""
_RENDER = ("render_mode", "render_size")


class CoverageCentralizedEnv(gymnasium.Env, EzPickle):
    """Single-agent Gymnasium env over the whole team (see the module docstring).

    Keyword arguments are those of :class:`VoronoiCoverageEnv` that make sense for a fixed
    team (:data:`TEAM_ARGS`, ``render_mode``, ``render_size``); ``reward`` is a reward that
    every agent shares (``per_agent`` False: ``"team"``, ``"improvement"`` or a registered
    or given :class:`~coverage_env.rewards.Reward` of that kind).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, **kwargs: Any) -> None:
        # keywords: TEAM_ARGS and render_mode, render_size (the signature below)
        EzPickle.__init__(self, **kwargs)
        check_names(kwargs, (*TEAM_ARGS, *_RENDER), "CoverageCentralizedEnv()")
        reward = kwargs.get("reward", "team")
        if make_reward(reward).per_agent:  # a registered name or a Reward (ValueError else)
            shared = [k for k, r in REWARDS.items() if not r.per_agent]
            raise ValueError(
                f"reward must be one the whole team shares (per_agent False: {shared}), "
                f"got {reward!r}"
            )
        # the team env without the local-only observation parts (the state is global)
        self.team = VoronoiCoverageEnv(**kwargs, patch_size=0, max_neighbors=0)
        self.render_mode = self.team.render_mode
        self.n_agents = len(self.team.possible_agents)
        self.observation_space = self.team.state_space
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2 * self.n_agents,), dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        # the team env draws from this env's generator, so seeding here seeds everything
        self.team.np_random = self.np_random
        self.team.reset(options=options)
        return self.team.state(), self._info()

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2 * self.n_agents,):
            raise ValueError(f"action must have shape ({2 * self.n_agents},), got {a.shape}")
        if not self.team.agents:
            raise ValueError("step() called after the episode ended; call reset()")
        rows = a.reshape(self.n_agents, 2)
        acts = dict(zip(self.team.agents, rows))
        _, rew, term, trunc, _ = self.team.step(acts)
        first = self.team.possible_agents[0]
        return (
            self.team.state(),
            float(rew[first]),
            bool(term[first]),
            bool(trunc[first]),
            self._info(),
        )

    def _info(self) -> dict[str, Any]:
        p = self.team.partition
        if p is None:  # pragma: no cover - reset always builds one
            return {}
        return {
            "cost": p.cost,
            "cost_lower_bound": p.cost_lower_bound,
            "covering_radius": p.covering_radius,
        }

    def render(self) -> NDArray[np.uint8] | None:
        return self.team.render()

    def close(self) -> None:
        self.team.close()


CoverageCentralizedEnv.__init__.__signature__ = signature(  # type: ignore[attr-defined]
    TEAM_ARGS, render=_RENDER, self=True
)
