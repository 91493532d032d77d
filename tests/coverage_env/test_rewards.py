"""Rewards: the difference reward is each agent's first-order share of the team's gain, on
the team reward's scale; the v1 observations do not change with the size of Q or n."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon, voronoi_coverage_v0, voronoi_coverage_v1
from coverage_env.vector import VectorCoverageEnv

ENV_DEFAULTS = {"scenario": "uniform"}


@pytest.mark.parametrize("scenario", ["uniform", "paper-fig1"])
def test_difference_rewards_sum_to_the_team_improvement_to_first_order(scenario, make_env):
    errs = []
    for dt in (0.02, 0.01, 0.005):
        diff = make_env(scenario=scenario, n_agents=6, dt=dt, reward="difference")
        imp = make_env(scenario=scenario, n_agents=6, dt=dt, reward="improvement")
        diff.reset(seed=2)
        imp.reset(seed=2)
        rng = np.random.default_rng(0)
        act = {a: rng.uniform(-1, 1, 2) for a in diff.agents}
        _, rd, *_ = diff.step(act)
        _, ri, *_ = imp.step(act)
        mean_d = np.mean(list(rd.values()))
        errs.append(abs(mean_d - ri["agent_0"]) / abs(ri["agent_0"]))
        assert len(set(rd.values())) == 6  # each agent its own credit
    # the relative gap vanishes with the step (the absolute one is of second order)
    assert errs[2] < errs[0] and errs[2] < 0.05


def test_difference_reward_credits_only_the_mover(make_env):
    env = make_env(n_agents=5, reward="difference")
    env.reset(seed=0)
    views = env.agent_views()
    act = {a: np.zeros(2) for a in env.agents}
    c = views["agent_2"].centroid - views["agent_2"].position
    act["agent_2"] = c / np.linalg.norm(c)
    _, r, *_ = env.step(act)
    assert r["agent_2"] > 0
    assert all(r[a] == 0.0 for a in env.agents if a != "agent_2")


def test_difference_reward_in_the_vector_env_matches_parallel_envs(make_env):
    venv = VectorCoverageEnv(num_envs=2, scenario="paper-fig1", n_agents=4, reward="difference")
    venv.reset(seed=5)
    act = np.random.default_rng(1).uniform(-1, 1, (2, 4, 2))
    _, rv, *_ = venv.step(act)
    for b in range(2):
        env = make_env(scenario="paper-fig1", n_agents=4, reward="difference")
        env.reset(seed=5 + b)
        _, r, *_ = env.step({a: act[b, i] for i, a in enumerate(env.agents)})
        np.testing.assert_array_equal(rv[b], [r[a] for a in env.possible_agents])


def _cvt_like(n, side, rng):
    """n points on a jittered grid of a square of this side."""
    k = int(np.sqrt(n))
    g = (np.arange(k) + 0.5) / k
    p = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)[:n]
    return side * (p + rng.uniform(-0.05, 0.05, p.shape) / k)


def test_v1_observations_do_not_change_with_the_size_of_q_or_the_team():
    """The same local layout (a jittered grid) seen by an interior agent: v1 gives the same
    cell and neighbour blocks for n = 16 and n = 64 and for Q scaled by 100; v0 does not."""
    rng = np.random.default_rng(0)
    out = {}
    for ver, mod in (("v0", voronoi_coverage_v0), ("v1", voronoi_coverage_v1)):
        for n, side in ((16, 1.0), (64, 2.0), (16, 100.0)):
            p = _cvt_like(n, side, np.random.default_rng(1))
            env = mod.parallel_env(
                scenario="uniform", n_agents=n, domain=ConvexPolygon.box(0, 0, side, side),
                initial_positions=p, patch_size=0,
            )  # fmt: skip
            obs, _ = env.reset(seed=0)
            lay = env._layout
            k = int(np.sqrt(n))
            i = (k // 2) * k + k // 2  # an interior agent
            o = obs[f"agent_{i}"]
            # lengths of the observed vectors (their order depends on ties in the grid)
            cell = np.linalg.norm(o[lay["cell"]].reshape(-1, 2)[o[lay["cell_mask"]] > 0], axis=1)
            nb = np.linalg.norm(
                o[lay["neighbors"]].reshape(-1, 2)[o[lay["neighbor_mask"]] > 0], axis=1
            )
            out[ver, n, side] = np.concatenate([np.sort(cell)[:4], np.sort(nb)[:4]])
    del rng
    np.testing.assert_allclose(out["v1", 16, 1.0], out["v1", 16, 100.0], atol=1e-6)
    np.testing.assert_allclose(out["v1", 16, 1.0], out["v1", 64, 2.0], atol=0.05)
    assert np.abs(out["v0", 16, 1.0] - out["v0", 64, 2.0]).max() > 0.05
    assert np.abs(out["v1", 16, 1.0]).max() > 0.1  # the blocks use their range


def test_v1_is_registered_and_passes_the_api_test():
    import pettingzoo
    from pettingzoo.test import parallel_api_test

    env = voronoi_coverage_v1.parallel_env(scenario="uniform", n_agents=4, max_cycles=10)
    assert str(env) == "voronoi_coverage_v1" and env.config.observation.length_scale > 0
    parallel_api_test(env, num_cycles=10)
    if hasattr(pettingzoo, "parallel_registry"):
        made = pettingzoo.make(
            "parallel", "coverage_env/voronoi_coverage-v1", scenario="uniform", n_agents=3
        )
        assert made.config.observation.length_scale == pytest.approx(3 * np.sqrt(1 / 3))
