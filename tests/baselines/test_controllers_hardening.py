"""Hardening round 3 (issue 27): the controllers under hostile inputs (tracking near a
singular I - dC/dP, bad gains and term counts, weights they do not model)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import make_controller, rollout
from baselines.controllers import ExactTracking
from baselines.optimal import lloyd_fixed_point
from coverage_env.scenarios import get_scenario

ENV_DEFAULTS = {"scenario": "uniform"}


# -- 9. exact tracking where I - dC/dP is nearly singular --------------------------------
def test_exact_tracking_is_damped_where_i_minus_dc_dp_is_nearly_singular(make_env):
    """The circular moving target, 8 agents, dt 0.01, no saturation, centroidal start
    (this start makes I - dC/dP nearly singular along the way): the damped law stays well
    below law (6); undamped (min_singular_value=0) it was worse than law (6)."""
    sc = get_scenario("moving-target")
    dom = sc.make_domain()
    start = dom.sample_uniform(np.random.default_rng(6), 8)
    p0 = lloyd_fixed_point(start, dom, sc.make_density(), tol=1e-12, max_iter=5000)
    h2 = {}
    for key, ctrl in (
        ("law6", make_controller("tracking")),
        ("exact", ExactTracking()),
        ("undamped", ExactTracking(min_singular_value=0.0)),
    ):
        env = make_env(
            scenario="moving-target", n_agents=8, initial_positions=p0, dt=0.01,
            max_speed=1e4, max_cycles=500, integration_tol=1e-6,
        )  # fmt: skip
        r = rollout(env, ctrl, seed=0)
        h2[key] = float((r.cost - r.cost_lower_bound).max())
    assert h2["exact"] < 0.1 * h2["law6"]  # measured 1.7e-7 vs 8.7e-4
    assert h2["undamped"] > h2["law6"]  # measured 9.8e-3


def test_exact_tracking_min_singular_value_is_checked():
    for bad in (-1.0, float("nan"), "0.1", True):
        with pytest.raises(ValueError, match="min_singular_value"):
            ExactTracking(min_singular_value=bad)


# -- 17. gains and term counts that are not numbers --------------------------------------
@pytest.mark.parametrize("name", ["lloyd", "pcenter", "tracking", "gradient", "exact_tracking"])
@pytest.mark.parametrize("k", ["1", True, np.True_, None, [1.0]])
def test_a_gain_that_is_not_a_number_is_refused(name, k):
    with pytest.raises(ValueError, match=r"k must be a positive number, got"):
        make_controller(name, k=k)


def test_numpy_gains_are_accepted():
    assert make_controller("lloyd", k=np.float32(2.0)).k == 2.0
    assert make_controller("lloyd", k=np.int64(3)).k == 3.0


def test_distributed_tracking_terms_are_bounded():
    from baselines.controllers import DistributedTracking

    with pytest.raises(ValueError, match=r"terms must be an integer in \[1, 1024\], got 1000000"):
        DistributedTracking(terms=10**6)
    assert DistributedTracking(terms=1024).terms == 1024


# -- 18. the whole-team laws on an env with power weights --------------------------------
@pytest.mark.parametrize("name", ["gradient", "exact_tracking", "distributed_tracking"])
def test_whole_team_laws_follow_the_power_centroids_of_a_weighted_env(name, make_env):
    """They converge to the centroids of the env's power cells (before: to the Voronoi
    centroids, ignoring the weights), also after a failure changes the team."""
    w = np.linspace(-0.02, 0.03, 6)
    env = make_env(n_agents=6, weights=w, max_cycles=200, failure_schedule={40: [2]})
    r = rollout(env, make_controller(name), seed=0)
    assert np.abs(r.positions[-1] - r.centroids[-1]).max() < 1e-6


def test_gradient_with_another_exponent_refuses_a_weighted_env(make_env):
    from baselines.controllers import Gradient

    env = make_env(n_agents=4, weights=np.zeros(4))
    with pytest.raises(ValueError, match=r"alpha=4.*f = d\^2 only"):
        Gradient(alpha=4.0).bind(env)
