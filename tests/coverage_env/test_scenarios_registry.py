"""Scenarios as plug-ins: a scenario registered in this file only (a uniform density on a
2 x 1 rectangle) runs by name through the parallel env, ``pettingzoo.make`` and
``baselines.rollout``, with its own defaults; registration checks its defaults' names."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon, densities, voronoi_coverage_v0
from coverage_env.scenarios import (
    SCENARIOS,
    Scenario,
    get_scenario,
    register_scenario,
    scenario_names,
    scenario_table,
    unregister_scenario,
)

TOY = Scenario(
    "toy-rectangle",
    "Uniform density on a 2 x 1 rectangle",
    lambda: ConvexPolygon.box(0.0, 0.0, 2.0, 1.0),
    densities.Uniform,
    {"n_agents": 2, "max_cycles": 60, "dt": 0.1, "max_speed": 1.0, "initial_positions": "uniform"},
)
START = np.array([[0.2, 0.3], [1.9, 0.8]])


@pytest.fixture
def toy():
    sc = register_scenario(TOY)
    try:
        yield sc
    finally:
        unregister_scenario(sc.name)


def test_a_registered_scenario_is_listed(toy: Scenario) -> None:
    assert scenario_names()[-1] == "toy-rectangle" and get_scenario("toy-rectangle") is toy
    row = scenario_table().splitlines()[-1]
    assert row == (
        "| `toy-rectangle` | Uniform density on a 2 x 1 rectangle | 2 | uniform | 60 | 0.1 | known |"
    )
    from coverage_env.envs.args import argument_table

    assert "``toy-rectangle``" in argument_table()  # the scenario argument's row


def test_the_env_takes_its_defaults(toy: Scenario) -> None:
    env = voronoi_coverage_v0.parallel_env(scenario="toy-rectangle")
    assert len(env.possible_agents) == 2 and env.max_cycles == 60 and env.config.dt == 0.1
    np.testing.assert_array_equal(env.config.domain.vertices, [[0, 0], [2, 0], [2, 1], [0, 1]])
    # explicit arguments still override the scenario's
    env3 = voronoi_coverage_v0.parallel_env(scenario="toy-rectangle", n_agents=3, max_cycles=4)
    assert len(env3.possible_agents) == 3 and env3.max_cycles == 4


@pytest.mark.parametrize("api", ["parallel", "aec"])
def test_pettingzoo_make_equals_the_direct_env(toy: Scenario, api: str) -> None:
    import pettingzoo

    if getattr(pettingzoo, "parallel_registry", None) is None:
        pytest.skip("pettingzoo < 1.27 has no registry")
    made = pettingzoo.make(api, "coverage_env/voronoi_coverage-v0", scenario="toy-rectangle")
    direct = voronoi_coverage_v0.parallel_env(scenario="toy-rectangle")
    base = made.unwrapped
    assert base.max_cycles == direct.max_cycles == 60
    assert base.possible_agents == direct.possible_agents
    made.reset(seed=4)
    direct.reset(seed=4)
    np.testing.assert_array_equal(base.positions, direct.positions)


def test_rollout_converges_to_the_closed_form(toy: Scenario) -> None:
    """Lloyd from one agent on each half ends at the centroids (0.5, 0.5) and (1.5, 0.5)
    of the two unit squares: H_V = 2 x (1/12 + 1/12) = 1/3."""
    from baselines import Lloyd, rollout

    env = voronoi_coverage_v0.parallel_env(scenario="toy-rectangle")
    r = rollout(env, Lloyd(), seed=0, options={"initial_positions": START})
    assert r.steps == 60  # the scenario's episode length
    np.testing.assert_allclose(r.positions[-1], [[0.5, 0.5], [1.5, 0.5]], atol=1e-6)
    assert r.final_cost == pytest.approx(1.0 / 3.0, rel=1e-6)
    assert np.all(np.diff(r.cost) <= 1e-12)  # Lloyd descends H_V


def test_register_checks_the_defaults_and_the_name() -> None:
    typo = Scenario("typo", "", TOY.make_domain, TOY.make_density, {"n_agent": 2})
    with pytest.raises(ValueError, match=r"scenario 'typo'.*n_agent=2.*did you mean 'n_agents'"):
        register_scenario(typo)
    own = Scenario("own", "", TOY.make_domain, TOY.make_density, {"scenario": "uniform"})
    with pytest.raises(ValueError, match="unknown argument scenario='uniform'"):
        register_scenario(own)
    with pytest.raises(ValueError, match="make_domain must be a zero-argument callable"):
        register_scenario(Scenario("nodomain", "", None, TOY.make_density))
    with pytest.raises(ValueError, match="must be a Scenario"):
        register_scenario({"name": "dict"})  # type: ignore[arg-type]
    taken = Scenario("uniform", "", TOY.make_domain, TOY.make_density)
    with pytest.raises(ValueError, match="'uniform' is taken"):
        register_scenario(taken)
    with pytest.raises(ValueError, match="built-in scenario"):
        unregister_scenario("uniform")
    with pytest.raises(ValueError, match="no scenario named 'typo'"):
        unregister_scenario("typo")
    assert "typo" not in SCENARIOS and "own" not in SCENARIOS


def test_unregistered_it_is_unknown_again(toy: Scenario) -> None:
    unregister_scenario(toy.name)
    try:
        with pytest.raises(ValueError, match="unknown scenario 'toy-rectangle'"):
            voronoi_coverage_v0.parallel_env(scenario="toy-rectangle")
    finally:
        register_scenario(toy)


def test_a_scenario_without_step_settings_gets_the_common_ones() -> None:
    """dt 0.1, max_speed 1.0 and max_cycles 200 (the values the argument table shows) where
    neither the scenario nor the call gives them."""
    bare = register_scenario(Scenario("bare", "", ConvexPolygon.unit_square, densities.Uniform))
    try:
        env = voronoi_coverage_v0.parallel_env(scenario="bare", n_agents=3)
        assert (env.config.dt, env.config.dynamics.max_speed, env.max_cycles) == (0.1, 1.0, 200)
        with pytest.raises(ValueError, match="n_agents must be an integer >= 1, got None"):
            voronoi_coverage_v0.parallel_env(scenario="bare")
    finally:
        unregister_scenario(bare.name)
