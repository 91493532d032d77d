"""Parameter sharing for stable-baselines3: a PettingZoo parallel env as an SB3 ``VecEnv``.

:class:`SharedPolicyVecEnv` turns ``B`` copies of a PettingZoo ``ParallelEnv`` with ``n``
agents each into one SB3 ``VecEnv`` with ``B * n`` slots: slot ``c * n + k`` is agent
``possible_agents[k]`` of copy ``c``. One SB3 policy then acts for every agent of every copy
(parameter sharing), which is how a homogeneous team is trained with PPO.

Example
-------
>>> from stable_baselines3 import PPO
>>> from coverage_env import voronoi_coverage_v0
>>> from coverage_env.wrappers.sb3 import SharedPolicyVecEnv
>>> venv = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(n_agents=8)] * 2)
>>> model = PPO("MlpPolicy", venv, seed=0)  # doctest: +SKIP

Semantics (what SB3 expects of a ``VecEnv``)
--------------------------------------------
- ``step`` returns ``(obs, rewards, dones, infos)`` with ``obs`` of shape
  ``(num_envs, *obs_shape)`` and ``rewards``/``dones`` of shape ``(num_envs,)``.
- **Auto-reset.** A copy whose episode is over (``env.agents`` is empty after a step) is
  reset at once; the returned observations of its slots are the first ones of the new
  episode, and each slot's ``infos[i]["terminal_observation"]`` holds its last observation.
- **Truncation.** ``infos[i]["TimeLimit.truncated"]`` is ``True`` when the agent's episode
  ended by truncation (for example ``max_cycles``) and not by termination, so that SB3
  bootstraps the value of ``terminal_observation``.
- **Episode statistics.** ``infos[i]["episode"] = {"r": return, "l": length, "t": seconds}``
  is set when an agent's episode ends, which is what SB3's ``ep_rew_mean`` logging reads.
  Do not wrap this VecEnv in ``VecMonitor``: it would count the dead time of failed agents
  (below) as extra episodes.
- **Seeding.** ``seed(s)`` (which ``PPO(..., seed=s)`` calls) makes the next ``reset`` seed
  copy ``c`` with ``s + c``; automatic resets after that pass no seed, so each copy goes on
  with its own generator. Two runs with the same seed therefore see the same episodes.
- The per-agent ``infos`` of the PettingZoo env are passed through (copied) into the slot's
  info dict.

Agent failures (variable agents)
--------------------------------
PettingZoo removes an agent from ``env.agents`` when it terminates (for example when it
fails) while its team goes on. Its slot cannot disappear from a ``VecEnv``, so:

1. At the step where the agent dies, its slot reports ``done=True`` with the agent's last
   observation as ``terminal_observation`` and ``TimeLimit.truncated=False`` (a death is a
   true termination: no bootstrapping).
2. Until its copy's episode ends, the slot is *dead*: its observation is all zeros, its
   reward is 0, ``done`` is ``False``, ``infos[i]["alive"]`` is ``False`` and the action
   that the policy picks for it is ignored (never sent to the env).
3. When the copy's episode ends, the dead slot reports ``done=True`` once more (terminal,
   zero ``terminal_observation``, no ``episode`` entry) and starts the new episode alive.

An agent that joins later (``arrival_schedule``) has a dead slot until it arrives; in the
step it enters ``env.agents`` its slot reports ``done=True`` (zero ``terminal_observation``,
no ``episode`` entry, ``alive`` False for that transition) and returns the agent's first
observation: its own episode starts there.

:attr:`SharedPolicyVecEnv.alive_mask` (``(num_envs,)`` bool) tells, for the current
observations, which slots belong to living agents; ``infos[i]["alive"]`` tells it for the
transition just made. An algorithm that supports sample masks should weight samples by it.
SB3's PPO has no such mask, so with plain PPO the dead samples stay in the batch: their
return is exactly 0 and their value target is 0, so the critic learns ``V(0) = 0`` and the
advantages of those samples shrink towards 0; what remains is a small dilution of the batch
(the share of dead slot-steps, reported by :attr:`dead_fraction`) and a weak policy-gradient
term at the all-zero observation, which a living agent never produces in practice.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from coverage_env.wrappers._slots import SlotVecEnv

__all__ = ["SharedPolicyVecEnv"]


class SharedPolicyVecEnv(SlotVecEnv):
    """SB3 ``VecEnv`` over copies of a PettingZoo parallel env, one slot per (copy, agent).

    Parameters
    ----------
    env_fns : sequence of callables, each returning a fresh PettingZoo ``ParallelEnv``
        (one per copy). All agents of all copies must share one observation space (a
        ``Box``) and one action space.

    Attributes
    ----------
    envs : list of the ``B`` PettingZoo env copies.
    slot_agents : list of ``(copy_index, agent_name)``, one per slot (length ``num_envs``).
    n_copies : ``B``.

    Raises
    ------
    ValueError
        If ``env_fns`` is empty, an env has no agents, or the agents' spaces differ.

    Notes
    -----
    See the module docstring for auto-reset, truncation, seeding and agent failures.
    ``get_attr``, ``set_attr`` and ``env_method`` take slot indices and act on the copy that
    holds each slot (each distinct copy once); ``get_images`` returns one image per copy.
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]]) -> None:
        if len(env_fns) == 0:
            raise ValueError("env_fns is empty: give at least one env constructor")
        self.envs: list[Any] = [fn() for fn in env_fns]
        self.n_copies = len(self.envs)
        first = self.envs[0]
        if len(first.possible_agents) == 0:
            raise ValueError("env copy 0 has no possible_agents")
        agent0 = first.possible_agents[0]
        obs_space = first.observation_space(agent0)
        act_space = first.action_space(agent0)
        if not isinstance(obs_space, spaces.Box):
            raise ValueError(
                f"observation space of {agent0!r} is {obs_space}; SharedPolicyVecEnv needs a "
                "flat Box observation space (observation='flat', or 'maps_flat' for the "
                "egocentric maps)"
            )
        self.slot_agents: list[tuple[int, str]] = []
        self._copy_slots: list[list[tuple[int, str]]] = []
        for c, env in enumerate(self.envs):
            if len(env.possible_agents) == 0:
                raise ValueError(f"env copy {c} has no possible_agents")
            slots = []
            for agent in env.possible_agents:
                if env.observation_space(agent) != obs_space:
                    raise ValueError(
                        f"observation space of agent {agent!r} in copy {c} is "
                        f"{env.observation_space(agent)}, expected {obs_space} "
                        "(parameter sharing needs identical spaces)"
                    )
                if env.action_space(agent) != act_space:
                    raise ValueError(
                        f"action space of agent {agent!r} in copy {c} is "
                        f"{env.action_space(agent)}, expected {act_space} "
                        "(parameter sharing needs identical spaces)"
                    )
                slots.append((len(self.slot_agents), agent))
                self.slot_agents.append((c, agent))
            self._copy_slots.append(slots)
        num_envs = len(self.slot_agents)
        self._act_shape: tuple[int, ...] = tuple(act_space.shape or ())
        self._act_dtype = act_space.dtype
        self._slot_copy = np.array([c for c, _ in self.slot_agents], dtype=np.int64)  # (S,)
        self._init_slots(num_envs)
        self._obs = np.zeros((num_envs, *obs_space.shape), dtype=obs_space.dtype)  # (S, d)
        self._copy_seeds: list[int | None] = [None] * self.n_copies
        self._copy_options: list[dict[str, Any]] = [{} for _ in range(self.n_copies)]
        super().__init__(num_envs, obs_space, act_space)

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next ``reset``: copy ``c`` is reset with ``seed + c``.

        Returns the seed used by each slot's copy (length ``num_envs``). ``seed=None`` leaves
        the copies to seed themselves (non-reproducible).
        """
        s = self._check_seed(seed)
        self._copy_seeds = [None if s is None else s + c for c in range(self.n_copies)]
        for c, env in enumerate(self.envs):
            if self._copy_seeds[c] is not None:
                for agent in env.possible_agents:
                    env.action_space(agent).seed(self._copy_seeds[c])
        return [self._copy_seeds[c] for c in self._slot_copy]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next ``reset``: one dict for all copies, or a list with one per copy."""
        if options is None:
            self._copy_options = [{} for _ in range(self.n_copies)]
        elif isinstance(options, dict):
            self._copy_options = [dict(options) for _ in range(self.n_copies)]
        else:
            if len(options) != self.n_copies:
                raise ValueError(
                    f"options has {len(options)} entries, expected one per copy ({self.n_copies})"
                )
            self._copy_options = [dict(o) for o in options]

    # ------------------------------------------------------------------ core API
    def reset(self) -> VecEnvObs:
        """Reset every copy (with the seeds/options set before, used once) and return obs."""
        for c, env in enumerate(self.envs):
            options = self._copy_options[c] or None
            obs, infos = env.reset(seed=self._copy_seeds[c], options=options)
            self._load_copy(c, env, obs, infos)
        self._copy_seeds = [None] * self.n_copies
        self._copy_options = [{} for _ in range(self.n_copies)]
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._take_actions(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait called without step_async")
        actions = self._actions
        self._actions = None
        dtype = self._act_dtype
        rewards = np.zeros(self.num_envs, dtype=np.float32)  # (S,)
        dones = np.zeros(self.num_envs, dtype=bool)  # (S,)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        zero_obs = np.zeros_like(self._obs[0])  # (d,)
        for c, env in enumerate(self.envs):
            slots = self._copy_slots[c]
            live = set(env.agents)
            action_dict = {
                agent: np.asarray(actions[i], dtype=dtype)
                for i, agent in slots
                if self._alive[i] and agent in live
            }
            obs, rew, term, trunc, env_infos = env.step(action_dict)
            for i, agent in slots:
                self._slot_steps += 1
                if not self._alive[i]:
                    self._dead_steps += 1
                    if agent in env.agents and agent in obs:
                        # an arrival: the slot's dead time ends (done, zero terminal
                        # observation, like a copy's end) and its episode starts here
                        dones[i] = True
                        infos[i] = {
                            "alive": False,
                            "terminal_observation": zero_obs.copy(),
                            "TimeLimit.truncated": False,
                        }
                        self._alive[i] = True
                        self._obs[i] = obs[agent]
                        self._ep_return[i] = 0.0
                        self._ep_len[i] = 0
                    else:
                        infos[i] = {"alive": False}
                    continue
                info = dict(env_infos.get(agent, {}))
                info["alive"] = True
                r = float(rew.get(agent, 0.0))
                rewards[i] = r
                self._ep_return[i] += r
                self._ep_len[i] += 1
                agent_obs = obs.get(agent)
                # An agent that vanished without a flag is treated as terminated.
                terminated = bool(term.get(agent, agent_obs is None))
                truncated = bool(trunc.get(agent, False))
                if terminated or truncated:
                    dones[i] = True
                    last = zero_obs if agent_obs is None else np.asarray(agent_obs)
                    info["terminal_observation"] = last.astype(self._obs.dtype, copy=True)
                    info["TimeLimit.truncated"] = truncated and not terminated
                    info["episode"] = self._episode(i)
                    self._alive[i] = False
                    self._obs[i] = 0
                else:
                    self._obs[i] = agent_obs
                infos[i] = info
            if not env.agents:
                # Copy finished: end the dead time of failed agents, then auto-reset.
                for i, _agent in slots:
                    if not dones[i]:
                        dones[i] = True
                        infos[i]["terminal_observation"] = zero_obs.copy()
                        infos[i]["TimeLimit.truncated"] = False
                new_obs, reset_infos = env.reset()
                self._load_copy(c, env, new_obs, reset_infos)
        return self._obs.copy(), rewards, dones, infos

    def _load_copy(self, c: int, env: Any, obs: dict, infos: dict) -> None:
        """Write a copy's fresh-episode observations into its slots."""
        live = set(env.agents)
        for i, agent in self._copy_slots[c]:
            alive = agent in live and agent in obs
            self._alive[i] = alive
            self._obs[i] = obs[agent] if alive else 0
            self._ep_return[i] = 0.0
            self._ep_len[i] = 0
            self.reset_infos[i] = dict(infos.get(agent, {})) if alive else {}

    def close(self) -> None:
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ attribute access
    def _copies(self, indices: VecEnvIndices) -> list[int]:
        """Distinct copy indices holding the given slots, in order of first appearance."""
        seen: dict[int, None] = {}
        for i in self._slots(indices):
            seen.setdefault(int(self._slot_copy[i]), None)
        return list(seen)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the copy holding each slot (one entry per slot)."""
        return [getattr(self.envs[self._slot_copy[i]], attr_name) for i in self._slots(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on each distinct copy holding the given slots."""
        for c in self._copies(indices):
            setattr(self.envs[c], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Call a method once on each distinct copy holding the given slots.

        Returns one result per slot (a copy's result is repeated for each of its slots).
        """
        slots = self._slots(indices)
        results: dict[int, Any] = {}
        for c in self._copies(slots):
            results[c] = getattr(self.envs[c], method_name)(*method_args, **method_kwargs)
        return [results[int(self._slot_copy[i])] for i in slots]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One rendered frame per copy (not per slot)."""
        if self.render_mode != "rgb_array":
            return [None for _ in self.envs]
        return [env.render() for env in self.envs]
