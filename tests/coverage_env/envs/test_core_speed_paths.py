"""The env's fused fast paths against the plain functions they replace: the one-call move
(:func:`core.advance_checked`), the scalar rewards (:func:`core.reward_values`), observations
built from raw arrays, and the ``info_level`` option."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from coverage_env import ConvexPolygon, voronoi_coverage_v0
from coverage_env.dynamics import AgentState, SingleIntegrator
from coverage_env.envs import core
from coverage_env.observations import (
    ObservationInputs,
    _build_from_arrays,
    build_observations,
)
from coverage_env.rewards import REWARD_KINDS, REWARDS, compute_reward_values, compute_rewards
from tests.twins.observations import build_observations_numpy

KINDS = ["single_integrator", "double_integrator", "unicycle"]


def _env(**kw):
    base = {"scenario": "paper-fig1", "n_agents": 12, "max_cycles": 40}
    base.update(kw)
    return voronoi_coverage_v0.parallel_env(**base)


def _state(env, rng):
    p = env.positions
    m = p.shape[0]
    return AgentState.at(p, velocities=rng.normal(size=(m, 2)), headings=rng.uniform(-3, 3, m))


# ---------------------------------------------------------------- the fused move
@pytest.mark.parametrize("kind", KINDS)
def test_advance_checked__equals_check_then_advance(kind):
    env = _env(dynamics=kind)
    env.reset(seed=1)
    cfg = env.config
    rng = np.random.default_rng(7)
    for _ in range(20):
        s = _state(env, rng)
        a = rng.normal(size=s.positions.shape) * 3.0  # clipped, saturated, projected
        new, bad = core.advance_checked(cfg, s, a)
        ref = core.advance(cfg, s, a)
        assert bad == -1
        np.testing.assert_array_equal(new.positions, ref.positions)
        np.testing.assert_array_equal(new.velocities, ref.velocities)
        np.testing.assert_array_equal(new.headings, ref.headings)
        assert cfg.domain.contains(new.positions, tol=1e-12).all()


@pytest.mark.parametrize("kind", KINDS)
def test_advance_checked__holds_back_agents_pushed_onto_one_vertex(kind):
    env = _env(dynamics=kind, n_agents=3, max_speed=10.0, domain=ConvexPolygon.unit_square())
    cfg = env.config
    s = AgentState.at(
        [[0.95, 0.9], [0.9, 0.95], [0.5, 0.5]],
        velocities=[[5.0, 5.0], [5.0, 5.0], [0.0, 0.0]],
        headings=[np.pi / 4, np.pi / 4, 0.0],
    )
    a = np.array([[1.0, 1.0], [1.0, 1.0], [0.1, 0.0]])
    if kind == "unicycle":
        a = np.array([[1.0, 0.0], [1.0, 0.0], [0.1, 0.0]])  # full speed along the heading
    new, bad = core.advance_checked(cfg, s, a)
    ref = core.advance(cfg, s, a)
    assert bad == -1
    np.testing.assert_array_equal(new.positions, ref.positions)
    np.testing.assert_array_equal(new.velocities, ref.velocities)
    # both corner agents would land on (1, 1): they stay where they were, at rest
    np.testing.assert_array_equal(new.positions[:2], s.positions[:2])
    np.testing.assert_array_equal(new.velocities[:2], 0.0)
    assert new.positions[2, 0] > 0.5


def test_advance_checked__reports_first_non_finite_row_and_computes_nothing():
    env = _env()
    env.reset(seed=0)
    s = env._state
    a = np.zeros((12, 2))
    a[5, 1] = np.inf
    a[3, 0] = np.nan
    new, bad = core.advance_checked(env.config, s, a)
    assert bad == 3 and bad == int(core.check_actions(a)[0])
    assert new is s


@pytest.mark.parametrize(
    "actions",
    [
        np.full((12, 2), 0.5, dtype=np.float32),  # other dtype
        np.full((12, 4), 0.5)[:, ::2],  # not contiguous
    ],
)
def test_advance_checked__other_inputs_give_the_same_move(actions):
    env = _env()
    env.reset(seed=2)
    new, bad = core.advance_checked(env.config, env._state, actions)
    ref = core.advance(env.config, env._state, actions)
    assert bad == -1
    np.testing.assert_array_equal(new.positions, ref.positions)
    np.testing.assert_array_equal(new.velocities, ref.velocities)


def test_advance_checked__large_teams_take_the_k_d_tree_separation_path():
    env = _env()  # the config does not depend on the team size
    cfg = env.config
    rng = np.random.default_rng(11)
    p = cfg.domain.sample_uniform(rng, 300)
    s = AgentState.at(p)
    a = rng.normal(size=(300, 2)) * 4.0  # many agents pushed onto the boundary and vertices
    new, bad = core.advance_checked(cfg, s, a)
    ref = core.advance(cfg, s, a)
    assert bad == -1
    np.testing.assert_array_equal(new.positions, ref.positions)
    np.testing.assert_array_equal(new.velocities, ref.velocities)
    a[299, 0] = -np.inf
    assert core.advance_checked(cfg, s, a) == (s, 299)


def test_advance_checked__respects_a_dynamics_subclass_that_overrides_step():
    class Frozen(SingleIntegrator):
        def step(self, state, actions, dt, domain, min_separation=0.0):
            return AgentState.at(state.positions)  # never moves

    env = _env(dynamics=Frozen())
    env.reset(seed=0)
    a = np.full((12, 2), 0.7)
    new, bad = core.advance_checked(env.config, env._state, a)
    assert bad == -1
    np.testing.assert_array_equal(new.positions, env.positions)
    a[4] = np.nan
    assert core.advance_checked(env.config, env._state, a)[1] == 4


def test_env__non_finite_action_leaves_state_and_rng_as_they_were():
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (12, 2)).astype(np.float32) for _ in range(12)]
    a, b = _env(failure_prob=0.05), _env(failure_prob=0.05)
    a.reset(seed=4)
    b.reset(seed=4)
    for k, act in enumerate(acts):
        if k == 3:
            bad = dict(zip(a.agents, act))
            bad[a.agents[-1]] = np.array([0.0, np.nan], dtype=np.float32)
            with pytest.raises(ValueError, match=repr(a.agents[-1])):
                a.step(bad)
            assert a.np_random.bit_generator.state == b.np_random.bit_generator.state
            np.testing.assert_array_equal(a.positions, b.positions)
            assert a.time == b.time
        out_a = a.step(dict(zip(a.agents, act[: len(a.agents)])))
        out_b = b.step(dict(zip(b.agents, act[: len(b.agents)])))
        assert a.agents == b.agents
        for x, y in zip(out_a[0].values(), out_b[0].values()):
            np.testing.assert_array_equal(x, y)
        assert out_a[1] == out_b[1] and out_a[2] == out_b[2] and out_a[3] == out_b[3]
        if not a.agents:
            break


# ---------------------------------------------------------------- rewards
COST_ONLY = [k for k in REWARD_KINDS if not REWARDS[k].needs_context]  # from costs alone


@pytest.mark.parametrize("kind", COST_ONLY)
@pytest.mark.parametrize("mass", [2.5, 0.0])
def test_compute_reward_values__broadcast_is_compute_rewards(kind, mass):
    h = np.array([0.3, 0.1, 0.25, 0.05])
    v = compute_reward_values(kind, float(h.sum()), h, mass, 1.7, 0.9)
    r = compute_rewards(kind, float(h.sum()), h, mass, 1.7, 0.9)
    full = np.full(4, v) if isinstance(v, float) else v
    np.testing.assert_array_equal(full, r)
    assert isinstance(v, float) == (not REWARDS[kind].per_agent)
    assert not np.signbit(r).any() or mass > 0  # no -0.0 without mass


@pytest.mark.parametrize("kind", COST_ONLY)
def test_reward_values__env_rewards_are_the_array_rewards(kind):
    env = _env(reward=kind)
    env.reset(seed=3)
    prev = env.partition.cost
    _, rew, _, _, _ = env.step({a: np.full(2, 0.4, dtype=np.float32) for a in env.agents})
    expect = core.rewards(env.config, env.partition, prev)
    assert list(rew.values()) == expect.tolist()
    assert all(type(r) is float for r in rew.values())


# ---------------------------------------------------------------- observations
@pytest.mark.parametrize("kind", KINDS)
def test_observe__raw_arrays_equal_the_inputs_record_and_numpy_twin(kind):
    env = _env(dynamics=kind, include_mass_centroid=True)
    env.reset(seed=5)
    env.step({a: np.full(2, 0.3, dtype=np.float32) for a in env.agents})
    cfg, s, part = env.config, env._state, env.partition
    kw = dict(max_speed=cfg.dynamics.max_speed, phi_scale=cfg.phi_scale)
    inp = ObservationInputs(
        positions=s.positions,
        velocities=s.velocities,
        headings=s.headings,
        cell_vertices=part.vertices,
        cell_offsets=part.offsets,
        neighbor_index=part.neighbor_index,
        neighbor_offsets=part.neighbor_offsets,
        mass=part.mass,
        centroid=part.centroid,
        total_mass=float(part.mass.sum()),
        t=env.time,
    )
    ref = build_observations(inp, cfg.observation, cfg.domain, cfg.density, **kw)
    got = core.observe(cfg, s, part, None, env.time)
    np.testing.assert_array_equal(got, ref)
    twin = build_observations_numpy(inp, cfg.observation, cfg.domain, cfg.density, **kw)
    np.testing.assert_allclose(got, twin, atol=1e-6)
    with_total = core.observe(cfg, s, part, None, env.time, total_mass=float(part.mass.sum()))
    np.testing.assert_array_equal(with_total, ref)
    # other dtypes and layouts give the same values (int32 indices, strided vertices)
    odd = _build_from_arrays(
        cfg.observation,
        cfg.domain,
        cfg.density,
        s.positions,
        s.velocities,
        s.headings,
        np.repeat(part.vertices, 2, axis=0)[::2],
        part.offsets.astype(np.int32),
        part.neighbor_index.astype(np.int32),
        part.neighbor_offsets,
        None,
        part.mass,
        part.centroid,
        float(part.mass.sum()),
        env.time,
        cfg.dynamics.max_speed,
        cfg.phi_scale,
        None,
    )
    np.testing.assert_array_equal(odd, ref)


def test_observe__mass_centroid_without_inputs_raises():
    env = _env(include_mass_centroid=True)
    env.reset(seed=0)
    cfg, s, part = env.config, env._state, env.partition
    with pytest.raises(ValueError, match="include_mass_centroid"):
        _build_from_arrays(
            cfg.observation, cfg.domain, cfg.density, s.positions, s.velocities, s.headings,
            part.vertices, part.offsets, part.neighbor_index, part.neighbor_offsets,
            None, None, None, 1.0, 0.0, 1.0, 1.0, None,
        )  # fmt: skip


# ---------------------------------------------------------------- infos and step dicts
def test_env__info_level_minimal_keeps_cost_fields_and_changes_nothing_else():
    rng = np.random.default_rng(1)
    full, mini = _env(), _env(info_level="minimal")
    _, inf_f = full.reset(seed=9)
    _, inf_m = mini.reset(seed=9)
    for _ in range(15):
        for a in full.agents:
            keys = ["cost_i", "cost", "cost_lower_bound", "covering_radius", "failed"]
            assert list(inf_m[a]) == keys
            assert inf_m[a] == {k: inf_f[a][k] for k in keys}
        assert sum(i["cost_i"] for i in inf_m.values()) == pytest.approx(
            mini.partition.cost, rel=1e-12
        )
        act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in full.agents}
        obs_f, rew_f, term_f, trunc_f, inf_f = full.step(act)
        obs_m, rew_m, term_m, trunc_m, inf_m = mini.step(act)
        assert rew_f == rew_m and term_f == term_m and trunc_f == trunc_m
        for a in obs_f:
            np.testing.assert_array_equal(obs_f[a], obs_m[a])


def test_env__info_level_minimal_failed_agent_info():
    env = _env(info_level="minimal", failure_schedule={2: ["agent_3"]})
    env.reset(seed=0)
    act = {a: np.zeros(2, dtype=np.float32) for a in env.agents}
    env.step(act)
    act.pop("agent_3")
    act["agent_3"] = np.zeros(2, dtype=np.float32)
    _, _, term, _, infos = env.step(act)
    # the same keys as a live agent's minimal info, zeros, failed True
    assert infos["agent_3"] == {
        "cost_i": 0.0,
        "cost": 0.0,
        "cost_lower_bound": 0.0,
        "covering_radius": 0.0,
        "failed": True,
    }
    assert term["agent_3"]
    assert all(infos[a]["failed"] is False for a in env.agents)
    assert all(sorted(infos[a]) == sorted(infos["agent_3"]) for a in env.agents)
    assert "agent_3" not in env.agents


def test_env__info_level_minimal_serves_the_rollout_recorder(make_env):
    from baselines.controllers import make_controller
    from baselines.rollout import rollout

    kw = {"scenario": "uniform", "n_agents": 4, "max_cycles": 12}
    full = rollout(make_env(**kw), make_controller("lloyd"), seed=3)
    mini = rollout(
        make_env(**kw, info_level="minimal"),
        make_controller("lloyd"),
        seed=3,
    )
    np.testing.assert_array_equal(mini.cost, full.cost)
    np.testing.assert_array_equal(mini.positions, full.positions)


def test_env__info_level_minimal_passes_parallel_api_test():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(_env(info_level="minimal", scenario="uniform", n_agents=4), 30)


@pytest.mark.parametrize("bad", ["none", "", None, 1])
def test_env__info_level_bad_value_raises(bad):
    with pytest.raises(ValueError, match="info_level"):
        _env(info_level=bad)


def test_env__step_dicts_are_fresh_each_step():
    env = _env(max_cycles=3)
    env.reset(seed=0)
    act = {a: np.zeros(2, dtype=np.float32) for a in env.agents}
    _, _, term, trunc, _ = env.step(act)
    assert list(term) == env.possible_agents and not any(term.values())
    term["agent_0"] = True  # the caller owns the returned dicts
    trunc.clear()
    _, _, term2, trunc2, _ = env.step(act)
    assert term2 is not term and not any(term2.values())
    assert list(trunc2) == env.possible_agents and not any(trunc2.values())
    _, _, term3, trunc3, _ = env.step(act)
    assert all(trunc3.values()) and not any(term3.values()) and env.agents == []


def test_env__full_infos_neighbours_are_fresh_int64_arrays():
    env = _env()
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
    part = env.partition
    for i, a in enumerate(env.agents):
        nb = infos[a]["neighbors"]
        assert nb.dtype == np.int64
        k = infos[a]["num_neighbors"]
        np.testing.assert_array_equal(nb[infos[a]["neighbors_mask"]], part.neighbors[i][:8])
        assert k == len(part.neighbors[i])
        assert not np.shares_memory(nb, part.neighbor_index)
