"""Rewards as plug-ins: a reward registered in this file only (each agent's share of the
team cost, H_i / H_V) is taken by name by the env and by the training command lines, and
gives what its closed form says."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import rewards, voronoi_coverage_v0
from coverage_env.rewards import (
    REWARDS,
    Reward,
    TeamReward,
    check_reward_kind,
    register_reward,
    reward_kinds,
    unregister_reward,
)

BUILT_IN = ("team", "local", "improvement", "difference")


class CostShare(Reward):
    """``H_i / H_V``: the share of the team cost in the agent's own cell (sums to 1)."""

    name = "toy"
    summary = "H_i / H_V, the agent's share of the team cost"
    per_agent = True

    def __call__(self, cost, cost_per_agent, total_mass, area, previous_cost, context=None):  # type: ignore[override]
        c = cost[..., None] if isinstance(cost, np.ndarray) and cost.ndim else cost
        return cost_per_agent / c


@pytest.fixture
def toy():
    reward = register_reward(CostShare())
    try:
        yield reward
    finally:
        unregister_reward(reward.name)


def test_the_registry_is_the_one_list_of_kinds() -> None:
    assert reward_kinds() == BUILT_IN == rewards.REWARD_KINDS
    assert all(REWARDS[k].name == k and REWARDS[k].summary for k in BUILT_IN)


def test_a_registered_reward_follows_in_every_reader(toy: Reward) -> None:
    assert reward_kinds() == (*BUILT_IN, "toy")
    assert rewards.REWARD_KINDS == (*BUILT_IN, "toy")  # read on access, not at import
    from coverage_env.rewards import REWARD_KINDS

    assert "toy" in REWARD_KINDS
    assert check_reward_kind("toy") == "toy"
    # the env's argument table names it
    from coverage_env.envs.args import argument_table

    assert '``"toy"``' in argument_table()


def test_unregistered_it_is_refused_again(toy: Reward) -> None:
    unregister_reward("toy")
    try:
        with pytest.raises(ValueError, match="unknown reward 'toy'"):
            check_reward_kind("toy")
        with pytest.raises(ValueError, match="unknown reward 'toy'"):
            voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=3, reward="toy")
    finally:
        register_reward(toy)  # the fixture removes it


def test_register_refuses_bad_rewards() -> None:
    with pytest.raises(ValueError, match="Reward instance"):
        register_reward(TeamReward)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="does not define __call__"):
        register_reward(Reward())

    class Taken(CostShare):
        name = "team"

    with pytest.raises(ValueError, match="'team' is taken by a TeamReward"):
        register_reward(Taken())

    class Nameless(CostShare):
        name = ""

    with pytest.raises(ValueError, match="needs a name"):
        register_reward(Nameless())
    with pytest.raises(ValueError, match="built-in reward"):
        unregister_reward("team")
    with pytest.raises(ValueError, match="no reward named 'nope'"):
        unregister_reward("nope")
    assert reward_kinds() == BUILT_IN


def _check_closed_form(env) -> None:
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(3):
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        _, rew, _, _, infos = env.step(actions)
        for a in env.agents:
            assert rew[a] == pytest.approx(infos[a]["cost_i"] / infos[a]["cost"], rel=1e-12)
        assert sum(rew.values()) == pytest.approx(1.0, rel=1e-12)  # the shares of H_V


def test_the_env_takes_it_by_name(toy: Reward) -> None:
    env = voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=5, reward="toy")
    assert env.config.reward_fn is toy
    _check_closed_form(env)


def test_the_training_command_line_takes_it(
    toy: Reward, capsys: pytest.CaptureFixture[str]
) -> None:
    from training import train_ppo
    from training.cli import check_env_kwargs, parse_args

    with pytest.raises(SystemExit) as ex:
        train_ppo.main(["--help"])
    assert ex.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    entry = text[text.index("--reward STR ") :]
    assert "toy (H_i / H_V, the agent's share of the team cost)" in entry

    argv = ["--reward", "toy", "--scenario", "uniform", "--n-agents", "4", "--max-cycles", "5"]
    args = parse_args(train_ppo.Args, argv)
    kwargs = train_ppo.env_kwargs_from_args(args)
    assert kwargs["reward"] == "toy" and check_env_kwargs(kwargs) == 4
    _check_closed_form(voronoi_coverage_v0.parallel_env(**kwargs))

    unregister_reward("toy")
    try:
        with pytest.raises(SystemExit) as ex:
            parse_args(train_ppo.Args, argv)
        assert ex.value.code == 2
        assert "invalid choice: 'toy'" in capsys.readouterr().err
    finally:
        register_reward(toy)


class RawCost(Reward):
    """``-H_V`` unscaled, shared by the team."""

    name = "toy_raw"
    summary = "-H_V, unscaled"

    def __call__(self, cost, cost_per_agent, total_mass, area, previous_cost, context=None):  # type: ignore[override]
        return -cost + 0.0


def test_the_centralized_twin_takes_shared_registered_rewards(toy: Reward) -> None:
    from coverage_env.centralized import CoverageCentralizedEnv

    with pytest.raises(ValueError, match=r"one the whole team shares .*got 'toy'"):
        CoverageCentralizedEnv(scenario="uniform", n_agents=3, reward="toy")
    register_reward(RawCost())
    try:
        env = CoverageCentralizedEnv(scenario="uniform", n_agents=3, reward="toy_raw")
        env.reset(seed=1)
        _, r, _, _, info = env.step(np.full(6, 0.3, dtype=np.float32))
        assert r == -info["cost"]
    finally:
        unregister_reward("toy_raw")
