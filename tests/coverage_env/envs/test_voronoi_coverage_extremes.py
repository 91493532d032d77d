"""Hardening round 3 (issue 27): the env's newer features (team events, sensed knowledge,
maps, weights, ``performance=``) under hostile and extreme inputs."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import voronoi_coverage_v0
from coverage_env.vector import VectorCoverageEnv

ENV_DEFAULTS = {"scenario": "uniform"}


def _zero(env):
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


# -- 1. the whole team fails in the step in which an agent arrives -------------------------
@pytest.mark.parametrize(
    "extra",
    [{}, {"knowledge": "sensed", "observation": "maps", "map_size": 8}],
    ids=["full", "sensed-maps"],
)
def test_whole_team_fails_while_an_agent_arrives(extra):
    kw = dict(
        scenario="uniform",
        n_agents=2,
        failure_schedule={3: ["agent_0"]},
        arrival_schedule={3: ["agent_1"]},
        max_cycles=6,
        **extra,
    )
    env = voronoi_coverage_v0.parallel_env(**kw)
    env.reset(seed=0)
    for _ in range(2):
        env.step(_zero(env))
    obs, rew, term, trunc, infos = env.step(_zero(env))
    assert term["agent_0"] and infos["agent_0"].get("failed")
    assert env.agents == ["agent_1"]
    assert "agent_1" in obs and np.all(np.isfinite(rew["agent_1"]))
    env.step(_zero(env))  # and the episode goes on
    assert env.agents == ["agent_1"]


def test_whole_team_fails_while_an_agent_arrives__vector_env():
    kw = dict(
        scenario="uniform",
        n_agents=2,
        failure_schedule={3: ["agent_0"]},
        arrival_schedule={3: ["agent_1"]},
        max_cycles=6,
    )
    venv = VectorCoverageEnv(2, **kw)
    venv.reset(seed=0)
    for _ in range(4):
        obs, rew, *_, infos = venv.step(np.zeros((2, 2, 2)))
        assert np.isfinite(rew).all()
    assert infos["alive"][:, 1].all() and not infos["alive"][:, 0].any()


# -- 2. huge map windows ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw",
    [
        {"communication_range": 1e9},
        {"map_window": 1e9},
        {"communication_range": 1e5},
        {"dynamics": "unicycle", "map_window": 128.0},
        {"dynamics": "unicycle", "communication_range": 1e9},
    ],
)
def test_huge_map_windows_are_cheap_and_all_outside(kw, make_env):
    import time

    env = make_env(n_agents=4, knowledge="sensed", observation="maps", **kw)
    env.reset(seed=0)  # compiles on first use
    env.step(_zero(env))
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        obs, *_ = env.step(_zero(env))
    assert time.perf_counter() - t0 < 2.0
    for o in obs.values():
        m = o["maps"]
        assert np.isfinite(m).all() and m.min() >= -1 and m.max() <= 1
        assert m[2].mean() > 0.99  # Q is a speck in the window


def test_a_wide_window_equals_the_maps_of_visiting_every_point(make_env):
    """The maps visit only the points that may land on the raster: the same values as
    averaging every point of every cell (a numpy twin), here with q = 80 points a cell."""
    from tests.coverage_env.test_observations_knowledge import _reference_maps

    for dyn in ("single_integrator", "unicycle"):
        env = make_env(
            n_agents=3, knowledge="sensed", observation="maps",
            map_resolution=16, map_size=8, map_window=40.0, sensor_size=0.4, dynamics=dyn,
            communication_range=0.5,
        )  # fmt: skip
        obs, _ = env.reset(seed=2)
        obs, *_ = env.step({a: np.full(2, 0.3) for a in env.agents})
        kv = env.knowledge()
        r = kv.raster
        for i, a in enumerate(env.agents):
            ref = _reference_maps(
                env.positions[i], env.headings[i], kv.maps[i], kv.phi, r.inside, r.origin,
                r.pixel, 40.0, 8, dyn == "unicycle", kv.phi.max(), env.positions, 0.5,
            )  # fmt: skip
            np.testing.assert_allclose(obs[a]["maps"], ref, atol=1e-6)


def test_a_window_of_too_many_raster_pixels_is_refused_naming_the_argument(make_env):
    with pytest.raises(ValueError, match=r"communication_range=1e\+300"):
        make_env(knowledge="sensed", observation="maps", communication_range=1e300)
    with pytest.raises(ValueError, match=r"map_window=1e\+200"):
        make_env(knowledge="sensed", observation="maps", map_window=1e200)


# -- 4. nothing under sensed knowledge carries what was not sensed --------------------------
def _two_densities():
    from coverage_env import densities

    return (
        densities.GaussianMixture([(0.3, 0.3)], covs=[0.01], weights=[1.0]),
        densities.GaussianMixture([(0.7, 0.6)], covs=[0.02], weights=[3.0]),
    )


@pytest.mark.parametrize(
    "extra",
    [{}, {"communication_range": 0.3}, {"dynamics": "unicycle"}, {"observation": "maps"}],
    ids=["exact-cells", "range", "unicycle", "maps"],
)
def test_sensed_nothing_observations_do_not_depend_on_the_density(extra, make_env):
    """Sensor 1e-6: nothing is ever sensed, so observations (mass and centroid blocks
    included) and agent views' integrals are the same under two different densities."""
    runs = []
    for d in _two_densities():
        env = make_env(
            n_agents=4, density=d, knowledge="sensed", sensor_size=1e-6,
            include_mass_centroid=True, max_cycles=5, **extra,
        )  # fmt: skip
        obs, _ = env.reset(seed=0)
        seq = [obs]
        views = [env.agent_views()]
        for _ in range(2):
            obs, *_ = env.step({a: np.full(2, 0.5) for a in env.agents})
            seq.append(obs)
            views.append(env.agent_views())
        runs.append((seq, views))
    (s1, v1), (s2, v2) = runs
    for o1, o2 in zip(s1, s2):
        for a in o1:
            f1 = o1[a]["vector"] if isinstance(o1[a], dict) else o1[a]
            f2 = o2[a]["vector"] if isinstance(o2[a], dict) else o2[a]
            np.testing.assert_array_equal(f1, f2)
    for w1, w2 in zip(v1, v2):
        for a in w1:
            assert w1[a].mass == w2[a].mass == 0.0
            np.testing.assert_array_equal(w1[a].centroid, w2[a].centroid)
            np.testing.assert_array_equal(w1[a].centroid, w1[a].position)


