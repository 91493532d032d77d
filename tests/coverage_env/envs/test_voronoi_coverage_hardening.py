"""Regression tests for the env-side findings of the hardening review: copies keep their
episode, failed steps and resets leave the state as it was, one seed rule, numpy scalars
accepted, clear errors, bounded sampling and O(n log n) resets."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from coverage_env import ConvexPolygon, densities
from coverage_env.envs import core
from coverage_env.vector import VectorCoverageEnv

ENV_DEFAULTS = {"scenario": "uniform", "n_agents": 5, "max_cycles": 30}


def actions(env, rng):
    return {a: rng.uniform(-1, 1, 2) for a in env.agents}


def _trajectory(env, steps, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, *_ = env.step(actions(env, rng))
        out.append((np.stack(list(obs.values())), np.array(list(rew.values()))))
    return out


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_env_copies_keep_their_episode_and_step_on_identically(how, make_env):
    env = make_env(scenario="paper-fig1", dynamics="unicycle", failure_prob=0.05)
    env.reset(seed=4)
    _trajectory(env, 7, 0)  # mid-episode, some agents may have failed
    clone = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    assert clone.agents == env.agents and clone.time == env.time
    np.testing.assert_array_equal(clone.positions, env.positions)
    a, b = _trajectory(env, 12, 1), _trajectory(clone, 12, 1)
    assert len(a) == len(b)
    for (oa, ra), (ob, rb) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)


def test_vector_env_copies_keep_their_episode():
    venv = VectorCoverageEnv(num_envs=3, scenario="paper-fig1", n_agents=4, max_cycles=5)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    venv.step(rng.uniform(-1, 1, (3, 4, 2)))
    clone = pickle.loads(pickle.dumps(venv))
    act = rng.uniform(-1, 1, (6, 3, 4, 2))
    for a in act:  # crosses an auto-reset
        o1, r1, *_ = venv.step(a)
        o2, r2, *_ = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)


def test_env_failed_step_leaves_time_rng_and_state_unchanged(make_env):
    """A density that turns NaN at t = 0.2 raises ValueError in step() and the env's
    time, generator, positions and partition are exactly as before."""

    def phi(q, t):
        return np.full(q.shape[0], np.nan if t > 0.15 else 1.0)

    env = make_env(density=densities.DensityFunction(phi, static=False), failure_prob=0.1)
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    t, pos = env.time, env.positions
    rng_state = copy.deepcopy(env.np_random.bit_generator.state)
    part = env.partition
    for _ in range(3):
        with pytest.raises(ValueError):
            env.step({a: np.zeros(2) for a in env.agents})
    assert env.time == t
    np.testing.assert_array_equal(env.positions, pos)
    assert env.np_random.bit_generator.state == rng_state
    assert env.partition is part


def test_env_partition_is_none_once_every_agent_has_failed(make_env):
    env = make_env(n_agents=3, failure_schedule={2: [0, 1, 2]})
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    assert env.partition is not None
    _, rew, term, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert env.agents == [] and all(term.values()) and all(i["failed"] for i in infos.values())
    assert env.partition is None
    assert env.positions.shape == (0, 2)
    assert env.state()[-1] > 0  # the state still reports time, all agents dead


@pytest.mark.parametrize(
    "schedule, match",
    [
        ({1: None}, r"failure_schedule\[1\] must be an agent"),
        ({1: 3.0}, r"failure_schedule\[1\] must be an agent"),
        ({1: b"agent_0"}, r"failure_schedule\[1\] must be an agent"),
        ({1: ["agent_9"]}, "unknown agent 'agent_9'"),
        ({1: ["agent_01"]}, "unknown agent 'agent_01'"),
        ({0: [1]}, "failure_schedule key 0"),
        ({1: [True]}, "agent names or integer indices"),
    ],
)
def test_env_bad_failure_schedules_are_named(schedule, match, make_env):
    with pytest.raises(ValueError, match=match):
        make_env(failure_schedule=schedule)


def test_env_numpy_scalars_are_numbers(make_env):
    env = make_env(failure_prob=np.float32(0.5), dt=np.float32(0.1), max_speed=np.float64(0.5),
                n_agents=np.int64(4), terminate_on_convergence=np.float32(0.01))  # fmt: skip
    env.reset(seed=np.int64(5))
    assert env.failure_prob == 0.5
    venv = VectorCoverageEnv(num_envs=np.int64(2), scenario="uniform", failure_prob=np.float32(0))
    venv.reset(seed=np.int32(3))


@pytest.mark.parametrize("seed", [True, 1.5, "1", -1, [1]])
def test_env_one_seed_rule(seed, make_env):
    env = make_env()
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)
    venv = VectorCoverageEnv(num_envs=2, scenario="uniform", n_agents=3)
    if isinstance(seed, list):
        seed = [True, 2]
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=seed)


def test_vector_all_false_reset_mask_resets_nothing():
    venv = VectorCoverageEnv(num_envs=3, scenario="uniform", n_agents=3)
    venv.reset(seed=0)
    pos = venv.positions
    obs, infos = venv.reset(options={"reset_mask": np.zeros(3, dtype=bool)})
    np.testing.assert_array_equal(venv.positions, pos)
    assert obs.shape == (3, 3, venv.obs_dim) and infos["step"].tolist() == [0, 0, 0]


def test_env_clear_errors_for_bad_options_and_actions(make_env):
    env = make_env()
    with pytest.raises(ValueError, match="constructor arguments"):
        env.reset(options={"initial_positions": "clustered"})
    env.reset(seed=0)
    pos = env.positions
    with pytest.raises(ValueError, match="real numeric"):
        env.step({a: np.array([1 + 2j, 0]) for a in env.agents})
    np.testing.assert_array_equal(env.positions, pos)
    venv = VectorCoverageEnv(num_envs=2, scenario="uniform", n_agents=3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="real numeric"):
        venv.step(np.ones((2, 3, 2)) * 1j)


@pytest.mark.parametrize("kw", [{"dt": 1e300}, {"max_speed": 1e308}])
def test_env_overflowing_steps_are_rejected_up_front(kw, make_env):
    with pytest.raises(ValueError, match="beyond the size of Q"):
        make_env(**kw)


def test_clustered_start_on_a_sliver_is_drawn_directly_not_forever():
    sliver = ConvexPolygon([(0, 0), (1, 0), (1, 1e-8), (0, 1e-8)])
    p = core.initial_positions(sliver, 6, np.random.default_rng(0), "clustered", corner=0)
    assert p.shape == (6, 2) and sliver.contains(p).all()


def test_start_draw_gives_up_with_a_clear_error():
    box = ConvexPolygon.box(0, 0, 1, 1)
    with pytest.raises(ValueError, match="could not draw 50 starting positions"):
        core.initial_positions(box, 50, np.random.default_rng(0), min_separation=0.5)


def test_closest_pair_matches_brute_force():
    rng = np.random.default_rng(3)
    for n in (2, 10, 64, 65, 500):
        p = rng.random((n, 2))
        i, j, d2 = core.closest_pair(p)
        d = ((p[:, None] - p[None]) ** 2).sum(-1)
        np.fill_diagonal(d, np.inf)
        assert d2 == pytest.approx(d.min(), rel=1e-12) and d[i, j] == pytest.approx(d2)


def test_reset_of_a_large_team_needs_no_pairwise_matrix(make_env):
    """n = 20,000 would need a 6 GB (n, n, 2) array with the pairwise check."""
    env = make_env(n_agents=20_000, patch_size=0, info_level="minimal")
    obs, _ = env.reset(seed=0)
    assert len(obs) == 20_000
    p = env.positions
    assert core.closest_pair(p)[2] > env.config.min_separation**2


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"subdivisions": 10**6}, "subdivisions"),
        ({"subdivisions": 0}, "subdivisions"),
        ({"integration_tol": 0.0}, "integration_tol"),
        ({"integration_tol": 5.0}, "integration_tol"),
        ({"integration_tol": "tight"}, "integration_tol"),
    ],
)
def test_env_quadrature_options_follow_the_geometry_rules(kw, match, make_env):
    with pytest.raises(ValueError, match=match):
        make_env(scenario="paper-fig1", **kw)


def test_env_integration_tol_reaches_the_partition(make_env):
    loose = make_env(scenario="paper-fig1")  # the scenario's fixed rule
    tight = make_env(scenario="paper-fig1", integration_tol=1e-6)
    loose.reset(seed=0)
    tight.reset(seed=0)
    assert np.all(np.isinf(loose.partition.integration_error))
    assert np.all(np.isfinite(tight.partition.integration_error))
    np.testing.assert_allclose(loose.partition.mass, tight.partition.mass, rtol=1e-5)
    fig3 = make_env(scenario="paper-fig3")  # a density with a jump keeps error control
    fig3.reset(seed=0)
    assert np.all(np.isfinite(fig3.partition.integration_error))


def test_agent_views_minimum_enclosing_circles_under_limited_sensing(make_env):
    """The views' circles (one compiled pass over the sensed cells) are the geometry's."""
    from coverage_env import geometry

    env = make_env(scenario="paper-fig1", n_agents=7, sensing_radius=0.5)
    env.reset(seed=2)
    for v in env.agent_views().values():
        c, r = geometry.minimum_enclosing_circle(v.cell)
        np.testing.assert_allclose(v.mec_center, c, atol=1e-12)
        assert v.mec_radius == pytest.approx(r, rel=1e-12)
        assert np.all(np.linalg.norm(v.cell - v.mec_center, axis=1) <= v.mec_radius * (1 + 1e-9))
