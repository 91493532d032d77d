"""The vector env's grouped path for changing teams: envs of equal team size are moved,
partitioned and observed together (several groups of several envs in one step), and env b
still equals the parallel env seeded seed + b bit for bit; the padded partition built from
the groups equals the per-env partitions."""

from __future__ import annotations

import numpy as np

from coverage_env import voronoi_coverage_v0
from coverage_env.vector import VectorCoverageEnv
from tests.coverage_env.envs.test_teams import _index, _run_side_by_side

GROUPED = dict(
    scenario="paper-fig1",
    n_agents=7,
    initial_positions="uniform",
    arrival_schedule={2: [5], 4: {"agent_6": (0.4, 0.3)}},
    failure_prob=0.08,
    max_cycles=9,
)


def test_grouped_steps_hold_several_groups_of_several_envs():
    venv = VectorCoverageEnv(6, **GROUPED)
    venv.reset(seed=4)
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(12):
        venv.step(rng.uniform(-1, 1, (6, 7, 2)))
        groups = {id(g): g for g in venv._core.groups if g is not None}.values()
        seen.add((len(groups), max(g.envs.size for g in groups)))
    assert any(k >= 2 and size >= 2 for k, size in seen), seen


def test_grouped_path_env_b_is_the_parallel_env_seeded_seed_plus_b():
    for extra in ({}, {"reward": "difference", "dynamics": "unicycle"}):
        assert _run_side_by_side({**GROUPED, **extra}, B=6, steps=14, seed=4) > 200


def test_padded_partition_of_the_groups_equals_each_env_alone():
    B = 5
    venv = VectorCoverageEnv(B, **GROUPED)
    envs = [voronoi_coverage_v0.parallel_env(**GROUPED) for _ in range(B)]
    venv.reset(seed=7)
    for b, e in enumerate(envs):
        e.reset(seed=7 + b)
    rng = np.random.default_rng(1)
    for _ in range(6):
        act = rng.uniform(-1, 1, (B, 7, 2))
        venv.step(act)
        for b, e in enumerate(envs):
            e.step({a: act[b, _index(a)] for a in e.agents})
        part = venv.partition
        for b, e in enumerate(envs):
            if not e.agents:
                continue
            one, ref = part.env(b), e.unwrapped.partition
            live = [_index(a) for a in e.agents]
            assert np.flatnonzero(venv.alive[b]).tolist() == live
            for k, i in enumerate(live):
                assert np.array_equal(one.cells[i], ref.cells[k])
                assert one.neighbors[i].tolist() == [live[j] for j in ref.neighbors[k]]
                assert one.mass[i] == ref.mass[k] and one.cost_per_agent[i] == ref.cost_per_agent[k]
            assert part.cost[b] == ref.cost and part.total_mass[b] == float(ref.mass.sum())
            assert venv._core.env_partition(b).cost == ref.cost


def test_grouped_path_with_sensed_knowledge_and_late_arrivals():
    """Under partial knowledge the maps follow each env's team through resets and steps
    while agents arrive later (the team at reset is smaller than the padded batch, which
    once indexed the reset's group state with padded rows: IndexError at reset)."""
    sensed = {
        **GROUPED,
        "scenario": "uniform",
        "knowledge": "sensed",
        "sensor_size": 0.3,
        "communication_range": 0.5,
        "share_maps": True,
        "observation": "maps_flat",
        "max_cycles": 6,
        # the first agents arrive later: the team at reset is agents 2..6
        "arrival_schedule": {2: [0], 4: {"agent_1": (0.4, 0.3)}},
    }
    assert _run_side_by_side(sensed, B=4, steps=10, seed=2) > 100