def test_sensed_everything_mass_centroid_match_full_knowledge(make_env):
    """A sensor that covers Q senses all of phi: the believed mass share and centroid offset
    are the true ones up to the raster's midpoint rule."""
    from coverage_env.observations import observation_layout

    d = _two_densities()[1]
    kw = dict(scenario="uniform", n_agents=5, density=d, include_mass_centroid=True)
    full = make_env(**kw)
    sensed = make_env(**kw, knowledge="sensed", sensor_size=10.0, map_resolution=256)
    of, _ = full.reset(seed=4)
    os_, _ = sensed.reset(seed=4)
    lf = observation_layout(full.config.observation)
    ls = observation_layout(sensed.config.observation)
    for a in of:
        for block in ("mass", "centroid"):
            np.testing.assert_allclose(of[a][lf[block]], os_[a][ls[block]], atol=5e-3)
    vf, vs = full.agent_views(), sensed.agent_views()
    for a in vf:
        assert vs[a].mass == pytest.approx(vf[a].mass, rel=2e-2)
        np.testing.assert_allclose(vs[a].centroid, vf[a].centroid, atol=5e-3)


def test_sensed_views_report_the_agents_own_map_not_the_true_density(make_env):
    """A view's integrals under sensed knowledge are the own map's (what decentralized_cvt
    integrates), not the true density's."""
    from coverage_env.knowledge import raster_centroids

    env = make_env(scenario="lpac-small", max_cycles=5)
    env.reset(seed=1)
    env.step({a: np.zeros(2) for a in env.agents})
    kv = env.knowledge()
    views = env.agent_views()
    for i, a in enumerate(env.agents):
        cell = views[a].cell
        m, c = raster_centroids(
            cell, np.array([0, cell.shape[0]]), kv.maps, np.array([i]), kv.phi, kv.raster
        )
        assert views[a].mass == pytest.approx(m[0], rel=1e-12, abs=0.0)
        if m[0] > 0:
            np.testing.assert_allclose(views[a].centroid, c[0], rtol=1e-12)


