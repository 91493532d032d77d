"""What :mod:`training.rllib_policy` does without Ray: finding a checkpoint (here or in
``checkpoint/``, either API stack), picking the policy, the install message, and ``predict``'s
mapping of the policy's actions to the env's box (RLlib's ``normalize_actions``, clipped).
Loading real checkpoints: tests/training/test_train_rllib.py (needs ray[rllib])."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from gymnasium import spaces

from training.rllib_policy import (
    RLLIB_INSTALL,
    RLlibPolicy,
    _pick,
    find_rllib_checkpoint,
    is_rllib_checkpoint,
)


def _checkpoint(root, stack="new", ids=("shared",)):
    root.mkdir(parents=True, exist_ok=True)
    (root / "rllib_checkpoint.json").write_text("{}")
    base = root / ("learner_group/learner/rl_module" if stack == "new" else "policies")
    for i in ids:
        (base / i).mkdir(parents=True)
    return root


@pytest.mark.parametrize("stack", ["new", "old"])
def test_a_checkpoint_is_found_here_or_in_the_run_folders_checkpoint(tmp_path, stack):
    ckpt = _checkpoint(tmp_path / "run" / "checkpoint", stack)
    assert find_rllib_checkpoint(ckpt) == ckpt
    assert find_rllib_checkpoint(tmp_path / "run") == ckpt
    assert is_rllib_checkpoint(tmp_path / "run") and is_rllib_checkpoint(ckpt)


def test_a_folder_without_a_stored_policy_is_not_a_checkpoint(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "rllib_checkpoint.json").write_text("{}")  # no policy beside it
    (tmp_path / "b" / "policies").mkdir(parents=True)  # no rllib_checkpoint.json
    for p in (tmp_path / "a", tmp_path / "b", tmp_path / "missing", tmp_path / "f.zip"):
        assert not is_rllib_checkpoint(p)
    with pytest.raises(ValueError, match=r"'.*/a' is not an RLlib checkpoint \(no rllib_che"):
        find_rllib_checkpoint(tmp_path / "a")


def test_the_policy_is_the_one_named_else_shared_else_the_only_one(tmp_path):
    assert _pick(["a", "shared"], None, tmp_path) == "shared"
    assert _pick(["solo"], None, tmp_path) == "solo"
    assert _pick(["a", "b"], "b", tmp_path) == "b"
    with pytest.raises(ValueError, match=r"no policy 'c' in .* \(it has \['a', 'b'\]\)"):
        _pick(["a", "b"], "c", tmp_path)
    with pytest.raises(ValueError, match=r"holds several policies \['a', 'b'\]: name one"):
        _pick(["a", "b"], None, tmp_path)


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="ray is installed")
def test_loading_without_ray_says_what_to_install(tmp_path):
    ckpt = _checkpoint(tmp_path / "c")
    with pytest.raises(ValueError, match="needs ray\\[rllib\\] and torch") as e:
        RLlibPolicy(ckpt)
    assert RLLIB_INSTALL in str(e.value)


class _RawPolicy:
    """An old-stack policy whose raw actions are given."""

    def __init__(self, raw):
        self.raw = np.asarray(raw, dtype=np.float64)

    def compute_actions(self, obs, explore):
        assert explore is False
        return self.raw[: len(obs)], [], {}


def _policy(raw, low, high, obs_dim=3):
    p = object.__new__(RLlibPolicy)  # no checkpoint: the mapping only
    p.api_stack = "old"
    p._policy = _RawPolicy(raw)
    p.observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
    p.action_space = spaces.Box(np.float32(low), np.float32(high), (2,), np.float32)
    return p


def test_predict_maps_minus_one_one_to_the_box_and_clips():
    raw = [[-1.0, 1.0], [0.0, 0.5], [3.0, -7.0]]
    p = _policy(raw, low=[0.0, -2.0], high=[4.0, 2.0])
    a, state = p.predict(np.zeros((3, 3), np.float32))
    assert state is None and a.dtype == np.float32
    np.testing.assert_allclose(a, [[0.0, 2.0], [2.0, 1.0], [4.0, -2.0]])  # low + (a + 1) w / 2
    unit = _policy(raw, low=-1.0, high=1.0)  # the coverage env's box: identity, clipped
    np.testing.assert_allclose(unit.predict(np.zeros((3, 3), np.float32))[0], np.clip(raw, -1, 1))


def test_predict_scores_the_deterministic_policy_on_its_observation_shape():
    p = _policy([[0.0, 0.0]], low=-1.0, high=1.0)
    with pytest.raises(ValueError, match="deterministic policy only"):
        p.predict(np.zeros((1, 3), np.float32), deterministic=False)
    with pytest.raises(ValueError, match=r"observations of shape \(1, 4\), the policy takes"):
        p.predict(np.zeros((1, 4), np.float32))
    with pytest.raises(ValueError, match=r"observations of shape \(3,\)"):
        p.predict(np.zeros(3, np.float32))
