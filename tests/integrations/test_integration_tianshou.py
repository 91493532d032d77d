"""Tianshou: its PettingZooEnv on the AEC env and one PPO shared by every agent, trained for
a few hundred env steps (make test-marl)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch not installed (make test-marl)")
pytest.importorskip(
    "tianshou", reason="tianshou not installed (pip install coverage-env[tianshou])"
)

from coverage_env.integrations.tianshou import make_env, make_shared_ppo  # noqa: E402

pytestmark = pytest.mark.integration

N = 3
KW = dict(scenario="uniform", n_agents=N, max_cycles=20)


def test_wrapper_steps_agents_in_turn() -> None:
    env = make_env(**KW)
    obs, _ = env.reset(seed=0)
    assert obs["agent_id"] == "agent_0" and obs["obs"].shape == (87,)
    assert list(obs["mask"]) == [True, True]
    seen = []
    for _ in range(2 * N):
        seen.append(obs["agent_id"])
        obs, rew, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
        assert len(rew) == N and np.all(np.isfinite(rew))
    assert seen == [f"agent_{i % N}" for i in range(2 * N)]


def test_failures_refused() -> None:
    with pytest.raises(ValueError, match="failure"):
        make_env(failure_prob=0.1, **KW)


def test_shared_ppo_trains() -> None:
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.trainer import OnPolicyTrainerParams

    torch.manual_seed(0)
    env = make_env(**KW)
    algo, ppo = make_shared_ppo(env, hidden_sizes=(32, 32))
    assert all(algo.get_algorithm(a) is ppo for a in env.agents)  # one policy for all
    envs = DummyVectorEnv([lambda: make_env(**KW) for _ in range(2)])
    envs.seed(0)
    collector = Collector(algo, envs, VectorReplayBuffer(400, len(envs)))
    before = [p.detach().clone() for p in ppo.policy.parameters()]
    stats = algo.run_training(
        OnPolicyTrainerParams(
            training_collector=collector,
            max_epochs=1,
            epoch_num_steps=240,
            collection_step_num_env_steps=120,
            batch_size=60,
            update_step_num_repetitions=2,
            test_step_num_episodes=0,
            test_in_training=False,
            verbose=False,
            show_progress=False,
        )
    )
    assert stats.update_step > 0  # gradient steps were taken
    assert any(not torch.equal(a, b) for a, b in zip(before, ppo.policy.parameters()))
    assert all(torch.isfinite(p).all() for p in ppo.policy.parameters())
