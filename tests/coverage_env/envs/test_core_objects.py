"""Behaviour as objects: starts and rewards given as objects work in every front-end and
the named ones are those objects."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import voronoi_coverage_v0
from coverage_env.envs.core import ClusteredStart, FixedStart, Start, UniformStart
from coverage_env.rewards import REWARDS, LocalReward, Reward, TeamReward
from coverage_env.vector import VectorCoverageEnv


class GridStart(Start):
    """Agents on a jittered row (a user's own start)."""

    def sample(self, domain, n, rng, min_separation):
        x = np.linspace(0.2, 0.8, n) + rng.uniform(-0.01, 0.01, n)
        return np.stack([x, np.full(n, 0.5)], axis=1)


class OffStart(Start):
    def sample(self, domain, n, rng, min_separation):
        return np.full((n, 2), 5.0)


class DoubledTeam(Reward):
    """Twice the team reward (a user's own shaping)."""

    name = "doubled"

    def __call__(self, cost, cost_per_agent, total_mass, area, previous_cost):
        return 2.0 * TeamReward()(cost, cost_per_agent, total_mass, area, previous_cost)


def _env(**kw):
    return voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=4, max_cycles=5, **kw)


def test_named_starts_are_the_start_objects():
    a, b = (
        _env(initial_positions="clustered", cluster_corner=2),
        _env(initial_positions=ClusteredStart(corner=2)),
    )
    np.testing.assert_array_equal(
        np.stack(list(a.reset(seed=3)[0].values())), np.stack(list(b.reset(seed=3)[0].values()))
    )
    assert isinstance(_env(initial_positions="uniform").task.start, UniformStart)
    assert isinstance(
        _env(initial_positions=np.random.default_rng(0).random((4, 2))).task.start, FixedStart
    )


def test_a_users_start_is_drawn_from_the_env_generator_and_checked():
    env = _env(initial_positions=GridStart())
    env.reset(seed=1)
    p1 = env.positions
    env.reset(seed=1)
    np.testing.assert_array_equal(env.positions, p1)
    assert np.allclose(p1[:, 1], 0.5) and env.task.initial_positions == "custom"
    venv = VectorCoverageEnv(
        num_envs=2, scenario="uniform", n_agents=4, initial_positions=GridStart()
    )
    venv.reset(seed=1)
    np.testing.assert_array_equal(venv.positions[0], p1)
    with pytest.raises(ValueError, match="initial_positions"):
        _env(initial_positions=OffStart()).reset(seed=0)


def test_named_rewards_are_the_reward_objects_and_a_users_reward_works():
    assert isinstance(REWARDS["local"], LocalReward) and REWARDS["local"].per_agent
    env, dbl = _env(), _env(reward=DoubledTeam())
    env.reset(seed=0)
    dbl.reset(seed=0)
    act = {a: np.full(2, 0.3) for a in env.agents}
    _, r1, *_ = env.step(act)
    _, r2, *_ = dbl.step(act)
    for a in r1:
        assert r2[a] == pytest.approx(2 * r1[a], rel=1e-15)
    venv = VectorCoverageEnv(num_envs=2, scenario="uniform", n_agents=4, reward=DoubledTeam())
    venv.reset(seed=0)
    _, rv, *_ = venv.step(np.full((2, 4, 2), 0.3))
    np.testing.assert_allclose(rv[0], [r2[a] for a in env.possible_agents], rtol=1e-15)


def test_unknown_reward_is_named():
    with pytest.raises(ValueError, match="unknown reward 'nope'"):
        _env(reward="nope")
