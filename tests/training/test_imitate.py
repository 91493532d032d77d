"""Imitation of a scripted controller: labels, returns, and a clone that acts like Lloyd."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip(
    "torch",
    reason="torch not installed: the learning tests need the train extra (make setup installs it)",
)
pytest.importorskip(
    "stable_baselines3",
    reason="stable-baselines3 not installed: the learning tests need the train extra (make setup installs it)",
)

from baselines.controllers import Lloyd  # noqa: E402
from coverage_env import voronoi_coverage_v0  # noqa: E402
from coverage_env.observations import observation_layout  # noqa: E402
from training.imitate import (  # noqa: E402
    Args,
    _discounted,
    action_agreement,
    collect_episode,
    imitate,
    main,
    make_model,
)

KW = {"scenario": "uniform", "n_agents": 8, "include_mass_centroid": True, "max_cycles": 30}


def _lloyd_from_obs(obs: np.ndarray, env_kwargs: dict) -> np.ndarray:
    """Lloyd's action (k = 4) computed from the observation's centroid block alone:
    a = sat(k (C - p) / v_max) with C - p = D * obs[centroid]."""
    env = voronoi_coverage_v0.parallel_env(**env_kwargs)
    lay = observation_layout(env.config.observation)
    d = env.config.domain.diameter
    vmax = float(env.config.dynamics.action_scale[0])
    a = 4.0 * d * obs[:, lay["centroid"]].astype(np.float64) / vmax
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    return np.where(norm > 1, a / np.maximum(norm, 1e-300), a)


def test_expert_labels_are_lloyd_at_the_observed_state():
    data, stats = collect_episode(KW, Lloyd(), seed=123)
    assert len(data) == 8 * 30 and stats["steps"] == 30
    np.testing.assert_allclose(data.actions, _lloyd_from_obs(data.obs, KW), atol=2e-4)
    # the expert drove: the cost fell from the uniform start
    assert stats["final_cost"] < 0.5 * (1.0 / 8)  # well below a one-agent-sized cell cost


def test_dagger_rollout_executes_the_learner_and_labels_with_the_expert():
    model = make_model(Args(seed=0), KW)  # untrained: acts unlike Lloyd
    rng = np.random.default_rng(0)
    data, stats = collect_episode(
        KW, Lloyd(), seed=123, policy=model.policy, expert_prob=0.0, rng=rng
    )
    expert_data, expert_stats = collect_episode(KW, Lloyd(), seed=123)
    # same start, other actions executed: other states visited
    np.testing.assert_array_equal(data.obs[:8], expert_data.obs[:8])
    assert not np.allclose(data.obs[-8:], expert_data.obs[-8:])
    assert stats["final_cost"] > expert_stats["final_cost"]
    # every visited state still carries the expert's action for it
    np.testing.assert_allclose(data.actions, _lloyd_from_obs(data.obs, KW), atol=2e-4)
    assert stats["learner_actions"].shape == data.actions.shape
    with pytest.raises(ValueError, match="rng"):
        collect_episode(KW, Lloyd(), seed=1, policy=model.policy, expert_prob=0.5)


def test_discounted_returns_closed_form():
    r = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 0.0]])
    g = 0.5
    want = np.array([[1 + g * 2 + g * g * 3, g * 1], [2 + g * 3, 1.0], [3.0, 0.0]])
    np.testing.assert_allclose(_discounted(r, g), want)


def test_action_agreement_values():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(50, 2))
    assert action_agreement(t, t) == {"correlation": pytest.approx(1.0), "r2": 1.0, "mse": 0.0}
    neg = action_agreement(-t, t)
    assert neg["correlation"] == pytest.approx(-1.0) and neg["r2"] < -3.0
    with pytest.raises(ValueError, match="shape"):
        action_agreement(t[:3], t)


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    argv = [
        "--scenarios", "uniform", "--sizes", "8", "--episodes", "2", "--dagger-rounds", "1",
        "--epochs", "20", "--batch-size", "64", "--max-cycles", "30",
        "--validation-episodes", "1", "--seed", "3",
        "--out", str(tmp_path_factory.mktemp("imitate") / "clone"),
    ]  # fmt: skip
    return main(argv)


@pytest.mark.slow
def test_clone_acts_like_the_expert(clone):
    """A few hundred samples suffice for a clone whose actions, on a fresh episode where it
    alone acts, correlate with Lloyd's; an untrained policy of the same class does not."""
    cfg = json.loads((clone / "config.json").read_text())
    assert cfg["samples"] == 2 * 2 * 8 * 30  # 2 rounds x 2 episodes x 8 agents x 30 steps
    assert cfg["command"].startswith("python -m training.imitate --scenarios uniform")
    assert cfg["wall_time_s"] > 0 and cfg["env_kwargs"]["n_agents"] == 8
    (val,) = cfg["validation"]
    assert val["correlation"] > 0.8, val
    assert val["final_cost_learner"] < 1.25 * val["final_cost_expert"], val

    untrained = make_model(Args(seed=3), {**KW, "reward": "team"})
    rng = np.random.default_rng(0)
    d0, s0 = collect_episode(
        {**KW, "reward": "team"}, Lloyd(), val["seed"], policy=untrained.policy,
        expert_prob=0.0, rng=rng,
    )  # fmt: skip
    assert action_agreement(s0["learner_actions"], d0.actions)["correlation"] < 0.5


