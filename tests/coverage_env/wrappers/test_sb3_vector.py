"""BatchedSharedPolicyVecEnv: SB3 VecEnv semantics, agreement with the dict-based bridge,
PPO smoke and reproducibility, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from coverage_env import voronoi_coverage_v0
from coverage_env.vector import VectorCoverageEnv
from coverage_env.wrappers.sb3 import SharedPolicyVecEnv
from coverage_env.wrappers.sb3_vector import BatchedSharedPolicyVecEnv, make_vec_env

KW = {"scenario": "uniform", "n_agents": 4, "max_cycles": 5}


def test_sb3_vector__slots_shapes_and_auto_reset() -> None:
    venv = make_vec_env(3, **KW)
    assert venv.num_envs == 12
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (12, venv.observation_space.shape[0]) and obs.dtype == np.float32
    total = np.zeros(12)
    for k in range(1, 6):
        venv.step_async(np.zeros((12, 2), dtype=np.float32))
        obs, rew, dones, infos = venv.step_wait()
        assert rew.shape == (12,) and rew.dtype == np.float32 and dones.dtype == np.bool_
        assert len(infos) == 12
        total += rew
        if k < 5:
            assert not dones.any() and all(not i for i in infos)
    assert dones.all()
    for s, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == obs[s].shape
        assert info["episode"]["l"] == 5
        assert info["episode"]["r"] == pytest.approx(total[s], rel=1e-6)
        assert info["cost"] > 0
    assert venv.slot_agents[5] == (1, "agent_1") and venv.dead_fraction == 0.0
    # zero actions: the terminal observation is that of the unchanged start, the returned
    # observation is the next episode's
    assert not np.array_equal(infos[0]["terminal_observation"], obs[0])


def test_sb3_vector__same_transitions_as_the_dict_bridge() -> None:
    fast = make_vec_env(2, **KW)
    slow = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**KW)] * 2)
    fast.seed(5)
    slow.seed(5)
    np.testing.assert_array_equal(fast.reset(), slow.reset())
    rng = np.random.default_rng(0)
    for _ in range(12):  # crosses two auto-resets
        a = rng.uniform(-1, 1, (8, 2)).astype(np.float32)
        o1, r1, d1, i1 = fast.step(a)
        o2, r2, d2, i2 = slow.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for x, y in zip(i1, i2):
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in x:
                np.testing.assert_array_equal(x["terminal_observation"], y["terminal_observation"])
                assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
                assert x["episode"]["r"] == pytest.approx(y["episode"]["r"], rel=1e-9)


def test_sb3_vector__bad_actions_name_slot_env_and_agent() -> None:
    venv = make_vec_env(2, **KW)
    venv.reset()
    a = np.zeros((8, 2))
    a[6, 0] = np.nan
    with pytest.raises(ValueError, match=r"slot 6 \(env 1, agent 'agent_2'\)"):
        venv.step(a)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((7, 2)))
    with pytest.raises(ValueError, match="VectorCoverageEnv"):
        BatchedSharedPolicyVecEnv(voronoi_coverage_v0.parallel_env(**KW))
    with pytest.raises(ValueError, match="flat"):
        BatchedSharedPolicyVecEnv(VectorCoverageEnv(2, observation="dict", **KW))


def test_sb3_vector__attribute_access() -> None:
    venv = make_vec_env(2, **KW)
    assert venv.get_attr("num_agents") == [4] * 8
    assert venv.get_attr("max_cycles", indices=[0, 7]) == [5, 5]
    assert venv.env_is_wrapped(object, indices=3) == [False]
    with pytest.raises(ValueError, match="out of range"):
        venv.get_attr("max_cycles", indices=[8])


def _train(seed: int, dict_bridge: bool = False) -> list[np.ndarray]:
    torch.set_num_threads(1)
    if dict_bridge:
        venv = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**KW)] * 2)
    else:
        venv = make_vec_env(2, **KW)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=seed, device="cpu")
    model.learn(total_timesteps=2 * 16 * venv.num_envs)  # two rollouts, two updates
    return [p.detach().numpy().copy() for p in model.policy.parameters()]


def test_sb3_vector__ppo_runs_and_same_seed_gives_same_parameters() -> None:
    a, b, c = _train(3), _train(3), _train(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    assert all(np.isfinite(x).all() for x in a)
    # the dict-based bridge sees the same transitions: PPO ends with the same parameters
    d = _train(3, dict_bridge=True)
    assert all(np.array_equal(x, y) for x, y in zip(a, d))
