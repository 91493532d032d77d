"""The PettingZoo coverage env: API conformance, closed-form rewards, determinism, pickling,
failures, bad input."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    seed_test,
    state_test,
)

import coverage_env  # noqa: F401  (registers the envs)
from coverage_env import ConvexPolygon, densities, voronoi_coverage_v0
from coverage_env.observations import observation_layout

GRID4 = np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]])


ENV_DEFAULTS = {"scenario": "uniform", "n_agents": 4, "max_cycles": 25}


def zero_actions(env):
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


def random_actions(env, rng):
    return {a: rng.uniform(-1.5, 1.5, 2).astype(np.float32) for a in env.agents}


# ---------------------------------------------------------------- PettingZoo conformance
def test_env__parallel_api_test(make_env):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test warns about any irregularity
        parallel_api_test(make_env(), num_cycles=40)


def test_env__parallel_api_test_paper_fig1_defaults():
    parallel_api_test(voronoi_coverage_v0.parallel_env(max_cycles=15), num_cycles=15)


def test_env__aec_api_test():
    api_test(voronoi_coverage_v0.env(scenario="uniform", n_agents=4, max_cycles=20), num_cycles=20)


def test_env__max_cycles_test():
    max_cycles_test(voronoi_coverage_v0)


def test_env__state_test(make_env):
    state_test(
        voronoi_coverage_v0.env(scenario="uniform", n_agents=5, max_cycles=15),
        make_env(n_agents=5),
        num_cycles=10,
    )


def test_env__seed_tests(make_env):
    seed_test(lambda: voronoi_coverage_v0.env(scenario="uniform", n_agents=4, max_cycles=10), 10)
    parallel_seed_test(lambda: make_env(max_cycles=10), 10)


def test_env__pettingzoo_make_passes_max_cycles():
    env = pettingzoo.make("parallel", "coverage_env/voronoi_coverage-v0", max_cycles=7, n_agents=3)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        env.step(zero_actions(env))
        steps += 1
    assert steps == 7
    aec = pettingzoo.make("aec", "coverage_env/voronoi_coverage-v0", max_cycles=3, n_agents=3)
    aec.reset(seed=0)
    assert aec.num_agents == 3


def test_env__spaces_are_the_same_object_every_call(make_env):
    env = make_env()
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
    assert env.action_space("agent_0") is not env.action_space("agent_1")
    with pytest.raises(ValueError, match="agent_9"):
        env.observation_space("agent_9")


# ---------------------------------------------------------------- rewards, closed forms
def test_env__team_reward_of_2x2_grid_is_minus_one_sixth(make_env):
    # unit square, uniform density, 2x2 grid: H_V = 1/24 (DESIGN), scale n / (M A) = 4
    env = make_env(initial_positions=GRID4)
    _, infos = env.reset(seed=0)
    assert infos["agent_0"]["cost"] == pytest.approx(1 / 24, rel=1e-9)
    _, rew, *_ = env.step(zero_actions(env))
    for r in rew.values():
        assert r == pytest.approx(-1 / 6, rel=1e-9)


def test_env__local_rewards_sum_to_team_reward(make_env):
    rng = np.random.default_rng(0)
    env_t, env_l = make_env(reward="team"), make_env(reward="local")
    env_t.reset(seed=4)
    env_l.reset(seed=4)
    for _ in range(5):
        acts = random_actions(env_t, rng)
        _, rt, *_ = env_t.step(acts)
        _, rl, _, _, infos = env_l.step(acts)
        assert sum(rl.values()) == pytest.approx(rt["agent_0"], rel=1e-9)
        # the grid: local reward is -H_i scaled
        a = "agent_2"
        assert rl[a] == pytest.approx(-infos[a]["cost_i"] * 4, rel=1e-9)


def test_env__improvement_reward_telescopes(make_env):
    rng = np.random.default_rng(1)
    env = make_env(reward="improvement")
    _, infos = env.reset(seed=2)
    h0 = infos["agent_0"]["cost"]
    total = 0.0
    for _ in range(8):
        _, rew, _, _, infos = env.step(random_actions(env, rng))
        total += rew["agent_0"]
    # uniform unit square: scale is n / (M A) = 4 at every step
    assert total == pytest.approx((h0 - infos["agent_0"]["cost"]) * 4, rel=1e-9)


def test_env__single_agent_at_centre_has_cost_one_sixth(make_env):
    env = make_env(n_agents=1, initial_positions=[[0.5, 0.5]])
    _, infos = env.reset()
    assert infos["agent_0"]["cost"] == pytest.approx(1 / 6, rel=1e-9)
    _, rew, *_ = env.step(zero_actions(env))
    assert rew["agent_0"] == pytest.approx(-1 / 6, rel=1e-9)


def test_env__lloyd_reaches_gersho_scale_reward(make_env):
    # a Lloyd step through the local views drives the scaled cost towards ~0.16-0.2
    env = make_env(n_agents=16, max_cycles=150)
    env.reset(seed=0)
    first = None
    while env.agents:
        views = env.agent_views()
        acts = {
            a: v.command_to_action((v.centroid - v.position) / v.dt).astype(np.float32)
            for a, v in views.items()
        }
        _, rew, *_ = env.step(acts)
        first = rew["agent_0"] if first is None else first
    assert first < rew["agent_0"]
    assert -0.2 < rew["agent_0"] < -0.155


# ---------------------------------------------------------------- infos and views
def test_env__infos_hold_cell_integrals_and_neighbours(make_env):
    env = make_env(scenario="paper-fig1", n_agents=6)
    env.reset(seed=3)
    _, _, _, _, infos = env.step(random_actions(env, np.random.default_rng(0)))
    part = env.partition
    masses = [infos[a]["mass"] for a in env.agents]
    assert sum(masses) == pytest.approx(part.mass.sum(), rel=1e-12)
    assert sum(infos[a]["cost_i"] for a in env.agents) == pytest.approx(part.cost, rel=1e-9)
    for i, a in enumerate(env.agents):
        info = infos[a]
        np.testing.assert_allclose(info["centroid"], part.centroid[i])
        assert info["cost"] == part.cost
        assert info["cost_lower_bound"] <= info["cost"] + 1e-12
        assert info["covering_radius"] > 0
        nb = info["neighbors"][info["neighbors_mask"]]
        assert info["neighbors"].shape == (8,) and info["num_neighbors"] == nb.size
        np.testing.assert_array_equal(
            nb, part.neighbor_index[part.neighbor_offsets[i] :][: nb.size]
        )
        assert (info["neighbors"][nb.size :] == -1).all()
        for j in nb:
            other = infos[env.possible_agents[j]]
            assert i in other["neighbors"][other["neighbors_mask"]]  # symmetric adjacency


def test_env__infos_have_fixed_shapes_by_default_and_ragged_on_request(make_env):
    """Every agent's info has the same keys and shapes (tensor MARL libraries stack them),
    failed agents included; ``info_level="ragged"`` gives the variable-length lists."""
    env = make_env(scenario="paper-fig1", n_agents=10, max_neighbors=3, failure_schedule={2: [4]})
    _, infos = env.reset(seed=1)
    _, _, _, _, infos2 = env.step(zero_actions(env))
    _, _, _, _, infos3 = env.step(zero_actions(env))
    assert infos3["agent_4"]["failed"] and not infos3["agent_0"]["failed"]
    for inf in (infos, infos2, infos3):
        keys = {tuple(sorted(v)) for v in inf.values()}
        assert len(keys) == 1
        shapes = {tuple(np.shape(v[k]) for k in sorted(v)) for v in inf.values()}
        assert len(shapes) == 1
    part = env.partition
    counts = np.diff(part.neighbor_offsets)
    assert counts.max() > 3  # some agent has more neighbours than the padded length
    for i, a in enumerate(env.agents):
        assert infos3[a]["num_neighbors"] == counts[i]
    ragged = make_env(scenario="paper-fig1", n_agents=10, max_neighbors=3, info_level="ragged")
    _, rinf = ragged.reset(seed=1)
    for a in ragged.agents:
        full = rinf[a]["neighbors"]
        assert full.size == infos[a]["num_neighbors"]
        np.testing.assert_array_equal(infos[a]["neighbors"][: min(3, full.size)], full[:3])


def test_env__infos_never_alias_env_state(make_env):
    env = make_env(scenario="paper-fig1", n_agents=5)
    _, infos = env.reset(seed=0)
    before = env.partition.centroid.copy()
    infos["agent_0"]["centroid"] -= 1.0
    infos["agent_1"]["neighbors"][:] = 0
    np.testing.assert_array_equal(env.partition.centroid, before)
    assert env.agent_views()["agent_0"].centroid.tolist() == before[0].tolist()


def test_env__agent_views_exact_sensing_match_partition(make_env):
    env = make_env(scenario="moving-target", n_agents=5)
    env.reset(seed=1)
    env.step(zero_actions(env))
    views = env.agent_views()
    assert env.agent_views() is views  # cached until the next step
    part = env.partition
    for i, a in enumerate(env.agents):
        v = views[a]
        assert v.mass == pytest.approx(part.mass[i], rel=1e-9)
        np.testing.assert_allclose(v.centroid, part.centroid[i], atol=1e-12)
        assert v.sensing_radius == np.inf
        assert v.mec_radius > 0
        assert np.isfinite(v.mass_rate) and np.isfinite(v.centroid_rate).all()
    assert any(abs(v.mass_rate) > 0 for v in views.values())  # time-varying density


def test_env__agent_views_limited_sensing_cover_the_true_cell(make_env):
    env = make_env(scenario="paper-fig1", n_agents=8, sensing_radius=0.4)
    env.reset(seed=5)
    views = env.agent_views()
    part = env.partition
    for i, a in enumerate(env.agents):
        # W(p_i, R) contains V_i, so its mass is at least M_i
        assert views[a].mass >= part.mass[i] * (1 - 1e-9)
        assert views[a].sensing_radius == 0.4
        assert (np.linalg.norm(views[a].neighbors, axis=1) <= 0.4 + 1e-12).all()


def test_env__adaptive_sensing_gives_the_exact_cells(make_env):
    env_a, env_e = make_env(sensing_radius="adaptive", n_agents=6), make_env(n_agents=6)
    oa, _ = env_a.reset(seed=9)
    oe, _ = env_e.reset(seed=9)
    lay = observation_layout(env_a.config.observation)
    for a in env_a.agents:
        np.testing.assert_allclose(oa[a][lay["cell"]], oe[a][lay["cell"]], atol=1e-6)
    for a, v in env_a.agent_views().items():
        assert v.mass == pytest.approx(env_e.agent_views()[a].mass, rel=1e-9)


# ---------------------------------------------------------------- observations
@pytest.mark.parametrize("dynamics", ["single_integrator", "double_integrator", "unicycle"])
@pytest.mark.parametrize("sensing", [None, 0.5, "adaptive"])
@pytest.mark.parametrize("scenario", ["uniform", "paper-fig1", "paper-fig2", "moving-target"])
@pytest.mark.parametrize(
    "options",
    [
        {},
        {"observation": "dict"},
        {"include_mass_centroid": True, "patch_size": 0, "max_neighbors": 2, "max_vertices": 4},
    ],
)
def test_env__observation_shape_equals_declared_shape(dynamics, sensing, scenario, options):
    env = voronoi_coverage_v0.parallel_env(
        scenario=scenario, n_agents=5, dynamics=dynamics, sensing_radius=sensing, **options
    )
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        for a, o in obs.items():
            space = env.observation_space(a)
            assert space.contains(o), (a, o)
            if isinstance(o, np.ndarray):
                assert o.shape == space.shape and o.dtype == space.dtype
        obs, *_ = env.step(random_actions(env, rng))
    state = env.state()
    assert env.state_space.contains(state)


def test_env__observation_position_and_cell_are_in_the_agent_frame(make_env):
    env = make_env(initial_positions=GRID4, patch_size=0)
    obs, _ = env.reset()
    lay = observation_layout(env.config.observation)
    d = np.sqrt(2.0)
    o = obs["agent_3"]
    np.testing.assert_allclose(o[lay["position"]], [0.25 / d, 0.25 / d], atol=1e-7)
    cell = o[lay["cell"]].reshape(-1, 2)[o[lay["cell_mask"]] > 0]
    np.testing.assert_allclose(np.abs(cell), 0.25 / d, atol=1e-7)  # a 0.5 square around it
    nb = o[lay["neighbors"]].reshape(-1, 2)[o[lay["neighbor_mask"]] > 0]
    assert nb.shape[0] == 2  # two edge neighbours (the diagonal one touches at a point)
    np.testing.assert_allclose(np.sort(np.linalg.norm(nb, axis=1)), [0.5 / d] * 2, atol=1e-7)


# ---------------------------------------------------------------- state
def test_env__state_layout(make_env):
    env = make_env(initial_positions=GRID4)
    env.reset()
    s = env.state()
    n = 4
    np.testing.assert_allclose(s[: 2 * n].reshape(n, 2), (GRID4 - 0.5) / np.sqrt(2), atol=1e-7)
    np.testing.assert_allclose(s[2 * n : 4 * n], 0.0, atol=1e-7)  # at the centroids
    np.testing.assert_allclose(s[4 * n : 5 * n], 0.25, atol=1e-7)  # mass fractions
    np.testing.assert_array_equal(s[5 * n : 6 * n], 1.0)
    assert s[-1] == 0.0


# ---------------------------------------------------------------- determinism and pickle
def _rollout(env, seed, steps):
    rng = np.random.default_rng(seed + 100)
    obs, infos = env.reset(seed=seed)
    out = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            break
        out.append(env.step(random_actions(env, rng)))
    return out


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_env__full_rollout_is_deterministic_under_a_seed(dynamics):
    kw = {"scenario": "paper-fig1", "n_agents": 6, "dynamics": dynamics, "failure_prob": 0.01}
    r1 = _rollout(voronoi_coverage_v0.parallel_env(**kw), 7, 60)
    r2 = _rollout(voronoi_coverage_v0.parallel_env(**kw), 7, 60)
    assert len(r1) == len(r2) and _same(r1, r2)
    r3 = _rollout(voronoi_coverage_v0.parallel_env(**kw), 8, 60)
    assert not _same(r1[0], r3[0])


def test_env__reset_with_the_same_seed_repeats_the_episode(make_env):
    env = make_env(scenario="paper-fig1", failure_prob=0.02)
    assert _same(_rollout(env, 3, 30), _rollout(env, 3, 30))


def test_env__pickle_round_trip(make_env):
    env = make_env(scenario="moving-target", dynamics="double_integrator", sensing_radius=0.6)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.possible_agents == env.possible_agents
    assert clone.observation_space("agent_0") == env.observation_space("agent_0")
    assert _same(_rollout(env, 5, 10), _rollout(clone, 5, 10))


# ---------------------------------------------------------------- failures
def test_env__failure_schedule_removes_agents_and_cells_grow(make_env):
    env = make_env(n_agents=5, failure_schedule={2: ["agent_1"], 3: [0, 4]})
    env.reset(seed=0)
    obs, rew, term, trunc, infos = env.step(zero_actions(env))
    assert env.agents == [f"agent_{i}" for i in range(5)]
    obs, rew, term, trunc, infos = env.step(zero_actions(env))
    assert term["agent_1"] and not trunc["agent_1"] and infos["agent_1"]["failed"]
    assert rew["agent_1"] == 0.0 and "agent_1" in obs
    assert "agent_1" not in env.agents and len(env.agents) == 4
    # survivors cover Q: masses sum to the area of the unit square
    assert sum(infos[a]["mass"] for a in env.agents) == pytest.approx(1.0, rel=1e-9)
    obs, rew, term, trunc, infos = env.step(zero_actions(env))
    assert env.agents == ["agent_2", "agent_3"]
    assert set(obs) == {"agent_0", "agent_2", "agent_3", "agent_4"}
    assert env.partition.n == 2 and env.partition.mass.sum() == pytest.approx(1.0)
    s = env.state()
    np.testing.assert_array_equal(s[5 * 5 : 6 * 5], [0, 0, 1, 1, 0])  # alive flags
    with pytest.raises(ValueError, match="agent_1"):
        env.step({"agent_1": [0, 0], "agent_2": [0, 0], "agent_3": [0, 0]})


def test_env__random_failures_pass_the_api_tests(make_env):
    parallel_api_test(make_env(n_agents=6, failure_prob=0.05, max_cycles=60), num_cycles=60)
    api_test(
        voronoi_coverage_v0.env(scenario="uniform", n_agents=6, failure_prob=0.05, max_cycles=40),
        num_cycles=40,
    )


def test_env__all_agents_failing_ends_the_episode(make_env):
    env = make_env(n_agents=3, failure_schedule={1: [0, 1, 2]})
    env.reset(seed=0)
    obs, rew, term, trunc, infos = env.step(zero_actions(env))
    assert env.agents == [] and all(term.values()) and set(obs) == set(env.possible_agents)
    assert env.state_space.contains(env.state())
    with pytest.raises(ValueError, match="no live agents"):
        env.step({})


# ---------------------------------------------------------------- episode end
def test_env__terminates_once_converged(make_env):
    env = make_env(initial_positions=GRID4, terminate_on_convergence=1e-6)
    env.reset()
    _, _, term, trunc, _ = env.step(zero_actions(env))
    assert all(term.values()) and not any(trunc.values()) and env.agents == []


def test_env__truncates_at_max_cycles(make_env):
    env = make_env(max_cycles=3)
    env.reset(seed=0)
    for k in range(3):
        _, _, term, trunc, _ = env.step(zero_actions(env))
        assert all(trunc.values()) == (k == 2) and not any(term.values())
    assert env.agents == []


# ---------------------------------------------------------------- scenarios and starts
def test_env__scenario_values_and_explicit_overrides():
    env = voronoi_coverage_v0.parallel_env(scenario="paper-fig2", n_agents=5, dt=0.05)
    assert len(env.possible_agents) == 5 and env.config.dt == 0.05
    assert isinstance(env.config.density, densities.EllipseRing)
    assert env.config.density.k == 500 and env.config.density.r2 == 0.3
    assert env.max_cycles == 200
    fig1 = voronoi_coverage_v0.parallel_env()
    assert fig1.config.domain == ConvexPolygon.paper_fig1()
    np.testing.assert_allclose(fig1.config.density.cov, np.eye(2) * 0.1)
    np.testing.assert_allclose(fig1.config.density.mean, [0.35, 0.25])
    custom = voronoi_coverage_v0.parallel_env(
        scenario="uniform", domain=[[0, 0], [2, 0], [0, 2]], density=densities.Line()
    )
    assert custom.config.domain.area == pytest.approx(2.0)


def test_env__clustered_start_lies_in_one_corner():
    env = voronoi_coverage_v0.parallel_env(scenario="paper-fig1")
    env.reset(seed=0)
    q = env.config.domain
    corner = q.vertices[0] + 0.2 * (q.centroid - q.vertices[0])
    d = np.linalg.norm(env.positions - corner, axis=1)
    assert (d <= 0.1 * q.diameter + 1e-12).all()
    assert q.contains(env.positions).all()


def test_env__reset_options_place_agents(make_env):
    env = make_env()
    env.reset(options={"initial_positions": GRID4[::-1]})
    np.testing.assert_array_equal(env.positions, GRID4[::-1])
    with pytest.raises(ValueError, match="initial_positions"):
        env.reset(options={"initial_positions": [[0.5, 0.5]] * 4})


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "bad, match",
    [
        ({"agent_1": [np.nan, 0.0]}, "agent_1.*not finite"),
        ({"agent_2": [np.inf, 0.0]}, "agent_2.*not finite"),
        ({"agent_0": [1.0, 0.0, 0.0]}, "agent_0.*shape"),
        ({"agent_3": 0.5}, "agent_3.*shape"),
        ({"agent_3": "left"}, "agent_3"),
        ({"agent_7": [0.0, 0.0]}, "agent_7"),
        ({"bob": [0.0, 0.0]}, "bob"),
    ],
)
def test_env__bad_actions_raise_and_leave_state_unchanged(bad, match, make_env):
    env, ref = make_env(), make_env()
    env.reset(seed=1)
    ref.reset(seed=1)
    acts = zero_actions(env)
    acts.update(bad)
    before = env.positions
    with pytest.raises(ValueError, match=match):
        env.step(acts)
    np.testing.assert_array_equal(env.positions, before)
    # the env goes on exactly like one that never saw the bad step
    rng1, rng2 = np.random.default_rng(0), np.random.default_rng(0)
    a = env.step(random_actions(env, rng1))
    b = ref.step(random_actions(ref, rng2))
    assert _same(a, b)


def test_env__missing_action_raises_naming_the_agent(make_env):
    env = make_env()
    env.reset(seed=0)
    acts = zero_actions(env)
    del acts["agent_2"]
    with pytest.raises(ValueError, match="missing action for live agent 'agent_2'"):
        env.step(acts)


def test_env__out_of_range_actions_are_clipped(make_env):
    env = make_env(initial_positions=GRID4)
    env.reset()
    acts = zero_actions(env)
    acts["agent_0"] = np.array([1e6, 0.0])
    env.step(acts)
    # max_speed 0.5 (uniform scenario), dt 0.1
    np.testing.assert_allclose(env.positions[0], [0.3, 0.25], atol=1e-12)


def test_env__step_before_reset_raises(make_env):
    with pytest.raises(ValueError, match="reset"):
        make_env().step({})


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_agents": 0},
        {"n_agents": 2.5},
        {"scenario": "paper-fig9"},
        {"dt": -0.1},
        {"max_speed": float("nan")},
        {"max_cycles": 0},
        {"reward": "global"},
        {"sensing_radius": -1.0},
        {"sensing_radius": "wide"},
        {"observation": "image"},
        {"dynamics": "boat"},
        {"failure_prob": 1.5},
        {"failure_schedule": {0: ["agent_0"]}},
        {"failure_schedule": {3: ["agent_99"]}},
        {"initial_positions": "spiral"},
        {"initial_positions": [[2.0, 2.0]] * 4},
        {"initial_positions": [[0.5, 0.5]] * 3},
        {"cluster_corner": 9},
        {"render_mode": "ascii"},
        {"terminate_on_convergence": 0.0},
        {"subdivisions": 0},
        {"geometry_method": "magic"},
        {"max_vertices": 2},
    ],
)
def test_env__bad_configuration_raises(kwargs, make_env):
    with pytest.raises(ValueError):
        make_env(**kwargs)


# ---------------------------------------------------------------- the array core
@pytest.mark.parametrize("sensing", [None, 0.5])
def test_env__step_equals_composition_of_core_functions(sensing):
    from coverage_env.envs import core

    env = voronoi_coverage_v0.parallel_env(
        scenario="moving-target", n_agents=6, dynamics="double_integrator", sensing_radius=sensing
    )
    env.reset(seed=2)
    cfg, state, cost = env.config, env._state, env.partition.cost
    rng = np.random.default_rng(0)
    for k in range(1, 6):
        acts = rng.uniform(-2, 2, (6, 2))
        obs, rew, *_ = env.step(dict(zip(env.agents, acts)))
        t = k * cfg.dt
        state = core.advance(cfg, state, acts)
        part = core.evaluate(cfg, state.positions, t)
        sensed = core.sense(cfg, state.positions, t)
        mine = core.observe(cfg, state, part, sensed, t)
        np.testing.assert_array_equal(mine, np.stack([obs[a] for a in env.agents]))
        np.testing.assert_array_equal(core.rewards(cfg, part, cost), list(rew.values()))
        cost = part.cost


@pytest.mark.parametrize("scenario", ["paper-fig1", "moving-target"])
def test_env__using_agent_views_does_not_change_the_episode(scenario, make_env):
    from coverage_env.envs import core

    rng1, rng2 = np.random.default_rng(0), np.random.default_rng(0)
    env_v, env_p = make_env(scenario=scenario, n_agents=6), make_env(scenario=scenario, n_agents=6)
    env_v.reset(seed=1)
    env_p.reset(seed=1)
    for _ in range(6):
        # after the first call the views come from the step's own partition
        views = env_v.agent_views()
        full = core.evaluate(
            env_v.config, env_v.positions, env_v.time, compute_mec=True, compute_rates=True
        )
        for i, a in enumerate(env_v.agents):
            assert views[a].mass == full.mass[i] == env_v.partition.mass[i]
            np.testing.assert_array_equal(views[a].mec_center, full.mec_center[i])
            assert views[a].mass_rate == full.mass_rate[i]
        a = env_v.step(random_actions(env_v, rng1))
        b = env_p.step(random_actions(env_p, rng2))
        assert _same(a, b)


def test_env__zero_density_gives_zero_rewards_not_nan(make_env):
    far = densities.Gaussian(mean=(100.0, 100.0), cov=0.01)  # underflows to 0 on Q
    for reward in ("team", "local", "improvement"):
        env = make_env(density=far, reward=reward, include_mass_centroid=True)
        env.reset(seed=0)
        obs, rew, _, _, infos = env.step({a: np.ones(2) for a in env.agents})
        assert all(r == 0.0 and not np.signbit(r) for r in rew.values())
        assert all(np.isfinite(o).all() for o in obs.values())
        assert infos["agent_0"]["mass"] == 0.0
        assert env.state_space.contains(env.state())


def test_env__velocity_and_heading_accessors_follow_the_dynamics():
    env = voronoi_coverage_v0.parallel_env(
        scenario="uniform", n_agents=4, dynamics="double_integrator", max_speed=1.0, dt=0.1
    )
    env.reset(seed=0)
    np.testing.assert_array_equal(env.velocities, 0.0)
    scale = env.agent_views()["agent_0"].action_scale
    env.step({a: np.array([0.5, 0.0], dtype=np.float32) for a in env.agents})
    # from rest: v = dt * a (unless the wall projection removed an outward component)
    np.testing.assert_allclose(env.velocities[:, 1], 0.0, atol=1e-12)
    assert np.all(env.velocities[:, 0] <= 0.1 * 0.5 * scale[0] + 1e-12)
    uni = voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=3, dynamics="unicycle")
    uni.reset(seed=1)
    h0 = uni.headings
    uni.step({a: np.array([0.0, 1.0], dtype=np.float32) for a in uni.agents})
    turn = uni.agent_views()["agent_0"].action_scale[1] * uni.config.dt
    np.testing.assert_allclose(np.angle(np.exp(1j * (uni.headings - h0))), turn, atol=1e-9)