def test_clone_loads_as_ppo_and_keeps_learning(clone):
    from stable_baselines3 import PPO

    from coverage_env.wrappers.sb3_vector import make_vec_env

    venv = make_vec_env(1, **{**KW, "reward": "team"})
    model = PPO.load(clone / "model.zip", env=venv, device="cpu", n_steps=16, batch_size=64)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(16 * venv.num_envs)
    assert model.num_timesteps == 16 * venv.num_envs
    after = list(model.policy.parameters())
    assert any(not np.allclose(a.detach().numpy(), b.numpy()) for a, b in zip(after, before))
    venv.close()


def test_bad_arguments_are_named(tmp_path):
    bad = [
        ({"expert": "nope"}, "nope"),
        ({"sizes": "8,0"}, "--sizes"),
        ({"sizes": "8,x"}, "--sizes"),
        ({"beta": 1.5}, "--beta"),
        ({"loss": "l1"}, "--loss"),
        ({"env_kwargs": '{"n_agents": 4}'}, "n_agents"),
        ({"env_kwargs": "[1]"}, "JSON object"),
        ({"env_kwargs": '{"max_neighbors": -1}'}, "max_neighbors"),
        ({"epochs": 0}, "--epochs"),
        ({"embed_dim": 30}, "--heads"),
    ]
    for kw, msg in bad:
        with pytest.raises(ValueError, match=msg):
            imitate(Args(out=str(tmp_path / "x"), **kw))
        assert not (tmp_path / "x").exists()  # nothing created before the checks pass


def test_value_head_fitted_only_when_asked(tmp_path):
    from stable_baselines3 import PPO

    def critic(model):
        return np.concatenate(
            [p.detach().numpy().ravel() for p in model.policy.vf_features_extractor.parameters()]
            + [p.detach().numpy().ravel() for p in model.policy.value_net.parameters()]
        )

    fresh = make_model(Args(seed=5), {**KW, "reward": "team"})
    common = [
        "--scenarios", "uniform", "--sizes", "4", "--episodes", "1", "--dagger-rounds", "0",
        "--epochs", "2", "--max-cycles", "10", "--validation-episodes", "0", "--seed", "5",
    ]  # fmt: skip
    frozen = main([*common, "--value-coef", "0", "--out", str(tmp_path / "a")])
    fitted = main([*common, "--value-coef", "0.5", "--out", str(tmp_path / "b")])
    m0 = PPO.load(frozen / "model.zip", device="cpu")
    m1 = PPO.load(fitted / "model.zip", device="cpu")
    # equal up to the rounding of the orthogonal initialisation on another thread count
    np.testing.assert_allclose(critic(m0), critic(fresh), rtol=0, atol=1e-6)
    assert np.abs(critic(m1) - critic(fresh)).max() > 1e-3


@pytest.mark.parametrize("mode", ["maps", "dict", "maps_flat"])
def test_imitate__set_policy_rejects_non_flat_observations_by_name(mode):
    from training.imitate import Args, _check

    args = Args(scenarios="lpac-small", sizes="2", env_kwargs=json.dumps({"observation": mode}))
    with pytest.raises(ValueError, match=f"observation='{mode}'.*--policy lpac"):
        _check(args)
