"""The parallel env's infos (:mod:`coverage_env.envs.infos`) equal the per-agent literals
they replace (keys, key order, values, dtypes and shapes) at every info level, with partial
knowledge and through failures, and never share memory with the env or another step."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from coverage_env import voronoi_coverage_v0


def _reference(env, names, alive, part) -> dict[str, dict[str, Any]]:
    """The infos as one dict literal per agent (the construction before the templates)."""
    c, lb, cr = part.cost, part.cost_lower_bound, part.covering_radius
    cost = part.cost_per_agent.tolist()
    level = env.info_level
    if level == "minimal":
        out = {
            a: {"cost_i": ci, "cost": c, "cost_lower_bound": lb, "covering_radius": cr,
                "failed": False}
            for a, ci in zip(names, cost)
        }  # fmt: skip
    elif level == "ragged":
        nb = alive[part.neighbor_index]
        no = part.neighbor_offsets.tolist()
        out = {
            a: {"mass": mi, "centroid": ce, "cost_i": ci, "neighbors": nb[lo:hi], "cost": c,
                "cost_lower_bound": lb, "covering_radius": cr, "failed": False}
            for a, mi, ce, ci, lo, hi in zip(
                names, part.mass.tolist(), part.centroid.copy(), cost, no, no[1:]
            )
        }  # fmt: skip
    else:
        k = env.config.observation.max_neighbors
        padded = np.full((len(names), k), -1, dtype=np.int64)
        for i in range(len(names)):
            lo, hi = part.neighbor_offsets[i], part.neighbor_offsets[i + 1]
            row = alive[part.neighbor_index[lo:hi]][:k]
            padded[i, : row.size] = row
        off = part.neighbor_offsets
        out = {
            a: {"mass": mi, "centroid": ce, "cost_i": ci, "neighbors": pi,
                "neighbors_mask": pi >= 0, "num_neighbors": ni, "cost": c,
                "cost_lower_bound": lb, "covering_radius": cr, "failed": False}
            for a, mi, ce, ci, pi, ni in zip(
                names, part.mass.tolist(), part.centroid.copy(), cost, padded,
                (off[1:] - off[:-1]).tolist(),
            )
        }  # fmt: skip
    if env._core.known is not None:
        c0 = env._core.cost0[0]
        extra = {
            "exploration_ratio": env.exploration_ratio,
            "normalized_cost": float(part.cost / c0) if c0 > 0 else 0.0,
        }
        for v in out.values():
            v.update(extra)
    return out


def _assert_same(got: dict, want: dict) -> None:
    assert list(got) == list(want)
    for a in want:
        assert list(got[a]) == list(want[a]), a
        for k, w in want[a].items():
            g = got[a][k]
            assert type(g) is type(w), (a, k)
            if isinstance(w, np.ndarray):
                assert g.dtype == w.dtype and g.shape == w.shape, (a, k)
                np.testing.assert_array_equal(g, w)
            else:
                assert g == w, (a, k)


CASES = [
    {"scenario": "paper-fig1"},
    {"scenario": "paper-fig1", "info_level": "minimal"},
    {"scenario": "paper-fig1", "info_level": "ragged", "max_neighbors": 3},
    {"scenario": "uniform", "n_agents": 9, "max_neighbors": 2},
    {"scenario": "lpac-small", "n_agents": 5},
    {"scenario": "lpac-small", "n_agents": 5, "info_level": "minimal"},
]


@pytest.mark.parametrize("kwargs", CASES, ids=lambda k: "-".join(map(str, k.values())))
def test_infos__equal_the_per_agent_literals(kwargs):
    env = voronoi_coverage_v0.parallel_env(**kwargs, max_cycles=6)
    _, infos = env.reset(seed=2)
    _assert_same(infos, _reference(env, env.agents, env._alive, env.partition))
    rng = np.random.default_rng(0)
    while env.agents:
        names = list(env.agents)
        acts = {a: rng.uniform(-1, 1, 2) for a in names}
        _, _, _, _, infos = env.step(acts)
        if env.agents:
            _assert_same(infos, _reference(env, names, env._alive, env.partition))


@pytest.mark.parametrize("level", ["full", "minimal", "ragged"])
def test_failed_infos__keys_of_the_level_with_zeros(level):
    env = voronoi_coverage_v0.parallel_env(
        scenario="uniform", n_agents=4, info_level=level, failure_schedule={1: ["agent_2"]}
    )
    env.reset(seed=0)
    _, _, term, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    dead = infos["agent_2"]
    assert term["agent_2"] and dead["failed"] is True
    if level == "ragged":
        assert dead == {"failed": True}
    else:
        assert set(dead) == set(infos["agent_0"])
        assert all(np.all(v == 0) for k, v in dead.items() if k not in ("failed", "neighbors"))
        if level == "full":
            np.testing.assert_array_equal(dead["neighbors"], -np.ones(8, dtype=np.int64))


def test_infos__fresh_per_agent_and_per_step():
    env = voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=6)
    _, first = env.reset(seed=1)
    acts = {a: np.zeros(2) for a in env.agents}
    _, _, _, _, infos = env.step(acts)
    a, b = infos["agent_0"], infos["agent_1"]
    assert a is not b and a is not first["agent_0"]
    a["cost"] = -1.0  # a user's change reaches no other agent's info
    assert b["cost"] != -1.0
    before = env.partition.centroid.copy()
    for info in infos.values():
        info["centroid"][:] = 1e9
        info["neighbors"][:] = 99
    np.testing.assert_array_equal(env.partition.centroid, before)
    _, _, _, _, again = env.step(acts)
    assert not np.any(again["agent_0"]["neighbors"] == 99)
