"""The centralized Gymnasium twin: env checkers, equivalence with the parallel env."""

from __future__ import annotations

import pickle
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import coverage_env  # noqa: F401  (registers the envs)
from coverage_env.centralized import CoverageCentralizedEnv

ENV_DEFAULTS = {"scenario": "paper-fig1"}


def test_centralized__gymnasium_check_env():
    env = gymnasium.make(
        "coverage_env/CoverageCentralized-v0", scenario="uniform", n_agents=4, max_cycles=20
    )
    check_env(env.unwrapped, skip_render_check=True)


def test_centralized__sb3_check_env():
    sb3_checker = pytest.importorskip(
        "stable_baselines3.common.env_checker",
        reason="stable-baselines3 not installed: its env checker comes with the train extra",
    )
    env = CoverageCentralizedEnv(scenario="paper-fig1", n_agents=5, max_cycles=20)
    with warnings.catch_warnings(record=True) as log:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True)
    complaints = [str(w.message) for w in log if "stable_baselines3" in w.filename]
    assert not complaints, complaints


def test_centralized__matches_the_parallel_env_team_reward(make_env):
    cen = CoverageCentralizedEnv(scenario="paper-fig1", n_agents=6, max_cycles=30)
    par = make_env(n_agents=6, max_cycles=30)
    obs, info = cen.reset(seed=3)
    par.reset(seed=3)
    np.testing.assert_array_equal(obs, par.state())
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, 12).astype(np.float32)
        obs, r, term, trunc, info = cen.step(a)
        _, pr, pt, ptr, pinfo = par.step(dict(zip(par.possible_agents, a.reshape(6, 2))))
        assert r == pr["agent_0"]
        assert info["cost"] == pinfo["agent_0"]["cost"]
        np.testing.assert_array_equal(obs, par.state())
        assert cen.observation_space.contains(obs)
    assert trunc and not term


def test_centralized__seeded_resets_repeat():
    env = CoverageCentralizedEnv(scenario="uniform", n_agents=4)
    a, _ = env.reset(seed=11)
    env.step(env.action_space.sample())
    b, _ = env.reset(seed=11)
    np.testing.assert_array_equal(a, b)
    c, _ = env.reset(seed=12)
    assert not np.array_equal(a, c)


def test_centralized__pickle_round_trip():
    env = CoverageCentralizedEnv(scenario="moving-target", n_agents=3, dynamics="unicycle")
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(env.reset(seed=1)[0], clone.reset(seed=1)[0])


def test_centralized__bad_input_raises():
    env = CoverageCentralizedEnv(scenario="uniform", n_agents=3, max_cycles=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="agent_1.*not finite"):
        env.step(np.array([0, 0, np.nan, 0, 0, 0]))
    env.step(np.zeros(6))
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="reward"):
        CoverageCentralizedEnv(reward="local")


def test_centralized__renders_rgb_frames():
    pytest.importorskip("pygame", reason="rendering needs the optional render extra (pygame-ce)")
    env = gymnasium.make(
        "coverage_env/CoverageCentralized-v0",
        scenario="uniform",
        n_agents=3,
        render_mode="rgb_array",
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8
    env.close()