# -- 5. a domain thinner than half a knowledge pixel ----------------------------------------
def test_a_thin_domain_gets_pixels_inside_it(make_env):
    from baselines import make_controller, rollout
    from coverage_env import ConvexPolygon
    from coverage_env.knowledge import Raster

    Q = ConvexPolygon.box(0.0, 0.0, 100.0, 0.3)
    r = Raster.of(Q, 128)
    assert r.inside.any() and r.pixel < 0.6
    assert Raster.shape_of(Q, 128) == (r.pixel, *r.shape)
    env = make_env(
        domain=Q, n_agents=4, knowledge="sensed", max_cycles=20,
        observation="maps",
    )  # fmt: skip
    obs, infos = env.reset(seed=0)
    assert infos["agent_0"]["exploration_ratio"] > 0
    assert min(o["maps"][2].min() for o in obs.values()) < 1.0  # not all "outside"
    res = rollout(env, make_controller("decentralized_cvt"), seed=0)
    assert np.abs(res.positions[-1] - res.positions[0]).max() > 0.1
    # a square domain keeps its raster
    assert Raster.shape_of(ConvexPolygon.box(0.0, 0.0, 1.0, 1.0), 128) == (1 / 128, 128, 128)


# -- 6. a sensor far larger than the raster -------------------------------------------------
@pytest.mark.parametrize("size", [1e17, 1e19, 1e300])
@pytest.mark.parametrize("shape", ["square", "disk"])
def test_a_huge_sensor_senses_everything(size, shape, make_env):
    env = make_env(n_agents=3, knowledge="sensed", sensor_size=size, sensor_shape=shape)
    _, infos = env.reset(seed=0)
    assert infos["agent_0"]["exploration_ratio"] == pytest.approx(1.0)


# -- 7. an arrival never lands on another agent ---------------------------------------------
@pytest.mark.parametrize("extra", [{}, {"knowledge": "sensed"}], ids=["full", "sensed"])
def test_an_arrival_on_an_occupied_point_is_moved_off_it(extra, make_env):
    env = make_env(
        n_agents=3, initial_positions=[[0.2, 0.2], [0.7, 0.7]],
        arrival_schedule={2: {2: (0.2, 0.2)}, 3: {}}, max_cycles=5, **extra,
    )  # fmt: skip
    env.reset(seed=0)
    env.step(_zero(env))
    _, _, _, _, infos = env.step(_zero(env))
    p = env.positions
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(3)
    sep = env.config.min_separation
    assert d.min() > sep
    assert np.linalg.norm(p[2] - [0.2, 0.2]) < 8 * sep  # close to where it was sent
    assert all(infos[a]["mass"] > 0 for a in env.agents)


def test_two_arrivals_on_one_point_are_separated(make_env):
    env = make_env(
        n_agents=3, initial_positions=[[0.9, 0.9]],
        arrival_schedule={1: {1: (0.0, 0.0), 2: (0.0, 0.0)}}, max_cycles=3,
    )  # fmt: skip
    env.reset(seed=0)
    _, _, _, _, infos = env.step(_zero(env))
    p = env.positions
    assert np.linalg.norm(p[1] - p[2]) > env.config.min_separation
    assert env.config.domain.contains(p).all()
    assert all(infos[a]["mass"] > 0 for a in env.agents)


# -- 15. values that made rewards silently infinite are refused -------------------------------
def test_a_huge_performance_exponent_is_refused_naming_it(make_env):
    with pytest.raises(ValueError, match=r"performance=\('power', 1000000.0\).*D\^alpha"):
        make_env(scenario="paper-fig1", performance=("power", 1e6))
    env = make_env(scenario="paper-fig1", performance=("power", 8.0))
    env.reset(seed=0)
    _, rew, *_ = env.step(_zero(env))
    assert np.isfinite(list(rew.values())).all()


