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
