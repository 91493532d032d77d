"""The performance function f(d) = d^alpha of eq. (1) in the env: costs, rewards and the
gradient controller follow it."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import make_controller, rollout
from coverage_env.vector import VectorCoverageEnv

ENV_DEFAULTS = {"scenario": "uniform"}


def test_alpha_4_cost_of_one_agent_at_the_centre_of_the_unit_square(make_env):
    """H = int over [-1/2, 1/2]^2 of (x^2 + y^2)^2 = 2/80 + 2/144 = 7/180."""
    env = make_env(
        n_agents=1, initial_positions=[[0.5, 0.5]],
        performance=("power", 4.0),
    )  # fmt: skip
    _, infos = env.reset(seed=0)
    assert infos["agent_0"]["cost"] == pytest.approx(7 / 180, rel=1e-9)
    _, rew, *_ = env.step({"agent_0": np.zeros(2)})
    assert rew["agent_0"] == pytest.approx(-7 / 180, rel=1e-9)  # n / (M area) = 1
    d2 = make_env(n_agents=1, initial_positions=[[0.5, 0.5]])
    assert d2.reset(seed=0)[1]["agent_0"]["cost"] == pytest.approx(1 / 6, rel=1e-12)


def test_vector_env_with_alpha_matches_parallel_envs(make_env):
    kw = {"scenario": "paper-fig1", "n_agents": 5, "performance": ("power", 3.0)}
    venv = VectorCoverageEnv(num_envs=2, **kw)
    venv.reset(seed=1)
    act = np.random.default_rng(0).uniform(-1, 1, (2, 5, 2))
    _, rv, *_ = venv.step(act)
    for b in range(2):
        env = make_env(**kw)
        env.reset(seed=1 + b)
        _, r, *_ = env.step({a: act[b, i] for i, a in enumerate(env.agents)})
        np.testing.assert_allclose(rv[b], [r[a] for a in env.possible_agents], rtol=1e-12)


def test_gradient_controller_descends_the_env_cost_for_alpha_3(make_env):
    env = make_env(n_agents=4, max_cycles=60, performance=("power", 3.0))
    r = rollout(env, make_controller("gradient"), seed=0)
    assert r.final_cost < 0.7 * r.cost[0]


def test_bad_performance_is_named(make_env):
    with pytest.raises(ValueError, match="performance"):
        make_env(performance=("power", 0.5))
