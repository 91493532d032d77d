"""Power (weighted Voronoi) partitions in the env (``weights=``) and the ``power_lloyd``
controller that descends the power-distance cost."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import make_controller, rollout
from coverage_env import geometry
from coverage_env.vector import VectorCoverageEnv

W6 = np.array([0.0, 0.05, -0.02, 0.1, 0.0, 0.03])


ENV_DEFAULTS = dict(scenario="uniform", n_agents=6, weights=W6, max_cycles=30)


def test_weights__env_partition_is_the_power_partition(make_env):
    env = make_env(scenario="paper-fig1")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, rew, *_, infos = env.step(
            dict(zip(env.agents, rng.uniform(-1, 1, (6, 2)).astype(np.float32)))
        )
        cfg = env.config
        ref = geometry.partition(
            env.positions, cfg.domain, cfg.density, env.time, weights=W6, **cfg.tol_kwargs
        )
        np.testing.assert_array_equal(env.partition.mass, ref.mass)
        np.testing.assert_array_equal(env.partition.centroid, ref.centroid)
        assert infos["agent_0"]["cost"] == ref.cost
        for i, a in enumerate(env.agents):
            assert infos[a]["cost_i"] == ref.cost_per_agent[i]
            assert env.observation_space(a).contains(obs[a])


def test_weights__zero_weights_reproduce_the_voronoi_env_bit_for_bit(make_env):
    def run(**kw):
        env = make_env(scenario="paper-fig1", **kw)
        env.reset(seed=3)
        rng = np.random.default_rng(1)
        out = []
        for _ in range(5):
            o, r, *_ = env.step(dict(zip(env.agents, rng.uniform(-1, 1, (6, 2)))))
            out.append((env.positions.copy(), np.stack(list(o.values())), list(r.values())))
        return out

    for (p1, o1, r1), (p2, o2, r2) in zip(run(weights=np.zeros(6)), run(weights=None)):
        np.testing.assert_array_equal(p1, p2)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_weights__failed_agents_take_their_weights_with_them(make_env):
    env = make_env(failure_schedule={2: ["agent_3"]})
    env.reset(seed=1)
    for _ in range(2):
        env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
    assert "agent_3" not in env.agents
    cfg = env.config
    ref = geometry.partition(env.positions, cfg.domain, None, weights=np.delete(W6, 3))
    np.testing.assert_allclose(env.partition.mass, ref.mass, rtol=1e-12)


def test_weights__power_lloyd_reaches_a_centroidal_power_configuration(make_env):
    """On a uniform square the cost (power distance) decreases every step and the agents
    end at the centroids of their power cells; larger weights own larger cells."""
    w = np.array([0.0, 0.0, 0.02, 0.02, 0.04, 0.04])
    env = make_env(weights=w, max_cycles=300)
    run = rollout(env, make_controller("power_lloyd"), seed=2)
    assert np.all(np.diff(run.cost) <= 1e-12)
    gap = np.linalg.norm(run.positions[-1] - run.centroids[-1], axis=1)
    assert gap.max() < 1e-4
    m = run.masses[-1]
    assert m[[0, 1]].max() < m[[2, 3]].min() and m[[2, 3]].max() < m[[4, 5]].min()


def test_weights__power_lloyd_needs_weights(make_env):
    env = make_env(weights=None)
    with pytest.raises(ValueError, match="power_lloyd.*weights"):
        rollout(env, make_controller("power_lloyd"), seed=0)


def test_weights__vector_env_equals_parallel_envs(make_env):
    venv = VectorCoverageEnv(3, scenario="uniform", n_agents=6, weights=W6, max_cycles=30)
    obs, _ = venv.reset(seed=[0, 1, 2])
    acts = np.random.default_rng(0).uniform(-1, 1, (3, 6, 2))
    vobs, vrew, *_ = venv.step(acts)
    for b in range(3):
        env = make_env()
        o0, _ = env.reset(seed=b)
        np.testing.assert_array_equal(np.stack(list(o0.values())), obs[b])
        o, r, *_ = env.step(dict(zip(env.agents, acts[b])))
        np.testing.assert_array_equal(np.stack(list(o.values())), vobs[b])
        np.testing.assert_allclose(list(r.values()), vrew[b], rtol=1e-12)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"weights": np.zeros(5)}, r"weights"),
        ({"weights": [0, 0, np.nan, 0, 0, 0]}, r"weights"),
        ({"weights": ["a"] * 6}, r"weights"),
        ({"weights": W6, "sensing_radius": 0.5}, r"weights need the exact cells"),
        ({"weights": W6, "performance": ("power", 4)}, r"d\^2 only"),
    ],
)
def test_weights__bad_weights_are_value_errors(kw, match, make_env):
    with pytest.raises(ValueError, match=match):
        make_env(**kw)
