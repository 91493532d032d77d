"""A policy from an RLlib checkpoint, with the ``predict`` of an SB3 model.

:mod:`training.train_rllib` writes ``RUN/config.json`` and, with ``--checkpoint``, the
algorithm checkpoint ``RUN/checkpoint/``. :class:`RLlibPolicy` loads the shared policy of
such a checkpoint without starting Ray:

- new API stack (RLlib's default, what ``train_rllib`` writes): the RLModule stored under
  ``learner_group/learner/rl_module/<module id>``; actions from ``forward_inference``
  through the module's inference action distribution made deterministic (the mean of the
  Gaussian);
- old API stack (``policies/<policy id>/``): ``Policy.from_checkpoint`` and
  ``compute_actions(..., explore=False)``.

Actions are then mapped to the env's box as RLlib's env runners do by default
(``normalize_actions=True``: ``low + (a + 1) (high - low) / 2``, clipped to the box; the
identity plus clipping on the coverage env's ``[-1, 1]^2``). Custom env-to-module connectors
(observation filters) are not applied: ``train_rllib`` configures none.

``ray[rllib]`` is imported only when a checkpoint is loaded; without it a ``ValueError``
says what to install.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["RLlibPolicy", "find_rllib_checkpoint", "is_rllib_checkpoint", "RLLIB_INSTALL"]

RLLIB_INSTALL = (
    "pip install 'ray[rllib]==2.60.*' torch -e . in a separate virtual environment "
    "(ray[rllib] pins gymnasium 1.2.2; `make .venv-rllib/.installed` builds one)"
)
_NEW_STACK = Path("learner_group") / "learner" / "rl_module"
_OLD_STACK = Path("policies")


def is_rllib_checkpoint(path: str | Path) -> bool:
    """True if ``path`` is an RLlib checkpoint folder, or a run folder holding ``checkpoint/``."""
    try:
        find_rllib_checkpoint(path)
    except ValueError:
        return False
    return True


def find_rllib_checkpoint(path: str | Path) -> Path:
    """The algorithm checkpoint folder at ``path`` (or ``path/checkpoint``).

    Raises
    ------
    ValueError
        If neither is a folder with ``rllib_checkpoint.json`` and a stored policy.
    """
    p = Path(path)
    for cand in (p, p / "checkpoint"):
        if (cand / "rllib_checkpoint.json").is_file() and (
            (cand / _NEW_STACK).is_dir() or (cand / _OLD_STACK).is_dir()
        ):
            return cand
    raise ValueError(
        f"{str(p)!r} is not an RLlib checkpoint (no rllib_checkpoint.json beside "
        f"{_NEW_STACK}/ or {_OLD_STACK}/, here or in {str(p / 'checkpoint')!r})"
    )


def _pick(ids: list[str], wanted: str | None, where: Path) -> str:
    if wanted is not None:
        if wanted not in ids:
            raise ValueError(f"no policy {wanted!r} in {str(where)!r} (it has {ids})")
        return wanted
    if "shared" in ids:
        return "shared"
    if len(ids) == 1:
        return ids[0]
    raise ValueError(f"{str(where)!r} holds several policies {ids}: name one")


class RLlibPolicy:
    """The shared policy of an RLlib checkpoint, acting deterministically.

    Parameters
    ----------
    checkpoint : the algorithm checkpoint folder (see :func:`find_rllib_checkpoint`).
    policy_id : the module / policy to load (default ``"shared"``, else the only one).

    Attributes
    ----------
    observation_space, action_space : the policy's per-agent spaces.
    api_stack : ``"new"`` (RLModule) or ``"old"`` (Policy).
    policy_id : the loaded module's id.
    """

    def __init__(self, checkpoint: str | Path, policy_id: str | None = None) -> None:
        ckpt = find_rllib_checkpoint(checkpoint)
        try:
            import torch  # noqa: F401
            from ray.rllib.core.rl_module.rl_module import RLModule
        except ImportError as e:
            raise ValueError(
                f"scoring the RLlib checkpoint {str(ckpt)!r} needs ray[rllib] and torch "
                f"({e}); install with: {RLLIB_INSTALL}"
            ) from None
        self.checkpoint = ckpt
        self.api_stack = "new" if (ckpt / _NEW_STACK).is_dir() else "old"
        root = ckpt / (_NEW_STACK if self.api_stack == "new" else _OLD_STACK)
        ids = sorted(d.name for d in root.iterdir() if d.is_dir())
        self.policy_id = _pick(ids, policy_id, root)
        try:
            if self.api_stack == "new":
                self._module: Any = RLModule.from_checkpoint(str(root / self.policy_id))
                self._module.eval()
                self._dist_cls = self._module.get_inference_action_dist_cls()
                obs_space = self._module.observation_space
                act_space = self._module.action_space
            else:
                from ray.rllib.policy.policy import Policy

                self._policy: Any = Policy.from_checkpoint(str(root / self.policy_id))
                obs_space = self._policy.observation_space
                act_space = self._policy.action_space
        except Exception as e:  # a damaged or foreign checkpoint: say which
            raise ValueError(f"cannot load the RLlib policy in {str(root)!r}: {e}") from None
        self.observation_space = obs_space
        self.action_space = act_space

    def _raw_actions(self, obs: NDArray[np.float32]) -> NDArray[np.float64]:
        if self.api_stack == "old":
            actions = self._policy.compute_actions(obs, explore=False)[0]
            return np.asarray(actions, dtype=np.float64)
        import torch

        with torch.no_grad():
            out = self._module.forward_inference({"obs": torch.from_numpy(obs)})
            dist = self._dist_cls.from_logits(out["action_dist_inputs"]).to_deterministic()
            return dist.sample().cpu().numpy().astype(np.float64)

    def predict(
        self, obs: NDArray[np.float32], deterministic: bool = True
    ) -> tuple[NDArray[np.float32], None]:
        """Actions for a batch of observations ``(m, D)``, in the env's box; like SB3's.

        Raises
        ------
        ValueError
            If ``deterministic`` is False (only the deterministic policy is scored) or the
            observations do not have the policy's shape.
        """
        if not deterministic:
            raise ValueError("RLlibPolicy.predict scores the deterministic policy only")
        x = np.asarray(obs, dtype=np.float32)
        shape = tuple(self.observation_space.shape)
        if x.ndim != 1 + len(shape) or tuple(x.shape[1:]) != shape:
            raise ValueError(f"observations of shape {x.shape}, the policy takes (m, *{shape})")
        a = self._raw_actions(x)
        low = np.asarray(self.action_space.low, dtype=np.float64)
        high = np.asarray(self.action_space.high, dtype=np.float64)
        if np.all(np.isfinite(low)) and np.all(np.isfinite(high)):
            a = low + (a + 1.0) * (high - low) / 2.0  # RLlib's normalize_actions default
        return np.clip(a, low, high).astype(np.float32), None
