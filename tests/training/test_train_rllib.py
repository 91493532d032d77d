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


def _tiny_checkpoint(tmp_path, name="tiny"):
    from training.train_rllib import Args, train

    args = Args(
        n_agents=3,
        max_cycles=10,
        iterations=1,
        train_batch_size=60,
        minibatch_size=30,
        num_epochs=1,
        hidden="16,16",
        runs_dir=str(tmp_path),
        run_name=name,
        num_cpus=2,
        checkpoint=True,
    )
    return train(args)


def test_evaluate__scores_an_rllib_checkpoint_beside_the_controllers(tmp_path):
    import torch

    from training.evaluate import Args as EvalArgs
    from training.evaluate import evaluate_policy, format_table
    from training.rllib_policy import RLlibPolicy

    run_dir = _tiny_checkpoint(tmp_path)
    fast = dict(seeds=2, max_cycles=6, optimal_starts=2, progress=False, plot=False)
    res = evaluate_policy(EvalArgs(model=str(run_dir / "checkpoint"), **fast))
    assert res["models"][0]["kind"] == "rllib" and res["label"] == "rllib:tiny"
    rows = {r["policy"]: r for r in res["summary"]}
    assert list(rows) == ["rllib:tiny", "lloyd", "pcenter", "random"]
    assert res["n_agents"] == 3 and res["trained_n_agents"] == 3
    h_star, h_random = res["H_star"], rows["random"]["final_H_V_mean"]
    for name, row in rows.items():
        finals = [r["final_cost"] for r in res["runs"] if r["policy"] == name]
        assert row["final_H_V_mean"] == pytest.approx(np.mean(finals), rel=1e-12)
        assert row["gap"] == pytest.approx((np.mean(finals) - h_star) / h_star, rel=1e-12)
        assert row["S"] == pytest.approx(
            (h_random - np.mean(finals)) / (h_random - h_star), rel=1e-9, abs=1e-12
        )
    table = format_table(res)
    row = rows["rllib:tiny"]
    assert f"| rllib:tiny | {row['final_H_V_mean']:.5g} " in table
    assert f"| {row['gap_pct']:.2f} % | {row['S']:.4f} |" in table
    # the run folder and --rllib-checkpoint name the same policy: the same episodes
    again = evaluate_policy(
        EvalArgs(rllib_checkpoint=str(run_dir), out=str(tmp_path / "o"), **fast)
    )
    assert again["summary"][0]["final_H_V_mean"] == row["final_H_V_mean"]
    # deterministic actions: the Gaussian's mean (first half of the distribution inputs)
    pol = RLlibPolicy(run_dir)
    assert pol.api_stack == "new" and pol.policy_id == "shared"
    obs = np.random.default_rng(0).normal(size=(5, *pol.observation_space.shape))
    obs = obs.astype(np.float32)
    with torch.no_grad():
        logits = pol._module.forward_inference({"obs": torch.from_numpy(obs)})
    mean = logits["action_dist_inputs"].numpy()[:, :2]
    np.testing.assert_allclose(pol.predict(obs)[0], np.clip(mean, -1, 1), rtol=1e-6)
    with pytest.raises(ValueError, match="deterministic"):
        pol.predict(obs, deterministic=False)
    with pytest.raises(ValueError, match="observations of shape"):
        pol.predict(obs[:, :-1])


def test_rllib_policy__loads_an_old_api_stack_checkpoint(tmp_path):
    import ray

    from training.rllib_policy import RLlibPolicy
    from training.train_rllib import Args, build_config

    args = Args(n_agents=3, max_cycles=10, train_batch_size=60, minibatch_size=30, num_epochs=1)
    config = build_config(args).api_stack(
        enable_rl_module_and_learner=False, enable_env_runner_and_connector_v2=False
    )
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        algo = config.training(model={"fcnet_hiddens": [16, 16]}).build_algo()
        algo.train()
        algo.save(checkpoint_dir=str(tmp_path / "checkpoint"))
        obs = np.random.default_rng(1).normal(size=(4, 87)).astype(np.float32)
        expect = algo.get_policy("shared").compute_actions(obs, explore=False)[0]
        algo.stop()
    finally:
        ray.shutdown()
    pol = RLlibPolicy(tmp_path)
    assert pol.api_stack == "old" and pol.observation_space.shape == (87,)
    np.testing.assert_allclose(pol.predict(obs)[0], np.clip(expect, -1, 1), rtol=1e-6)
