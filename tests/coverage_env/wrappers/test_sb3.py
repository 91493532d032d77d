"""Conformance of the SB3 parameter-sharing bridge (coverage_env.wrappers.sb3).

The bridge is checked against a tiny PettingZoo ParallelEnv defined here, whose every
transition is known in closed form, and then against the real coverage env.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

pytest.importorskip(
    "stable_baselines3", reason="the SB3 bridges need stable-baselines3 (the train extra)"
)

from coverage_env.wrappers.sb3 import SharedPolicyVecEnv  # noqa: E402


class PointsEnv(ParallelEnv):
    """n points in the plane; action a moves a point by 0.1 a; reward -|p|^2 per agent.

    ``fail_at`` maps an agent to the step (1-based) at which it terminates (fails) while the
    rest of the team goes on. Truncation of every agent at ``max_cycles``. Stepping a dead
    agent raises, so the tests see whether the bridge sends actions for dead slots.
    """

    metadata = {"name": "points_v0", "render_modes": []}

    def __init__(self, n_agents: int = 3, max_cycles: int = 5, fail_at: dict | None = None):
        self.possible_agents = [f"agent_{k}" for k in range(n_agents)]
        self.max_cycles = max_cycles
        self.fail_at = dict(fail_at or {})
        self.render_mode = None
        self._obs_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.np_random = np.random.default_rng()
        self.received: list[dict] = []

    def observation_space(self, agent):  # the same object on every call
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    def _obs(self):
        return {a: self.pos[a].astype(np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.pos = {a: self.np_random.uniform(-1, 1, 2) for a in self.agents}
        self.t = 0
        return self._obs(), {a: {"t": 0} for a in self.agents}

    def step(self, actions):
        for a in actions:
            if a not in self.agents:
                raise KeyError(f"action for dead agent {a}")
        self.received.append({a: np.array(v) for a, v in actions.items()})
        self.t += 1
        for a in self.agents:
            self.pos[a] = self.pos[a] + 0.1 * np.clip(actions[a], -1, 1)
        obs = self._obs()
        rew = {a: -float(self.pos[a] @ self.pos[a]) for a in self.agents}
        term = {a: self.fail_at.get(a) == self.t for a in self.agents}
        trunc = {a: self.t >= self.max_cycles for a in self.agents}
        infos = {a: {"t": self.t} for a in self.agents}
        self.agents = [a for a in self.agents if not (term[a] or trunc[a])]
        return obs, rew, term, trunc, infos


def _vec(n_copies=2, **kw):
    return SharedPolicyVecEnv([lambda: PointsEnv(**kw)] * n_copies)


def test_shared_policy_vec_env__shapes_and_slot_order():
    venv = _vec(n_copies=2, n_agents=3)
    assert venv.num_envs == 6
    assert venv.slot_agents[4] == (1, "agent_1")
    obs = venv.reset()
    assert obs.shape == (6, 2) and obs.dtype == np.float32
    obs, rew, done, infos = venv.step(np.zeros((6, 2), np.float32))
    assert obs.shape == (6, 2) and rew.shape == (6,) and done.shape == (6,)
    assert len(infos) == 6 and all(info["alive"] for info in infos)
    assert infos[0]["t"] == 1  # per-agent infos passed through


def test_shared_policy_vec_env__matches_independent_envs_and_auto_resets():
    max_cycles = 4
    venv = _vec(n_copies=2, n_agents=2, max_cycles=max_cycles)
    venv.seed(11)
    obs = venv.reset()
    refs = [PointsEnv(n_agents=2, max_cycles=max_cycles) for _ in range(2)]
    ref_obs = [r.reset(seed=11 + c)[0] for c, r in enumerate(refs)]
    np.testing.assert_array_equal(obs[0], ref_obs[0]["agent_0"])
    np.testing.assert_array_equal(obs[3], ref_obs[1]["agent_1"])
    rng = np.random.default_rng(0)
    for t in range(1, max_cycles + 1):
        actions = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        obs, rew, done, infos = venv.step(actions)
        for c, ref in enumerate(refs):
            ro, rr, _, _, _ = ref.step({f"agent_{k}": actions[2 * c + k] for k in range(2)})
            for k in range(2):
                i = 2 * c + k
                assert rew[i] == pytest.approx(rr[f"agent_{k}"], rel=1e-6)
                if t < max_cycles:
                    assert not done[i]
                    np.testing.assert_array_equal(obs[i], ro[f"agent_{k}"])
                else:
                    assert done[i]
                    assert infos[i]["TimeLimit.truncated"] is True
                    np.testing.assert_array_equal(
                        infos[i]["terminal_observation"], ro[f"agent_{k}"]
                    )
                    assert infos[i]["episode"]["l"] == max_cycles
    # Auto-reset: the returned obs are the next episode's (reset without a new seed).
    for c, ref in enumerate(refs):
        ro, _ = ref.reset()
        np.testing.assert_array_equal(obs[2 * c], ro["agent_0"])
        np.testing.assert_array_equal(obs[2 * c + 1], ro["agent_1"])


def test_shared_policy_vec_env__episode_return_is_sum_of_rewards():
    venv = _vec(n_copies=1, n_agents=2, max_cycles=6)
    venv.seed(0)
    venv.reset()
    total = np.zeros(2)
    for _ in range(6):
        _, rew, done, infos = venv.step(np.full((2, 2), 0.5, np.float32))
        total += rew
    assert done.all()
    for i in range(2):
        assert infos[i]["episode"]["r"] == pytest.approx(total[i], rel=1e-6)


def test_shared_policy_vec_env__dead_agent_slot_is_zeroed_and_masked():
    venv = _vec(n_copies=2, n_agents=3, max_cycles=6, fail_at={"agent_1": 2})
    venv.seed(5)
    venv.reset()
    assert venv.alive_mask.all()
    act = np.full((6, 2), 0.3, np.float32)
    venv.step(act)
    obs, rew, done, infos = venv.step(act)  # step 2: agent_1 of both copies fails
    for i in (1, 4):
        assert done[i] and infos[i]["TimeLimit.truncated"] is False
        assert np.any(infos[i]["terminal_observation"] != 0)
        assert infos[i]["episode"]["l"] == 2
        np.testing.assert_array_equal(obs[i], 0.0)
    assert not done[[0, 2, 3, 5]].any()
    np.testing.assert_array_equal(venv.alive_mask, [True, False, True, True, False, True])
    for _ in range(3):  # steps 3..5: dead slots stay zero, reward 0, not done
        obs, rew, done, infos = venv.step(act)  # the env raises if a dead agent gets an action
        for i in (1, 4):
            assert not done[i] and rew[i] == 0.0 and infos[i]["alive"] is False
            np.testing.assert_array_equal(obs[i], 0.0)
    assert all("agent_1" not in a for a in venv.envs[0].received[2:])
    assert venv.dead_fraction == pytest.approx((2 * 3) / (6 * 5))
    obs, rew, done, infos = venv.step(act)  # step 6: truncation, copies reset
    assert done.all()
    for i in (1, 4):
        assert "episode" not in infos[i] and infos[i]["TimeLimit.truncated"] is False
        np.testing.assert_array_equal(infos[i]["terminal_observation"], 0.0)
    assert infos[0]["TimeLimit.truncated"] is True
    assert venv.alive_mask.all() and np.all(obs[[1, 4]] != 0)


def test_shared_policy_vec_env__failure_at_last_step_is_termination():
    venv = _vec(n_copies=1, n_agents=2, max_cycles=3, fail_at={"agent_0": 3})
    venv.seed(1)
    venv.reset()
    for _ in range(3):
        _, _, done, infos = venv.step(np.zeros((2, 2), np.float32))
    assert done.all()
    assert infos[0]["TimeLimit.truncated"] is False  # terminated and truncated: no bootstrap
    assert infos[1]["TimeLimit.truncated"] is True


def test_shared_policy_vec_env__seed_gives_identical_rollouts():
    def rollout(seed):
        venv = _vec(n_copies=2, n_agents=2, max_cycles=3)
        venv.seed(seed)
        out = [venv.reset()]
        for _ in range(7):  # crosses two auto-resets
            out.append(venv.step(np.full((4, 2), 0.2, np.float32))[0])
        return np.stack(out)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_shared_policy_vec_env__rejects_bad_input():
    with pytest.raises(ValueError, match="empty"):
        SharedPolicyVecEnv([])
    venv = _vec(n_copies=1, n_agents=2)
    venv.reset()
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        venv.step(np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError, match="-1"):
        venv.seed(-1)
    with pytest.raises(ValueError, match="slot index 9"):
        venv.get_attr("max_cycles", indices=[9])
    with pytest.raises(ValueError, match="options has 3"):
        venv.set_options([{}, {}, {}])

    class Mixed(PointsEnv):
        def action_space(self, agent):
            if agent == "agent_1":
                return spaces.Box(-2.0, 2.0, (2,), np.float32)
            return self._act_space

    with pytest.raises(ValueError, match="agent_1"):
        SharedPolicyVecEnv([Mixed])


def test_shared_policy_vec_env__attribute_access_per_copy():
    venv = _vec(n_copies=2, n_agents=2, max_cycles=7)
    assert venv.get_attr("max_cycles") == [7, 7, 7, 7]
    venv.set_attr("max_cycles", 9, indices=[2, 3])
    assert venv.get_attr("max_cycles") == [7, 7, 9, 9]
    calls = venv.env_method("observation_space", "agent_0", indices=[0, 1])
    assert len(calls) == 2 and calls[0] is venv.observation_space
    assert venv.env_is_wrapped(object) == [False] * 4


@pytest.mark.slow
def test_shared_policy_vec_env__ppo_same_seed_same_result():
    from stable_baselines3 import PPO

    def train(seed):
        venv = _vec(n_copies=2, n_agents=2, max_cycles=8, fail_at={"agent_1": 5})
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=2, seed=seed)
        model.learn(256)
        return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])

    a, b = train(7), train(7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, train(8))


def test_shared_policy_vec_env__real_env_with_failures_matches_the_parallel_env(make_env):
    from coverage_env import voronoi_coverage_v0

    kw = dict(scenario="paper-fig1", n_agents=4, max_cycles=6, failure_schedule={3: ["agent_2"]})
    venv = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**kw)])
    ref = make_env(**kw)
    assert venv.observation_space is ref.observation_space("agent_0") or (
        venv.observation_space == ref.observation_space("agent_0")
    )
    venv.seed(2)
    obs = venv.reset()
    ref_obs, _ = ref.reset(seed=2)
    np.testing.assert_array_equal(obs, np.stack([ref_obs[a] for a in ref.possible_agents]))
    rng = np.random.default_rng(1)
    for t in range(1, 7):
        act = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        obs, rew, done, infos = venv.step(act)
        live = list(ref.agents)
        ref_obs, ref_rew, ref_term, _, _ = ref.step(
            {a: act[ref.possible_agents.index(a)] for a in live}
        )
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
        for k, a in enumerate(ref.possible_agents):
            if a in live:
                assert rew[k] == pytest.approx(ref_rew[a], rel=1e-6)
                if not done[k]:
                    np.testing.assert_array_equal(obs[k], ref_obs[a])
            else:
                assert rew[k] == 0.0 and not infos[k]["alive"]
                if t < 6:  # at t = 6 the copy has been reset: new episode's observation
                    np.testing.assert_array_equal(obs[k], 0.0)
        if t == 3:
            assert done[2] and infos[2]["TimeLimit.truncated"] is False
            assert not done[[0, 1, 3]].any()
    assert done.all() and venv.alive_mask.all()
