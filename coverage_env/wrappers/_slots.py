"""What the two SB3 bridges share: slots, seeds, action checks and episode statistics.

Both :class:`~coverage_env.wrappers.sb3.SharedPolicyVecEnv` (over PettingZoo env copies)
and :class:`~coverage_env.wrappers.sb3_vector.BatchedSharedPolicyVecEnv` (over one
:class:`~coverage_env.vector.VectorCoverageEnv`) present every agent of every env as one
slot of an SB3 ``VecEnv``. :class:`SlotVecEnv` holds the parts that do not depend on where
the agents come from.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from coverage_env.envs.spec import check_seed

__all__ = ["SlotVecEnv"]


class SlotVecEnv(VecEnv):
    """SB3 ``VecEnv`` base with one slot per agent (see the module docstring).

    Subclasses call :meth:`_init_slots` before ``VecEnv.__init__``."""

    def _init_slots(self, num_envs: int) -> None:
        self._ep_return = np.zeros(num_envs, dtype=np.float64)  # (S,)
        self._ep_len = np.zeros(num_envs, dtype=np.int64)  # (S,)
        self._actions: NDArray[Any] | None = None
        self._t_start = time.time()
        self._alive = np.ones(num_envs, dtype=bool)  # (S,) whose agent is alive now
        self._dead_steps = 0  # slot-steps spent dead, of
        self._slot_steps = 0  # all slot-steps so far
        self.num_envs = num_envs  # get_attr (called by VecEnv.__init__) needs it

    # ------------------------------------------------------------------ dead slots
    @property
    def alive_mask(self) -> NDArray[np.bool_]:
        """(num_envs,) bool: True where the current observation belongs to a living agent."""
        return self._alive.copy()

    @property
    def dead_fraction(self) -> float:
        """Share of slot-steps so far that were spent in dead slots (0.0 before any step)."""
        return self._dead_steps / self._slot_steps if self._slot_steps else 0.0

    # ------------------------------------------------------------------ seeds and actions
    @staticmethod
    def _check_seed(seed: object) -> int | None:
        """The envs' seed rule (None or a non-negative integer)."""
        return check_seed(seed)

    def _take_actions(self, actions: Any) -> NDArray[Any]:
        """``actions`` as a (num_envs, *action_shape) array (a flat array of that size is
        reshaped); ``ValueError`` for any other shape or a non-numeric array."""
        a = np.asarray(actions)
        if a.dtype.kind not in "biuf":
            raise ValueError(f"actions must be a real numeric array, got dtype {a.dtype}")
        expected = (self.num_envs, *(self.action_space.shape or ()))
        if a.shape != expected:
            if a.size != int(np.prod(expected)):
                raise ValueError(f"actions has shape {a.shape}, expected {expected}")
            a = a.reshape(expected)
        return a

    # ------------------------------------------------------------------ episodes
    def _episode(self, slot: int) -> dict[str, Any]:
        """The ``infos["episode"]`` entry of a slot whose episode ends now (SB3's
        ``ep_rew_mean`` logging reads it); the slot's return and length restart at 0."""
        out = {
            "r": float(self._ep_return[slot]),
            "l": int(self._ep_len[slot]),
            "t": round(time.time() - self._t_start, 6),
        }
        self._ep_return[slot] = 0.0
        self._ep_len[slot] = 0
        return out

    # ------------------------------------------------------------------ attribute access
    def _slots(self, indices: VecEnvIndices) -> list[int]:
        """Slot indices (None: all), each checked to be in range."""
        if indices is None:
            return list(range(self.num_envs))
        idx = [indices] if isinstance(indices, (int, np.integer)) else indices
        out = [int(i) for i in idx]
        for i in out:
            if not 0 <= i < self.num_envs:
                raise ValueError(f"slot index {i} out of range [0, {self.num_envs})")
        return out

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """The coverage envs are not Gymnasium-wrapped: always False."""
        return [False for _ in self._slots(indices)]
