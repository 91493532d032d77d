"""Agent arrivals (``arrival_schedule``): agents that join mid-episode, within PettingZoo's
rules (``possible_agents`` fixed, arrivals enter ``env.agents``), and the team re-converges
to the new team's optimum."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from baselines import make_controller, optimal_cost, rollout
from coverage_env import voronoi_coverage_v0
from coverage_env.wrappers.sb3 import SharedPolicyVecEnv

ENV_DEFAULTS = dict(scenario="uniform", n_agents=6, max_cycles=20)


def zero_actions(env):
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


def test_arrivals__enter_env_agents_at_their_step_and_position(make_env):
    env = make_env(arrival_schedule={3: {"agent_2": (0.5, 0.5)}, 5: [4, 5]})
    obs, infos = env.reset(seed=0)
    assert env.agents == ["agent_0", "agent_1", "agent_3"]
    assert sorted(obs) == sorted(infos) == env.agents
    assert env.possible_agents == [f"agent_{i}" for i in range(6)]
    assert env.positions.shape == (3, 2)
    for k in (1, 2):
        obs, rew, term, trunc, infos = env.step(zero_actions(env))
        assert env.agents == ["agent_0", "agent_1", "agent_3"], k
    before = env.positions.copy()
    obs, rew, term, trunc, infos = env.step(zero_actions(env))
    assert env.agents == ["agent_0", "agent_1", "agent_2", "agent_3"]
    assert set(obs) == set(rew) == set(term) == set(trunc) == set(infos) == set(env.agents)
    p = env.positions
    np.testing.assert_array_equal(p[2], [0.5, 0.5])  # the scheduled position, at rest
    np.testing.assert_array_equal(p[[0, 1, 3]], before)  # zero actions: the others stay
    part = env.partition
    assert part.n == 4
    assert part.mass.sum() == pytest.approx(1.0, rel=1e-9)  # the four cells tile Q
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
    env.step(zero_actions(env))
    env.step(zero_actions(env))
    assert env.agents == [f"agent_{i}" for i in range(6)]
    st = env.state()
    assert env.state_space.contains(st)


def test_arrivals__parallel_api_test(make_env):
    env = make_env(
        arrival_schedule={2: {"agent_1": None}, 4: {"agent_3": (0.2, 0.7)}}, max_cycles=8
    )
    parallel_api_test(env, num_cycles=10)


def test_arrivals__drawn_positions_come_from_the_env_generator(make_env):
    def run(seed):
        env = make_env(arrival_schedule={2: [0, 5]}, dynamics="unicycle")
        env.reset(seed=seed)
        for _ in range(3):
            env.step(zero_actions(env))
        return env.positions.copy(), env.headings.copy()

    p1, h1 = run(7)
    p2, h2 = run(7)
    p3, _ = run(8)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(h1, h2)
    assert not np.array_equal(p1, p3)
    assert p1.shape == (6, 2)


def test_arrivals__lloyd_reconverges_to_the_new_teams_optimum(make_env):
    """4 agents converge, 4 more join at step 60 at drawn positions: Lloyd ends within
    0.5 % of H* of 8 agents (and, before the arrival, within 1 % of H* of 4). (The 8-agent
    team passes a saddle on the way: 1.3 % above H* 140 steps after the arrival.)"""
    env = make_env(n_agents=8, arrival_schedule={60: [4, 5, 6, 7]}, max_cycles=300)
    run = rollout(env, make_controller("lloyd"), seed=3)
    h4 = optimal_cost(env.config.domain, env.config.density, 4).cost
    h8 = optimal_cost(env.config.domain, env.config.density, 8).cost
    assert run.alive[59].sum() == 4 and run.alive[60].sum() == 8
    assert run.cost[59] / h4 - 1 < 0.01
    assert run.cost[60] < run.cost[59]  # newcomers carve cells out of their neighbours'
    assert run.cost[-1] / h8 - 1 < 0.005


def test_arrivals__with_failures_in_the_same_step(make_env):
    env = make_env(arrival_schedule={2: [5]}, failure_schedule={2: [0]})
    env.reset(seed=1)
    env.step(zero_actions(env))
    obs, rew, term, trunc, infos = env.step(zero_actions(env))
    assert env.agents == ["agent_1", "agent_2", "agent_3", "agent_4", "agent_5"]
    assert term["agent_0"] and infos["agent_0"]["failed"] and rew["agent_0"] == 0.0
    assert not term["agent_5"] and not infos["agent_5"]["failed"]
    assert env.partition.n == 5


@pytest.mark.parametrize("reward", ["team", "local", "improvement", "difference"])
def test_arrivals__every_reward_is_finite_and_per_live_agent(reward, make_env):
    env = make_env(arrival_schedule={2: {"agent_5": (0.9, 0.1)}}, reward=reward)
    env.reset(seed=0)
    for _ in range(3):
        _, rew, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert set(rew) == set(env.agents)
        assert all(np.isfinite(v) for v in rew.values())


def test_arrivals__difference_reward_of_a_newcomer_is_zero(make_env):
    """The newcomer did not move, so undoing its move changes nothing."""
    env = make_env(arrival_schedule={1: {"agent_5": (0.9, 0.1)}}, reward="difference")
    env.reset(seed=0)
    _, rew, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert rew["agent_5"] == pytest.approx(0.0, abs=1e-12)


def test_arrivals__a_failed_step_leaves_the_team_unchanged(make_env):
    env = make_env(arrival_schedule={1: [5]})
    env.reset(seed=0)
    acts = zero_actions(env)
    acts["agent_0"] = np.array([np.nan, 0.0], dtype=np.float32)
    with pytest.raises(ValueError, match="not finite"):
        env.step(acts)
    assert env.agents == [f"agent_{i}" for i in range(5)]
    assert env.time == 0.0
    env.step(zero_actions(env))
    assert env.agents == [f"agent_{i}" for i in range(6)]


def test_arrivals__newcomers_start_with_an_empty_knowledge_map():
    env = voronoi_coverage_v0.parallel_env(
        scenario="lpac-small", arrival_schedule={2: [7]}, max_cycles=5
    )
    env.reset(seed=0)
    env.step(zero_actions(env))
    known_before = env.knowledge_maps.copy()
    env.step(zero_actions(env))
    maps = env.knowledge_maps
    assert maps.shape[0] == 8
    # agent_7 knows only its own footprint; the others keep what they knew
    assert maps[7].sum() > 0
    assert maps[7].sum() < maps[:7].sum(axis=(1, 2)).max() + 1
    np.testing.assert_array_equal(maps[:7] | known_before, maps[:7])


def test_arrivals__initial_positions_list_the_starting_team(make_env):
    env = make_env(n_agents=3, arrival_schedule={2: [1]})
    env.reset(options={"initial_positions": np.array([[0.2, 0.2], [0.8, 0.8]])})
    np.testing.assert_array_equal(env.positions, [[0.2, 0.2], [0.8, 0.8]])
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        env.reset(options={"initial_positions": np.full((3, 2), 0.5)})


@pytest.mark.parametrize(
    ("schedule", "match"),
    [
        ({0: [1]}, r"arrival_schedule key 0"),
        ({2: [7]}, r"agent index 7 in arrival_schedule is out of range"),
        ({2: ["agent_x"]}, r"unknown agent 'agent_x' in arrival_schedule"),
        ({2: [1], 3: [1]}, r"arrives twice"),
        ({2: [0, 1, 2, 3, 4, 5]}, r"at least one must start"),
        ({2: {"agent_1": (2.0, 0.5)}}, r"lies outside the domain"),
        ({2: {"agent_1": "here"}}, r"must be a position"),
        ({2: {"agent_1": (0.1, 0.2, 0.3)}}, r"must be a position"),
        ({2: 3.5}, r"arrival_schedule\[2\] must be"),
        ([1, 2], r"arrival_schedule must be a dict"),
    ],
)
def test_arrivals__bad_schedule_is_a_value_error(schedule, match, make_env):
    with pytest.raises(ValueError, match=match):
        make_env(arrival_schedule=schedule)


def test_arrivals__failing_before_arriving_is_rejected(make_env):
    with pytest.raises(ValueError, match="before or when it arrives"):
        make_env(arrival_schedule={5: [2]}, failure_schedule={3: [2]})


def test_arrivals__sb3_slot_comes_alive_when_its_agent_arrives(make_env):
    venv = SharedPolicyVecEnv([lambda: make_env(n_agents=3, arrival_schedule={2: [1]})])
    venv.seed(0)
    obs = venv.reset()
    assert venv.alive_mask.tolist() == [True, False, True]
    assert not obs[1].any()
    act = np.zeros((3, 2), dtype=np.float32)
    obs, rew, dones, infos = venv.step(act)
    assert venv.alive_mask.tolist() == [True, False, True] and not dones.any()
    obs, rew, dones, infos = venv.step(act)
    assert venv.alive_mask.tolist() == [True, True, True]
    assert dones.tolist() == [False, True, False]
    assert infos[1]["alive"] is False and not infos[1]["terminal_observation"].any()
    assert obs[1].any() and rew[1] == 0.0


@pytest.mark.parametrize(
    "change", [{"failure_schedule": {1: [0, 3]}}, {"arrival_schedule": {1: [7]}}]
)
def test_arrivals__reset_after_the_team_changed_size_under_sensed_knowledge(change):
    """The knowledge maps follow the team's size across episodes."""
    env = voronoi_coverage_v0.parallel_env(scenario="lpac-small", max_cycles=3, **change)
    for seed in (0, 1):
        env.reset(seed=seed)
        m0 = len(env.agents)
        assert env.knowledge_maps.shape[0] == m0
        env.step(zero_actions(env))
        assert env.knowledge_maps.shape[0] == len(env.agents) != m0
