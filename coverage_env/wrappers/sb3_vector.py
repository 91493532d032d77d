"""Parameter sharing for stable-baselines3 on the batched env: one SB3 ``VecEnv`` slot per
(env, agent) of a :class:`~coverage_env.vector.VectorCoverageEnv`.

:class:`BatchedSharedPolicyVecEnv` exposes the ``B`` environments of ``n`` agents of a
``VectorCoverageEnv`` as an SB3 ``VecEnv`` with ``num_envs = B * n`` slots: slot
``b * n + i`` is agent ``possible_agents[i]`` of env b. One SB3 policy acts for every agent
of every env (parameter sharing). Observations, actions, rewards and dones move as whole
arrays (``(B, n, ...)`` reshaped to ``(B n, ...)``); there is no per-agent dict and no
per-agent Python work except the list of ``B n`` info dicts that SB3's API requires (empty
dicts, filled only for slots whose episode ended).

Example
-------
>>> from stable_baselines3 import PPO
>>> from coverage_env.wrappers.sb3_vector import make_vec_env
>>> venv = make_vec_env(num_envs=8, scenario="paper-fig1")  # 8 x 16 = 128 slots
>>> model = PPO("MlpPolicy", venv, n_steps=64, seed=0)  # doctest: +SKIP

Semantics (what SB3 expects of a ``VecEnv``)
--------------------------------------------
- ``step`` returns ``(obs, rewards, dones, infos)`` with ``obs`` of shape
  ``(num_envs, obs_dim)`` float32, ``rewards`` ``(num_envs,)`` float32 and ``dones``
  ``(num_envs,)`` bool.
- **Auto-reset.** An env whose episode ends is reset at once by the vector env; its slots
  return the first observations of the new episode and each slot's
  ``infos[s]["terminal_observation"]`` holds its last observation.
- **Truncation.** ``infos[s]["TimeLimit.truncated"]`` is True when the episode ended at
  ``max_cycles`` and not by termination, so SB3 bootstraps from ``terminal_observation``.
- **Episode statistics.** ``infos[s]["episode"] = {"r": return, "l": length, "t": seconds}``
  at the end of each slot's episode (what SB3's ``ep_rew_mean`` logging reads; no
  ``VecMonitor`` is needed), with ``infos[s]["cost"]`` the raw H_V of the episode's last
  step. The per-step team metrics are not copied into every slot's info; read them from
  :attr:`last_infos` (the vector env's dict of (B, ...) arrays).
- The attributes ``n_copies``, ``slot_agents``, ``alive_mask`` and ``dead_fraction`` match
  :class:`~coverage_env.wrappers.sb3.SharedPolicyVecEnv`, so code written for it (logging
  callbacks) works unchanged.
- **Seeding.** ``seed(s)`` (which ``PPO(..., seed=s)`` calls) makes the next ``reset`` seed
  env b with ``s + b`` (the vector env's rule) and seeds the action space; automatic
  resets then continue each env's own generator, so ``PPO(seed=s)`` is reproducible.

Agent failures and arrivals (a vector env whose teams change, :mod:`coverage_env.vector`)
follow the dead-slot rules of :class:`~coverage_env.wrappers.sb3.SharedPolicyVecEnv`: the
slot of an agent that failed or has not arrived yet is dead (zero observation, reward 0,
its action ignored, ``infos[s]["alive"]`` False) until its env's episode ends or the agent
arrives, when it reports ``done`` once with a zero ``terminal_observation`` and no
``episode`` entry; :attr:`alive_mask` and :attr:`dead_fraction` tell which and how many.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from coverage_env.vector import VectorCoverageEnv
from coverage_env.wrappers._slots import SlotVecEnv

__all__ = ["BatchedSharedPolicyVecEnv", "make_vec_env"]


class BatchedSharedPolicyVecEnv(SlotVecEnv):
    """SB3 ``VecEnv`` over a :class:`VectorCoverageEnv`, one slot per (env, agent).

    Parameters
    ----------
    vector_env : VectorCoverageEnv
        The batched env (flat observations). Its ``B * n`` agents become the slots.

    Attributes
    ----------
    vector_env : the wrapped env. n_copies : B. n_agents : n.
    last_infos : the vector env's infos (dict of (B, ...) arrays) of the last step/reset.

    Raises
    ------
    ValueError
        If ``vector_env`` is not a VectorCoverageEnv or uses dict observations
        (``"dict"``, ``"maps"``).

    Notes
    -----
    ``get_attr``/``env_method`` act on the one vector env and return its result once per
    requested slot; ``set_attr`` sets the attribute on it; ``get_images`` renders env 0.
    """

    def __init__(self, vector_env: VectorCoverageEnv) -> None:
        if not isinstance(vector_env, VectorCoverageEnv):
            raise ValueError(f"vector_env must be a VectorCoverageEnv, got {vector_env!r}")
        if vector_env.observation_mode not in ("flat", "maps_flat"):
            raise ValueError(
                "BatchedSharedPolicyVecEnv needs flat observations (observation='flat', or "
                f"'maps_flat' for the egocentric maps); got "
                f"observation={vector_env.observation_mode!r}"
            )
        self.vector_env = vector_env
        self.n_copies = vector_env.num_envs
        self.n_agents = vector_env.num_agents
        num_envs = self.n_copies * self.n_agents
        self._init_slots(num_envs)
        self._next_seed: int | None = None
        self.last_infos: dict[str, Any] = {}
        super().__init__(
            num_envs, vector_env.agent_observation_space, vector_env.agent_action_space
        )

    # ------------------------------------------------------------------ properties
    @property
    def slot_agents(self) -> list[tuple[int, str]]:
        """``(env_index, agent_name)`` of each slot (as :class:`SharedPolicyVecEnv`)."""
        names = self.vector_env.possible_agents
        return [(b, a) for b in range(self.n_copies) for a in names]

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next ``reset``: env b is reset with ``seed + b`` (all its slots).

        Returns the seed of each slot's env (length ``num_envs``). ``seed=None`` leaves the
        envs to continue (or draw) their own generators.
        """
        self._next_seed = self._check_seed(seed)
        if self._next_seed is None:
            return [None] * self.num_envs
        seed = self._next_seed
        self.action_space.seed(int(seed))
        return np.repeat(int(seed) + np.arange(self.n_copies), self.n_agents).tolist()

    # ------------------------------------------------------------------ core API
    def reset(self) -> VecEnvObs:
        """Reset every env (with the seed set by :meth:`seed`, used once); returns obs
        (num_envs, obs_dim)."""
        obs, infos = self.vector_env.reset(seed=self._next_seed)
        self._next_seed = None
        self.last_infos = infos
        self._ep_return[:] = 0.0
        self._ep_len[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._alive = infos["alive"].reshape(self.num_envs).copy()
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        a = self._take_actions(actions).astype(np.float64).reshape(self.num_envs, 2)
        bad = ~np.isfinite(a).all(axis=1) & self._alive  # a dead slot's action is ignored
        if bad.any():
            s = int(np.flatnonzero(bad)[0])
            b, i = divmod(s, self.n_agents)
            raise ValueError(
                f"action of slot {s} (env {b}, agent {self.vector_env.possible_agents[i]!r}) "
                f"is not finite: {a[s].tolist()}"
            )
        if self.vector_env.team_changes:
            a = np.where(self._alive[:, None], a, 0.0)
        self._actions = a.reshape(self.n_copies, self.n_agents, 2)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait called without step_async")
        actions, self._actions = self._actions, None
        obs, rew, term, trunc, infos = self.vector_env.step(actions)
        self.last_infos = infos
        if self.vector_env.team_changes:
            return self._step_teams(obs, rew, term, trunc, infos)
        S = self.num_envs
        rewards = rew.reshape(S).astype(np.float32)
        dones = (term | trunc).reshape(S)
        self._ep_return += rew.reshape(S)
        self._ep_len += 1
        self._slot_steps += S
        slot_infos: list[dict[str, Any]] = [{} for _ in range(S)]
        if dones.any():
            finals = infos["final_obs"]
            final_cost = infos["final_info"]["cost"]
            trunc_s = (trunc & ~term).reshape(S)
            for s in np.flatnonzero(dones).tolist():
                b, i = divmod(s, self.n_agents)
                slot_infos[s] = {
                    "terminal_observation": finals[b][i].copy(),
                    "TimeLimit.truncated": bool(trunc_s[s]),
                    "cost": float(final_cost[b]),
                    "episode": self._episode(s),
                }
        return obs.reshape(S, -1), rewards, dones, slot_infos

    def _step_teams(
        self, obs: Any, rew: Any, term: Any, trunc: Any, infos: dict[str, Any]
    ) -> VecEnvStepReturn:
        """A step of a vector env whose teams change (failures, arrivals): the dead-slot
        rules of :class:`~coverage_env.wrappers.sb3.SharedPolicyVecEnv` (its module
        docstring), on whole arrays."""
        S, n = self.num_envs, self.n_agents
        prev = self._alive  # whose agent acted in this transition
        now = infos["alive"].reshape(S)  # after the step (a finished env: its next episode)
        env_done = np.repeat(infos.get("_final_obs", np.zeros(self.n_copies, dtype=bool)), n)
        ended = prev & (term | trunc).reshape(S)  # a failure or the episode's end
        dead_done = ~prev & (env_done | now)  # dead time ends: env reset, or an arrival
        rewards = np.where(prev, rew.reshape(S), 0.0)
        self._ep_return += rewards
        self._ep_len += prev
        self._slot_steps += S
        self._dead_steps += int((~prev).sum())
        slot_infos: list[dict[str, Any]] = [{"alive": bool(a)} for a in prev]
        flat = obs.reshape(S, -1)
        trunc_s = (trunc & ~term).reshape(S)
        finals = infos.get("final_obs", [])
        final_cost = infos["final_info"]["cost"] if "final_info" in infos else infos["cost"]
        for s in np.flatnonzero(ended).tolist():
            b, i = divmod(s, n)
            last = finals[b][i] if env_done[s] else flat[s]
            slot_infos[s].update(
                {
                    "terminal_observation": np.array(last, dtype=np.float32),
                    "TimeLimit.truncated": bool(trunc_s[s]),
                    "cost": float(final_cost[b] if env_done[s] else infos["cost"][b]),
                    "episode": self._episode(s),
                }
            )
        zero = np.zeros(flat.shape[1], dtype=np.float32)
        for s in np.flatnonzero(dead_done).tolist():
            slot_infos[s].update(
                {"terminal_observation": zero.copy(), "TimeLimit.truncated": False}
            )
            self._ep_return[s] = 0.0
            self._ep_len[s] = 0
        self._alive = now.copy()
        out = np.where(now[:, None], flat, 0.0).astype(np.float32)
        return out, rewards.astype(np.float32), ended | dead_done, slot_infos

    def close(self) -> None:
        self.vector_env.close()

    # ------------------------------------------------------------------ attribute access
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute, once per requested slot."""
        value = getattr(self.vector_env, attr_name)
        return [value for _ in self._slots(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env (shared by all slots)."""
        self._slots(indices)
        setattr(self.vector_env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Call a method of the vector env once; its result is repeated per requested slot."""
        slots = self._slots(indices)
        result = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [result for _ in slots]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame (env 0)."""
        if self.render_mode != "rgb_array":
            return [None]
        return [self.vector_env.render(0)]


def make_vec_env(num_envs: int, **kwargs: Any) -> BatchedSharedPolicyVecEnv:
    """``BatchedSharedPolicyVecEnv(VectorCoverageEnv(num_envs, **kwargs))``: ``num_envs`` envs
    of ``voronoi_coverage_v0`` (same keyword arguments) as ``num_envs * n_agents`` slots."""
    return BatchedSharedPolicyVecEnv(VectorCoverageEnv(num_envs, **kwargs))
