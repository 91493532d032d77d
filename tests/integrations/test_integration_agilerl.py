"""AgileRL: IPPO (one policy shared by the agent_* group) on vectorised parallel envs, trained
by AgileRL's own multi-agent on-policy loop (make test-agilerl: AgileRL pins pettingzoo < 1.27,
its own venv)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch not installed (make test-agilerl)")
pytest.importorskip(
    "agilerl", reason="agilerl not installed (make test-agilerl; it pins pettingzoo < 1.27)"
)

from coverage_env.integrations.agilerl import make_ippo, make_vec_env  # noqa: E402

pytestmark = pytest.mark.integration

N = 3
KW = dict(scenario="uniform", n_agents=N, max_cycles=20)


def test_vec_env_steps() -> None:
    env = make_vec_env(2, **KW)
    try:
        obs, info = env.reset(seed=0)
        assert obs["agent_0"].shape == (2, 87)
        act = {a: np.zeros((2, 2), dtype=np.float32) for a in env.agents}
        obs, rew, term, trunc, info = env.step(act)
        assert np.all(np.isfinite(rew["agent_1"])) and rew["agent_1"].shape == (2,)
    finally:
        env.close()


def test_ippo_trains_with_agilerl_loop() -> None:
    from agilerl.training.train_multi_agent_on_policy import train_multi_agent_on_policy

    torch.manual_seed(0)
    env = make_vec_env(2, **KW)
    try:
        agent = make_ippo(env, learn_step=64, batch_size=32, update_epochs=2)
        assert list(agent.actors.keys()) == ["agent"]  # agent_0..agent_2 share one policy
        before = [p.detach().clone() for p in agent.actors["agent"].parameters()]
        pop, fitness = train_multi_agent_on_policy(
            env,
            "coverage_env",
            "IPPO",
            [agent],
            max_steps=256,
            evo_steps=128,
            eval_steps=20,
            eval_loop=1,
            verbose=False,
        )
    finally:
        env.close()
    assert len(pop) == 1 and np.isfinite(np.asarray(fitness, dtype=float)).all()
    after = list(pop[0].actors["agent"].parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after))
    steps = pop[0].steps
    assert (steps[-1] if isinstance(steps, list) else steps) >= 256
