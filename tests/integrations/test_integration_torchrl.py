"""TorchRL: PettingZooWrapper on the parallel env, TorchRL's own checker, a rollout whose
rewards are the env's, and a few hundred frames of PPO (make test-marl)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch not installed (make test-marl)")
pytest.importorskip("torchrl", reason="torchrl not installed (pip install coverage-env[torchrl])")

from tensordict.nn import TensorDictModule  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from coverage_env import voronoi_coverage_v0  # noqa: E402
from coverage_env.integrations.torchrl import GROUP, make_env  # noqa: E402

pytestmark = pytest.mark.integration

N = 4
KW = dict(scenario="uniform", n_agents=N, max_cycles=25)


def test_specs_and_rollout_match_the_env() -> None:
    env = make_env(seed=3, return_state=True, **KW)
    check_env_specs(env, seed=3)
    assert env.observation_spec[GROUP, "observation"].shape == (N, 87)
    assert env.full_action_spec[GROUP, "action"].shape == (N, 2)

    # A fixed open-loop action sequence through TorchRL and through the raw env, same seed.
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, size=(10, N, 2)).astype(np.float32)
    env.set_seed(7)  # TorchRL resets with seed 7 here; the next reset continues that stream
    td = env.reset()
    rewards = []
    for k in range(10):
        td[GROUP, "action"] = torch.as_tensor(acts[k])
        td = env.step(td)
        rewards.append(td["next", GROUP, "reward"].numpy().reshape(N))
        td = td["next"]
    raw = voronoi_coverage_v0.parallel_env(**KW)
    raw.reset(seed=7)
    raw.reset()
    for k in range(10):
        _, r, _, _, _ = raw.step({f"agent_{i}": acts[k, i] for i in range(N)})
        np.testing.assert_allclose(rewards[k], [r[f"agent_{i}"] for i in range(N)], rtol=1e-6)
    assert "state" in td.keys()

    roll = env.rollout(30, break_when_any_done=True)
    assert roll.batch_size[0] == 25  # truncated at max_cycles
    assert bool(roll["next", GROUP, "truncated"][-1].all())


def test_ppo_few_hundred_frames() -> None:
    from tensordict.nn import NormalParamExtractor
    from torch import nn

    try:
        from torchrl.collectors import Collector  # torchrl >= 0.13
    except ImportError:  # pragma: no cover - older torchrl
        from torchrl.collectors import SyncDataCollector as Collector
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(0)
    env = make_env(seed=0, **KW)
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    net = nn.Sequential(
        MultiAgentMLP(obs_dim, 4, n_agents=N, centralized=False, share_params=True, depth=2),
        NormalParamExtractor(),
    )
    policy_module = TensorDictModule(
        net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]
    )
    policy = ProbabilisticActor(
        policy_module,
        spec=env.full_action_spec[GROUP, "action"],
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
    )
    critic = TensorDictModule(
        MultiAgentMLP(obs_dim, 1, n_agents=N, centralized=True, share_params=True, depth=2),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "state_value")],
    )
    collector = Collector(env, policy, frames_per_batch=100, total_frames=300)
    loss = ClipPPOLoss(policy, critic, normalize_advantage=False)
    loss.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
        sample_log_prob=(GROUP, "action_log_prob"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    opt = torch.optim.Adam(loss.parameters(), 3e-4)
    before = [p.detach().clone() for p in policy.parameters()]
    frames = 0
    for batch in collector:
        # the env's done flags live at the root; PPO reads them per agent
        for key in ("done", "terminated"):
            batch.set(
                ("next", GROUP, key),
                batch.get(("next", key))
                .unsqueeze(-1)
                .expand(batch.get_item_shape(("next", GROUP, "reward"))),
            )
        frames += batch.numel()
        with torch.no_grad():
            loss.value_estimator(
                batch,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        for _ in range(2):
            out = loss(batch.reshape(-1))
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            assert torch.isfinite(total)
            opt.zero_grad()
            total.backward()
            opt.step()
    collector.shutdown()
    assert frames == 300
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters()))
