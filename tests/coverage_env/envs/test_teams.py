"""The vector env with changing teams (agent failures, arrivals): padded (B, n) arrays with an
``alive`` mask, env b equal to the parallel env seeded ``seed + b`` bit for bit, atomic
steps, the SB3 bridge's dead slots equal to the dict bridge's, and re-convergence."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from baselines import optimal_cost
from coverage_env import voronoi_coverage_v0
from coverage_env.densities import DensityFunction
from coverage_env.vector import VectorCoverageEnv

TEAMS = dict(
    scenario="uniform",
    n_agents=6,
    arrival_schedule={2: [4], 3: {"agent_5": (0.5, 0.5)}},
    failure_schedule={4: [0]},
    max_cycles=6,
)


def _index(agent: str) -> int:
    return int(agent.rsplit("_", 1)[1])


def _run_side_by_side(kwargs: dict[str, Any], B: int, steps: int, seed: int) -> int:
    """Step a vector env and B parallel envs (seeds seed + b) with the same random actions;
    assert every output agrees; return how many agent-steps were compared."""
    venv = VectorCoverageEnv(B, **kwargs)
    envs = [voronoi_coverage_v0.parallel_env(**kwargs) for _ in range(B)]
    obs, infos = venv.reset(seed=seed)
    for b, env in enumerate(envs):
        pobs, _ = env.reset(seed=seed + b)
        assert sorted(map(_index, pobs)) == np.flatnonzero(infos["alive"][b]).tolist()
        for a, o in pobs.items():
            assert np.array_equal(o, obs[b, _index(a)])
        assert not obs[b, ~infos["alive"][b]].any()
    rng = np.random.default_rng(seed)
    compared = 0
    for _ in range(steps):
        act = rng.uniform(-1, 1, (B, venv.num_agents, 2))
        act[~venv.alive] = np.nan  # absent agents' actions are ignored
        obs, rew, term, trunc, infos = venv.step(act)
        ended = infos.get("_final_obs", np.zeros(B, dtype=bool))
        for b, env in enumerate(envs):
            po, pr, pt, ptr, pi = env.step({a: act[b, _index(a)] for a in env.agents})
            view = infos["final_obs"][b] if ended[b] else obs[b]
            mask = np.zeros(venv.num_agents, dtype=bool)
            for a in po:
                i = _index(a)
                mask[i] = True
                assert np.array_equal(po[a], view[i])
                assert pr[a] == rew[b, i]
                assert (pt[a], ptr[a]) == (term[b, i], trunc[b, i])
                if not pi[a].get("failed"):
                    assert (
                        pi[a]["mass"] == (infos["final_info"] if ended[b] else infos)["mass"][b, i]
                    )
                compared += 1
            assert not rew[b, ~mask].any() and not term[b, ~mask].any()
            assert not trunc[b, ~mask].any()
            assert ended[b] == (not env.agents)
            if not env.agents:
                po, _ = env.reset()
            assert sorted(map(_index, env.agents)) == np.flatnonzero(infos["alive"][b]).tolist()
            # rows of absent agents are zeros, but an agent's last one in the step it fails
            just_failed = term[b] & ~infos["alive"][b] & ~ended[b]
            assert not obs[b, ~infos["alive"][b] & ~just_failed].any()
    return compared


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {"reward": "difference"},
        {"reward": "local", "dynamics": "unicycle"},
        {"failure_schedule": {}, "failure_prob": 0.15, "max_cycles": 9},
        {"terminate_on_convergence": 0.5},
    ],
    ids=["team", "difference", "local-unicycle", "failure_prob", "convergence"],
)
def test_vector_teams__env_b_is_the_parallel_env_seeded_seed_plus_b(extra):
    compared = _run_side_by_side({**TEAMS, **extra}, B=3, steps=14, seed=10)
    assert compared > 100


def test_vector_teams__sensed_knowledge_maps_follow_the_team():
    kw = dict(scenario="lpac-small", arrival_schedule={2: [7]}, failure_schedule={3: [1]},
              max_cycles=4, observation="maps_flat")  # fmt: skip
    _run_side_by_side(kw, B=2, steps=6, seed=3)


def test_vector_teams__absent_agents_have_empty_cells_and_neighbour_indices_are_agents():
    venv = VectorCoverageEnv(2, **TEAMS)
    venv.reset(seed=0)
    env = voronoi_coverage_v0.parallel_env(**TEAMS)
    env.reset(seed=1)
    for _ in range(2):  # agent_4 arrives in step 2
        venv.step(np.zeros((2, 6, 2)))
        env.step({a: np.zeros(2) for a in env.agents})
    part = venv.partition
    one = part.env(1)
    live = [_index(a) for a in env.agents]  # agent_5 arrives in step 3
    assert live == [0, 1, 2, 3, 4]
    ref = env.partition
    for k, i in enumerate(live):
        assert np.array_equal(one.cells[i], ref.cells[k])
        assert one.neighbors[i].tolist() == [live[j] for j in ref.neighbors[k]]
    assert one.cells[5].shape == (0, 2) and one.mass[5] == 0 and one.neighbors[5].size == 0
    assert part.cost[1] == ref.cost
    assert venv.alive.tolist() == [[True] * 5 + [False]] * 2


def test_vector_teams__a_failed_step_leaves_every_env_unchanged():
    """Env 1's density fails after env 0 has stepped: env 0 is put back too."""
    calls = {"bad_from": np.inf}

    def phi(q, t):
        if t >= calls["bad_from"]:
            return np.full(len(q), np.nan)
        return np.ones(len(q))

    density = DensityFunction(phi, static=False)
    venv = VectorCoverageEnv(2, **{**TEAMS, "density": density, "max_cycles": 50})
    venv.reset(seed=0)
    for _ in range(3):
        venv.step(np.zeros((2, 6, 2)))
    venv.reset(options={"reset_mask": np.array([True, False])})  # env 0 at step 0, env 1 at 3
    venv.step(np.zeros((2, 6, 2)))

    def snap():
        return (venv.positions, venv.steps, venv.alive, venv.partition.cost.copy(),
                [r.bit_generator.state for r in venv.np_randoms])  # fmt: skip

    before = snap()
    calls["bad_from"] = 2.5 * venv.config.dt  # env 0 steps to t = 2 dt, env 1 to 5 dt
    act = np.full((2, 6, 2), 0.3)
    with pytest.raises(ValueError, match="env 1"):
        venv.step(act)
    after = snap()
    for x, y in zip(before[:4], after[:4]):
        assert np.array_equal(x, y)
    assert before[4] == after[4]
    calls["bad_from"] = np.inf
    venv.step(act)  # goes on as if the bad step had not been tried
    assert venv.steps.tolist() == [2, 5]