def test_a_density_too_small_for_the_reward_scale_is_refused(make_env):
    from coverage_env.densities import DensityFunction

    tiny = DensityFunction(lambda q, t=0.0: np.full(len(q), 1e-308))
    env = make_env(n_agents=4, density=tiny)
    with pytest.raises(ValueError, match=r"density: its integral over Q is 1e-308"):
        env.reset(seed=0)
    venv = VectorCoverageEnv(2, scenario="uniform", n_agents=4, density=tiny)
    with pytest.raises(ValueError, match=r"env 0: density"):
        venv.reset(seed=0)
    small = DensityFunction(lambda q, t=0.0: np.full(len(q), 1e-200))
    env = make_env(n_agents=4, density=small)
    env.reset(seed=0)
    _, rew, *_ = env.step(_zero(env))
    assert np.isfinite(list(rew.values())).all()


@pytest.mark.parametrize("w", [1e308, -1e308, 1e300])
def test_huge_weights_are_refused_naming_them(w, make_env):
    with pytest.raises(ValueError, match=r"weights\[0\] = .*e\+30[08]"):
        make_env(n_agents=4, weights=[w, 0, 0, 0])
    env = make_env(n_agents=4, weights=[1e6, 0, 0, 0])
    env.reset(seed=0)
    _, rew, *_ = env.step(_zero(env))
    assert np.isfinite(list(rew.values())).all()


# -- 14. (first part) weights under sensed knowledge blame the argument the user gave ------
def test_weights_under_sensed_knowledge_name_communication_range(make_env):
    with pytest.raises(
        ValueError, match=r"communication_range=128\.0 \(under knowledge='sensed'\)"
    ):
        make_env(scenario="lpac-small", weights=np.zeros(8))
    with pytest.raises(ValueError, match=r"sensing_radius=0\.3"):
        make_env(sensing_radius=0.3, weights=np.zeros(16))


# -- 16. knowledge values that meant "full", sensed-only arguments that were ignored -------
@pytest.mark.parametrize("k", ["", False, 0, [], "Full"])
def test_a_falsy_or_unknown_knowledge_is_refused(k, make_env):
    with pytest.raises(ValueError, match=r"knowledge must be one of \('full', 'sensed'\), got"):
        make_env(knowledge=k)


@pytest.mark.parametrize(
    "kw",
    [
        {"communication_range": 0.3},
        {"share_maps": True},
        {"sensor_size": 0.1},
        {"sensor_shape": "disk"},
        {"map_resolution": 64},
    ],
)
def test_sensed_only_arguments_under_full_knowledge_are_refused(kw, make_env):
    ((name, value),) = kw.items()
    with pytest.raises(ValueError, match=rf"{name}={value!r} applies only to knowledge='sensed'"):
        make_env(**kw)
    with pytest.raises(ValueError, match=rf"{name}="):
        make_env(scenario="lpac-small", knowledge="full", **kw)
    make_env(knowledge="sensed", **{"communication_range": 0.3, **kw})


def test_full_knowledge_keeps_its_defaults(make_env):
    env = make_env(knowledge="full", share_maps=np.False_, communication_range=None)
    assert env.task.knowledge.mode == "full"
    assert make_env(scenario="lpac-small", knowledge="full").task.knowledge.mode == "full"


# -- 14. (last part) schedules through JSON (string keys) -----------------------------------
def test_schedules_from_json_with_string_keys(make_env):
    import json

    kw = json.loads(
        '{"scenario": "uniform", "n_agents": 4, "failure_schedule": {"3": ["agent_0"]},'
        ' "arrival_schedule": {"2": {"agent_3": [0.5, 0.5]}}, "max_cycles": 5}'
    )
    env = voronoi_coverage_v0.parallel_env(**kw)
    assert env.task.failure_schedule == {3: [0]} and 2 in env.task.arrival_schedule
    with pytest.raises(ValueError, match=r"failure_schedule key 'x'"):
        make_env(failure_schedule={"x": [0]})
    with pytest.raises(ValueError, match=r"arrival_schedule key '0'"):
        make_env(arrival_schedule={"0": [1]})
