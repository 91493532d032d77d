"""training.score: a policy that is Lloyd scores as Lloyd; S and the goal follow their formulas."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "stable_baselines3",
    reason="stable-baselines3 not installed: the learning tests need the train extra (make setup installs it)",
)

from coverage_env import voronoi_coverage_v0  # noqa: E402
from coverage_env.observations import observation_layout  # noqa: E402
from training.score import format_score_table, goal_met, score_policy  # noqa: E402

BASE = {"include_mass_centroid": True, "max_cycles": 15}


class LloydFromObservation:
    """An SB3-like model whose deterministic action is Lloyd's (k = 4), computed from the
    observation's centroid block alone."""

    def __init__(self, env_kwargs):
        env = voronoi_coverage_v0.parallel_env(**env_kwargs)
        self.observation_space = env.observation_space(env.possible_agents[0])
        self.lay = observation_layout(env.config.observation)
        self.gain = 4.0 * env.config.domain.diameter / float(env.config.dynamics.action_scale[0])

    def predict(self, obs, deterministic=True):
        a = self.gain * obs[:, self.lay["centroid"]].astype(np.float64)
        norm = np.linalg.norm(a, axis=1, keepdims=True)
        return np.where(norm > 1, a / np.maximum(norm, 1e-300), a), None


def test_goal_formula():
    assert goal_met(1.9, 0.5) and not goal_met(2.1, 0.5)  # 2 % floor
    assert goal_met(5.9, 3.0) and not goal_met(6.1, 3.0)  # twice Lloyd's gap


def test_a_policy_equal_to_lloyd_scores_as_lloyd():
    model = LloydFromObservation({**BASE, "scenario": "uniform", "n_agents": 6})
    res = score_policy(model, BASE, ["uniform"], [6], seeds=[0, 1], optimal_starts=2, label="clone")
    rows = {r["policy"]: r for r in res["rows"]}
    assert set(rows) == {"clone", "lloyd", "random"}
    # float32 observations: the same trajectories up to rounding
    assert rows["clone"]["final_H_V_mean"] == pytest.approx(
        rows["lloyd"]["final_H_V_mean"], rel=1e-4
    )
    h_star = res["H_star"]["uniform/n6"]
    for r in rows.values():
        assert r["gap_pct"] == pytest.approx(100 * (r["final_H_V_mean"] / h_star - 1))
    h_rand = rows["random"]["final_H_V_mean"]
    assert rows["random"]["S"] == pytest.approx(0.0)
    s = (h_rand - rows["lloyd"]["final_H_V_mean"]) / (h_rand - h_star)
    assert rows["lloyd"]["S"] == pytest.approx(s)
    assert rows["clone"]["goal_met"] is True
    table = format_score_table(res)
    assert "| uniform | 6 |" in table and table.strip().endswith("yes |")
    assert len(res["runs"]) == 3 * 2


def test_bad_inputs_are_named():
    model = LloydFromObservation({**BASE, "scenario": "uniform", "n_agents": 6})
    with pytest.raises(ValueError, match="random"):
        score_policy(model, BASE, ["uniform"], [6], controllers=("lloyd",))
    with pytest.raises(ValueError, match="n_agents"):
        score_policy(model, BASE, ["uniform"], [6], env_overrides={"n_agents": 3})
    with pytest.raises(ValueError, match="shape"):
        score_policy(model, {"max_cycles": 5}, ["uniform"], [6])
    with pytest.raises(ValueError, match="nope"):
        score_policy(model, BASE, ["nope"], [6])
