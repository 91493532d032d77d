"""Hardening round 3 (issue 27): the env's newer features (team events, sensed knowledge,
maps, weights, ``performance=``) under hostile and extreme inputs."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import voronoi_coverage_v0
from coverage_env.vector import VectorCoverageEnv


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
def test_huge_map_windows_are_cheap_and_all_outside(kw):
    import time

    env = voronoi_coverage_v0.parallel_env(
        scenario="uniform", n_agents=4, knowledge="sensed", observation="maps", **kw
    )
    env.reset(seed=0)  # compiles on first use
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        obs, *_ = env.step(_zero(env))
    assert time.perf_counter() - t0 < 2.0
    for o in obs.values():
        m = o["maps"]
        assert np.isfinite(m).all() and m.min() >= -1 and m.max() <= 1
        assert m[2].mean() > 0.99  # Q is a speck in the window


def test_a_wide_window_equals_the_maps_of_visiting_every_point():
    """The maps visit only the points that may land on the raster: the same values as
    averaging every point of every cell (a numpy twin), here with q = 80 points a cell."""
    from tests.envs.test_knowledge_observations import _reference_maps

    for dyn in ("single_integrator", "unicycle"):
        env = voronoi_coverage_v0.parallel_env(
            scenario="uniform", n_agents=3, knowledge="sensed", observation="maps",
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


def test_a_window_of_too_many_raster_pixels_is_refused_naming_the_argument():
    with pytest.raises(ValueError, match=r"communication_range=1e\+300"):
        voronoi_coverage_v0.parallel_env(
            scenario="uniform", knowledge="sensed", observation="maps", communication_range=1e300
        )
    with pytest.raises(ValueError, match=r"map_window=1e\+200"):
        voronoi_coverage_v0.parallel_env(
            scenario="uniform", knowledge="sensed", observation="maps", map_window=1e200
        )
