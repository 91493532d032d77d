"""Ray RLlib path: the MultiAgentEnv adapter and one PPO training iteration.

``ray[rllib]`` pins gymnasium 1.2.2, so these tests run in a separate environment that has
it (``pip install 'ray[rllib]==2.60.*' torch==2.13.0 -e .``); elsewhere they are skipped.
"""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

pytestmark = pytest.mark.rllib

try:  # a clear reason instead of a bare ImportError
    import ray  # noqa: F401
    from ray.rllib.env.multi_agent_env import MultiAgentEnv  # noqa: F401
except ImportError:
    pytest.skip(
        "ray[rllib] is not installed (it pins gymnasium==1.2.2: use a separate venv with "
        "pip install 'ray[rllib]==2.60.*' torch==2.13.0 -e .)",
        allow_module_level=True,
    )

os.environ.setdefault("RAY_AUTH_MODE", "disabled")

from coverage_env import voronoi_coverage_v0  # noqa: E402
from coverage_env.wrappers.rllib import RLlibParallelEnv  # noqa: E402


def test_rllib_parallel_env__spaces_order_and_episode_end_flags():
    env = RLlibParallelEnv(voronoi_coverage_v0.parallel_env(n_agents=3, max_cycles=4))
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    assert set(env.observation_spaces) == set(env.possible_agents)
    obs, infos = env.reset(seed=0)
    assert list(obs) == env.possible_agents and set(infos) <= set(obs)
    for a, o in obs.items():
        assert env.observation_spaces[a].contains(o)
    for t in range(1, 5):
        obs, rew, term, trunc, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        assert set(rew) == set(env.possible_agents)
        assert term["__all__"] is False
        assert trunc["__all__"] is (t == 4)
    assert env.agents == []


def test_rllib_parallel_env__failed_agent_leaves_and_all_failed_terminates():
    par = voronoi_coverage_v0.parallel_env(
        n_agents=2, max_cycles=10, failure_schedule={2: ["agent_0"], 3: ["agent_1"]}
    )
    env = RLlibParallelEnv(par)
    env.reset(seed=1)
    env.step({a: np.zeros(2, np.float32) for a in env.agents})
    _, _, term, trunc, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert term["agent_0"] is True and env.agents == ["agent_1"]
    assert term["__all__"] is False and trunc["__all__"] is False
    _, _, term, trunc, _ = env.step({"agent_1": np.zeros(2, np.float32)})
    assert term["__all__"] is True and trunc["__all__"] is False and env.agents == []


def test_rllib_parallel_env__rejects_env_without_agents():
    class Empty:
        possible_agents: list[str] = []

    with pytest.raises(ValueError, match="no possible_agents"):
        RLlibParallelEnv(Empty())


def test_train_rllib__one_iteration_of_shared_ppo(tmp_path):
    from training.train_rllib import Args, train

    args = Args(
        n_agents=4,
        max_cycles=25,
        iterations=1,
        train_batch_size=200,
        minibatch_size=100,
        num_epochs=1,
        runs_dir=str(tmp_path),
        num_cpus=2,
    )
    run_dir = train(args)
    rows = list(csv.DictReader((run_dir / "progress.csv").open()))
    assert len(rows) == 1
    row = rows[0]
    assert int(row["env_steps"]) >= 200
    assert int(row["agent_steps"]) == 4 * int(row["env_steps"])  # every agent is sampled
    assert float(row["agent_return_mean"]) < 0  # team reward is a negative cost
    assert float(row["final_H_V"]) > 0
