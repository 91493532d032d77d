"""Partial knowledge of the density: footprints, knowledge maps, communication, the lpac
scenarios, and what the env reports."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from coverage_env import ConvexPolygon, densities, voronoi_coverage_v0
from coverage_env.knowledge import (
    KnowledgeConfig,
    Raster,
    communication_graph,
    exploration_ratio,
    merge_maps,
    sense,
)
from coverage_env.vector import VectorCoverageEnv

ENV_DEFAULTS = {"scenario": "lpac-small"}


def _area(v):
    x, y = v[:, 0], v[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


Q = ConvexPolygon([(0, 0), (10, 0), (12, 6), (5, 9), (-1, 5)])


@pytest.mark.parametrize("shape", ["square", "disk"])
def test_footprint_marks_exactly_the_pixels_whose_centres_it_covers(shape):
    r = Raster.of(Q, 64)
    cfg = KnowledgeConfig(mode="sensed", sensor_size=2.3, sensor_shape=shape)
    rng = np.random.default_rng(0)
    p = Q.sample_uniform(rng, 5)
    p[0] = Q.vertices[2]  # at a vertex: part of the footprint is outside Q
    known = np.zeros((5, *r.shape), dtype=bool)
    sense(known, p, r, cfg)
    for i in range(5):
        d = r.centers - p[i]
        if shape == "square":
            inside = (np.abs(d[..., 0]) <= 1.15) & (np.abs(d[..., 1]) <= 1.15)
        else:
            inside = d[..., 0] ** 2 + d[..., 1] ** 2 <= 1.15**2
        expect = inside & r.inside
        assert (known[i] == expect).mean() > 0.999  # up to centres exactly on the edge
        assert not (known[i] & ~r.inside).any()
        assert known[i].sum() > 0


def test_merged_maps_are_the_union_of_the_neighbours_maps():
    rng = np.random.default_rng(1)
    known = rng.random((6, 20, 30)) < 0.1
    p = rng.uniform(0, 10, (6, 2))
    adj = communication_graph(p, 4.0)
    assert (adj == adj.T).all() and not adj.diagonal().any()
    merged = merge_maps(known, adj)
    for i in range(6):
        group = [i, *np.flatnonzero(adj[i])]
        np.testing.assert_array_equal(merged[i], known[group].any(axis=0))
    big = rng.uniform(0, 100, (400, 2))  # the k-d tree path
    d = np.linalg.norm(big[:, None] - big[None], axis=-1)
    expect = (d <= 7.0) & ~np.eye(400, dtype=bool)
    np.testing.assert_array_equal(communication_graph(big, 7.0), expect)


def test_decentralized_cell_is_the_voronoi_cell_once_the_range_covers_everyone(make_env):
    env = make_env(communication_range=2000.0, max_cycles=5)
    env.reset(seed=3)
    views = env.agent_views()
    part = env.partition
    for i, a in enumerate(env.agents):
        cell = views[a].cell
        exact = part.vertices[part.offsets[i] : part.offsets[i + 1]]
        assert _area(cell) == pytest.approx(_area(exact), rel=1e-9)


def test_exploration_ratio_and_normalized_cost_in_the_infos(make_env):
    env = make_env(max_cycles=30)
    _, infos = env.reset(seed=0)
    r0 = infos["agent_0"]["exploration_ratio"]
    assert 0 < r0 < 1 and infos["agent_0"]["normalized_cost"] == 1.0
    rng = np.random.default_rng(0)
    for _ in range(10):
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    r1 = infos["agent_0"]["exploration_ratio"]
    assert r1 > r0
    direct = exploration_ratio(env.knowledge_maps, env.density_pixels, env.knowledge_raster)
    assert r1 == pytest.approx(direct, rel=1e-12)
    assert infos["agent_0"]["normalized_cost"] == pytest.approx(
        infos["agent_0"]["cost"] / env._core.cost0[0]
    )


def test_patch_shows_only_what_the_agent_has_sensed(make_env):
    env = make_env(patch_size=7, max_cycles=5)
    obs, _ = env.reset(seed=2)
    lay = env._layout
    for a in env.agents:
        patch, seen = obs[a][lay["density_patch"]], obs[a][lay["density_known"]]
        assert ((patch == 0) | (seen == 1) | (patch == -1)).all()
        assert seen.sum() > 0  # its own footprint
        assert seen.sum() < seen.size  # but not the whole patch


def test_a_new_density_every_episode_from_the_env_generator(make_env):
    env = make_env(max_cycles=5)
    grid = np.stack(np.meshgrid(np.linspace(0, 512, 17), np.linspace(0, 512, 17)), -1).reshape(
        -1, 2
    )
    env.reset(seed=0)
    d0 = env.config.density(grid)
    assert d0.max() > 0
    env.reset(seed=0)
    np.testing.assert_array_equal(env.config.density(grid), d0)
    env.reset(seed=1)
    assert not np.array_equal(env.config.density(grid), d0)
    fixed = make_env(density=densities.Gaussian((256.0, 256.0), 3000.0))
    fixed.reset(seed=1)
    assert isinstance(fixed.config.density, densities.Gaussian)


def test_vector_env_matches_parallel_envs_under_partial_knowledge(make_env):
    venv = VectorCoverageEnv(num_envs=2, scenario="lpac-small", max_cycles=6)
    obs, infos = venv.reset(seed=4)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (8, 2, 8, 2))
    envs = [make_env(max_cycles=6) for _ in range(2)]
    pobs = [e.reset(seed=4 + b)[0] for b, e in enumerate(envs)]
    for b in range(2):
        np.testing.assert_array_equal(obs[b], np.stack(list(pobs[b].values())))
    for a in acts[:5]:
        obs, rew, _, _, infos = venv.step(a)
        for b, e in enumerate(envs):
            o, r, _, _, inf = e.step({x: a[b, i] for i, x in enumerate(e.agents)})
            np.testing.assert_array_equal(obs[b], np.stack(list(o.values())))
            assert infos["exploration_ratio"][b] == inf["agent_0"]["exploration_ratio"]


def test_lpac_small_passes_the_pettingzoo_api_tests(make_env):
    from pettingzoo.test import api_test, parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(make_env(max_cycles=15), num_cycles=15)
        api_test(voronoi_coverage_v0.env(scenario="lpac-small", max_cycles=10), num_cycles=10)


def test_lpac_memory_is_bounded_and_reported(make_env):
    env = make_env(scenario="lpac")
    kn, r = env.task.knowledge, env.knowledge_raster
    assert r.shape == (256, 256)
    assert kn.bytes_per_env(r, 32) == (32 + 1 + 8) * 256 * 256  # 2.6 MiB


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"sensor_size": 0.0}, "sensor_size must be finite and positive"),
        ({"sensor_size": -3}, "sensor_size"),
        ({"communication_range": 0}, "communication_range"),
        ({"map_resolution": 10**6}, "map_resolution"),
        ({"map_resolution": 8000, "n_agents": 64}, "MiB per env"),
        ({"sensor_shape": "hexagon"}, "sensor_shape"),
        ({"knowledge": "psychic"}, "knowledge must be one of"),
    ],
)
def test_bad_knowledge_options_are_named(kw, match, make_env):
    with pytest.raises(ValueError, match=match):
        make_env(**kw)


def test_sensed_needs_a_static_density_and_share_maps_a_range(make_env):
    with pytest.raises(ValueError, match="static density"):
        make_env(scenario="moving-target", knowledge="sensed")
    with pytest.raises(ValueError, match="share_maps needs a communication_range"):
        make_env(scenario="uniform", knowledge="sensed", share_maps=True)


def test_share_maps_spreads_knowledge_along_the_communication_graph(make_env):
    kw = {"scenario": "lpac-small", "max_cycles": 20, "communication_range": 300.0}
    alone = make_env(**kw)
    shared = make_env(share_maps=True, **kw)
    alone.reset(seed=5)
    shared.reset(seed=5)
    for _ in range(3):
        act = {a: np.zeros(2) for a in alone.agents}
        alone.step(act)
        shared.step(act)
    a, s = alone.knowledge_maps, shared.knowledge_maps
    assert (s | a).sum() == s.sum() and s.sum() > a.sum()  # superset, strictly larger
    np.testing.assert_array_equal(a.any(axis=0), s.any(axis=0))  # the team knows the same


def test_cvt_baselines_are_ordered_clairvoyant_centralized_decentralized(make_env):
    """On average over seeds, knowing more covers better: clairvoyant < centralized_cvt <
    decentralized_cvt in normalized cost (lpac-small, a short horizon)."""
    from baselines import make_controller, rollout

    env = make_env(max_cycles=120)
    score = {}
    for name in ("clairvoyant", "centralized_cvt", "decentralized_cvt"):
        vals = []
        for seed in range(3):
            r = rollout(env, make_controller(name), seed=seed)
            vals.append(r.final_cost / r.cost[0])
        score[name] = float(np.mean(vals))
    assert score["clairvoyant"] < score["centralized_cvt"] < score["decentralized_cvt"], score


def test_unknown_importance_makes_the_cvt_baselines_explore(make_env):
    from baselines import make_controller, rollout

    env = make_env(max_cycles=60)
    ratios = []
    for u in (0.0, 0.5):
        got = []
        for seed in range(3):
            rollout(env, make_controller("centralized_cvt", unknown_importance=u), seed=seed)
            got.append(env.exploration_ratio)
        ratios.append(np.mean(got))
    assert ratios[1] > ratios[0]
    with pytest.raises(ValueError, match="unknown_importance"):
        make_controller("decentralized_cvt", unknown_importance=2.0)


def test_compiled_raster_centroids_equal_the_numpy_integrals():
    from coverage_env.knowledge import raster_centroids, raster_integrals

    r = Raster.of(Q, 80)
    rng = np.random.default_rng(4)
    phi = np.where(r.inside, rng.random(r.shape), 0.0)
    known = rng.random((3, *r.shape)) < 0.4
    from coverage_env import geometry

    p = Q.sample_uniform(rng, 6)
    part = geometry.partition(p, Q)
    maps = np.array([0, 1, 2, 0, 1, 2])
    for unknown in (0.0, 0.3):
        mass, cen = raster_centroids(part.vertices, part.offsets, known, maps, phi, r, unknown)
        for i in range(6):
            cell = part.vertices[part.offsets[i] : part.offsets[i + 1]]
            m_ref, c_ref = raster_integrals(cell, known[maps[i]], phi, r, unknown)
            assert mass[i] == pytest.approx(m_ref, rel=1e-12)
            np.testing.assert_allclose(cen[i], c_ref, rtol=1e-12)


def test_a_density_draw_passed_as_density_gives_a_new_draw_every_episode(make_env):
    from coverage_env.densities import NormalFeatures
    from coverage_env.scenarios import NormalFeatureDraw

    env = make_env(scenario="lpac", density=NormalFeatureDraw(n=16), max_cycles=3)
    env.reset(seed=0)
    d0 = env.config.density
    assert isinstance(d0, NormalFeatures) and d0.n_features == 16
    env.reset(seed=0)
    np.testing.assert_array_equal(env.config.density.means, d0.means)
    env.reset(seed=1)
    assert env.config.density.n_features == 16
    assert not np.array_equal(env.config.density.means, d0.means)