def test_vector_teams__a_non_finite_action_of_a_live_agent_names_env_and_agent():
    venv = VectorCoverageEnv(2, **TEAMS)
    venv.reset(seed=0)
    act = np.zeros((2, 6, 2))
    act[:, 5] = np.inf  # agent_5 has not arrived: ignored
    venv.step(act)
    act[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"env 1, agent 'agent_2' is not finite"):
        venv.step(act)
    assert venv.steps.tolist() == [1, 1]


def test_vector_teams__initial_positions_list_the_team_at_reset():
    venv = VectorCoverageEnv(2, **TEAMS)
    p0 = np.array([[0.1, 0.1], [0.9, 0.1], [0.9, 0.9], [0.1, 0.9]])
    venv.reset(seed=0, options={"initial_positions": p0})
    assert np.array_equal(venv.positions[:, :4], np.broadcast_to(p0, (2, 4, 2)))
    assert not venv.positions[:, 4:].any()
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        venv.reset(options={"initial_positions": np.zeros((6, 2))})


def test_vector_teams__lloyd_reconverges_to_the_optimum_of_the_grown_team(make_env):
    """4 agents, 4 more join at step 60: with Lloyd's law on the vector env's centroids,
    every env ends within 0.5 % of H* of 8 agents."""
    kw = dict(scenario="uniform", n_agents=8, arrival_schedule={60: [4, 5, 6, 7]}, max_cycles=301)
    venv = VectorCoverageEnv(2, **kw)
    obs, infos = venv.reset(seed=3)
    env = make_env(**kw)
    gain = 1.0 / (env.unwrapped.config.dynamics.max_speed * env.unwrapped.config.dt)
    for _ in range(300):
        act = np.clip(gain * (infos["centroid"] - venv.positions), -1, 1)
        obs, rew, term, trunc, infos = venv.step(act)
    h_star = optimal_cost(env.unwrapped.config.domain, env.unwrapped.config.density, 8).cost
    gap = infos["cost"] / h_star - 1
    assert venv.alive.all() and (gap < 5e-3).all(), gap


def test_vector_teams__sb3_bridge_dead_slots_equal_the_dict_bridge():
    pytest.importorskip(
        "stable_baselines3",
        reason="the SB3 bridges need stable-baselines3 (pip install -e '.[train]')",
    )
    from coverage_env.wrappers.sb3 import SharedPolicyVecEnv
    from coverage_env.wrappers.sb3_vector import make_vec_env

    kw = dict(TEAMS, n_agents=5, arrival_schedule={2: [3], 3: {"agent_4": (0.5, 0.5)}})
    B = 2
    a = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**kw)] * B)
    b = make_vec_env(B, **kw)
    a.seed(3)
    b.seed(3)
    assert np.array_equal(a.reset(), b.reset())
    rng = np.random.default_rng(1)
    for _ in range(20):
        act = rng.uniform(-1, 1, (B * 5, 2)).astype(np.float32)
        act[~a.alive_mask] = np.nan  # a dead slot's action is never used
        oa, ra, da, ia = a.step(act)
        ob, rb, db, ib = b.step(act)
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb) and np.array_equal(da, db)
        for x, y in zip(ia, ib):
            assert x["alive"] == y["alive"]
            assert x.get("TimeLimit.truncated") == y.get("TimeLimit.truncated")
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in x:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
            assert ("episode" in x) == ("episode" in y)
            if "episode" in x:
                assert (x["episode"]["r"], x["episode"]["l"]) == (
                    y["episode"]["r"],
                    y["episode"]["l"],
                )
        assert np.array_equal(a.alive_mask, b.alive_mask)
    assert a.dead_fraction == b.dead_fraction > 0
