"""The rollout harness on the real env: shapes, determinism, failures, validation."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import (
    CONTROLLERS,
    Lloyd,
    RandomController,
    SecondOrderPD,
    Unicycle,
    ZeroController,
    make_controller,
    rollout,
)
from coverage_env.geometry import partition
from coverage_env.scenarios import get_scenario, scenario_names

ENV_DEFAULTS = dict(scenario="paper-fig1", n_agents=6, max_cycles=40)


def test_rollout__shapes_and_initial_state_match_the_env(make_env):
    env = make_env()
    r = rollout(env, Lloyd(), seed=3)
    T, n = 40, 6
    assert r.steps == T
    assert r.cost.shape == r.covering_radius.shape == r.times.shape == (T + 1,)
    assert r.positions.shape == r.centroids.shape == r.velocities.shape == (T + 1, n, 2)
    assert r.actions.shape == r.commands.shape == (T, n, 2) and r.rewards.shape == (T, n)
    assert r.alive.all()
    env2 = make_env()
    _, infos = env2.reset(seed=3)
    assert r.cost[0] == infos["agent_0"]["cost"]
    np.testing.assert_allclose(r.times, np.arange(T + 1) * env.config.dt)
    assert np.all(r.cost >= r.cost_lower_bound - 1e-12)
    for arr in (r.cost, r.positions, r.actions, r.rewards, r.velocities):
        assert np.all(np.isfinite(arr))


def test_rollout__same_seed_gives_identical_series(make_env):
    a = rollout(make_env(), RandomController(seed=0), seed=5)
    b = rollout(make_env(), RandomController(seed=99), seed=5)  # reseeded from the rollout seed
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.actions, b.actions)
    c = rollout(make_env(), RandomController(), seed=6)
    assert not np.array_equal(a.positions, c.positions)


def test_rollout__max_steps_stops_early_and_records_velocities(make_env):
    env = make_env(dynamics="double_integrator")
    r = rollout(env, SecondOrderPD(), seed=0, max_steps=7)
    assert r.steps == 7 and r.cost.shape == (8,)
    # double integrator: p(k+1) = p(k) + dt v(k+1) away from the boundary
    dp = (r.positions[1:] - r.positions[:-1]) / r.dt
    np.testing.assert_allclose(dp, r.velocities[1:], atol=1e-9)


def test_rollout__final_velocities_after_truncation_come_from_the_state(make_env):
    r = rollout(make_env(dynamics="double_integrator", max_cycles=10), SecondOrderPD(), seed=0)
    dp = (r.positions[-1] - r.positions[-2]) / r.dt
    np.testing.assert_allclose(r.velocities[-1], dp, atol=1e-5)  # float32 state


def test_rollout__final_headings_after_truncation_come_from_the_state(make_env):
    env = make_env(dynamics="unicycle", max_cycles=10)
    r = rollout(env, Unicycle(), seed=0)
    r2 = rollout(make_env(dynamics="unicycle", max_cycles=20), Unicycle(), seed=0, max_steps=10)
    d = np.angle(np.exp(1j * (r.headings[-1] - r2.headings[-1])))
    assert np.max(np.abs(d)) < 1e-5


def test_rollout__commands_are_the_saturated_physical_commands(make_env):
    env = make_env(max_speed=0.5)
    r = rollout(env, Lloyd(k=50.0), seed=1, max_steps=3)
    speed = np.linalg.norm(r.commands, axis=-1)
    assert np.all(speed <= 0.5 + 1e-9) and np.isclose(speed.max(), 0.5)
    assert r.control_effort == pytest.approx(float(np.sum(speed**2) * r.dt))


def test_rollout__failed_agents_are_masked_and_nan_free(make_env):
    env = make_env(failure_schedule={5: ["agent_1", "agent_4"]})
    r = rollout(env, Lloyd(), seed=2)
    assert r.alive[:5].all() and r.alive[5:, [1, 4]].sum() == 0 and r.alive[5:, [0, 2, 3, 5]].all()
    np.testing.assert_array_equal(r.positions[5:, 1], np.repeat(r.positions[4:5, 1], 36, axis=0))
    assert np.all(r.actions[5:, [1, 4]] == 0) and np.all(r.masses[5:, [1, 4]] == 0)
    for arr in (r.positions, r.centroids, r.cost, r.rewards, r.centroid_distance):
        assert np.all(np.isfinite(arr))
    # the survivors' cells cover Q: their masses add up to the total mass of phi over Q
    c = env.config
    total = partition(c.domain.centroid[None], c.domain, c.density, subdivisions=8).mass.sum()
    assert r.masses[-1].sum() == pytest.approx(total, rel=1e-4)


def test_rollout__steps_to_within_is_the_first_step_staying_close(make_env):
    r = rollout(make_env(), Lloyd(), seed=4)
    k = r.steps_to_within(0.01)
    f = r.final_cost
    assert np.all(np.abs(r.cost[k:] - f) <= 0.01 * f)
    assert k == 0 or abs(r.cost[k - 1] - f) > 0.01 * f
    with pytest.raises(ValueError, match="fraction"):
        r.steps_to_within(-1.0)


def test_rollout__rejects_a_controller_for_other_dynamics(make_env):
    with pytest.raises(ValueError, match="double_integrator"):
        rollout(make_env(dynamics="double_integrator"), Lloyd(), seed=0)


def test_rollout__rejects_bad_arguments(make_env):
    with pytest.raises(ValueError, match="max_steps"):
        rollout(make_env(), Lloyd(), seed=0, max_steps=-2)
    with pytest.raises(ValueError, match="Controller"):
        rollout(make_env(), lambda v: np.zeros(2), seed=0)


def _supported(name: str) -> list[str]:
    return list(CONTROLLERS[name].supported_dynamics)


def _sensed(scenario: str) -> bool:
    return get_scenario(scenario).defaults.get("knowledge") == "sensed"


CASES = [
    (scenario, name, dyn)
    for scenario in scenario_names()
    for name in CONTROLLERS
    for dyn in _supported(name)
    if not (name in ("random", "zero") and dyn != "single_integrator")
    and not (CONTROLLERS[name].requires_knowledge and not _sensed(scenario))
    and not (CONTROLLERS[name].requires_weights and _sensed(scenario))  # exact cells only
]


@pytest.mark.parametrize("name", [n for n in CONTROLLERS if CONTROLLERS[n].requires_knowledge])
def test_knowledge_controllers_refuse_an_env_that_knows_everything(name, make_env):
    env = make_env(scenario="uniform", n_agents=3, max_cycles=5)
    with pytest.raises(ValueError, match="knowledge='sensed'"):
        rollout(env, make_controller(name), seed=0)


# on paper-fig3 the two Jacobian-based laws take most of the time: slow (the others run there)
@pytest.mark.parametrize(
    "scenario, name, dynamics",
    [
        pytest.param(*c, marks=pytest.mark.slow)
        if c[0] == "paper-fig3" and c[1] in ("exact_tracking", "gradient")
        else c
        for c in CASES
    ],
)
def test_controller__runs_to_the_end_on_every_supported_scenario(
    scenario, name, dynamics, make_env
):
    # VMAS-style: each baseline is run to the end of an episode and its outcome checked
    extra = {}
    if CONTROLLERS[name].requires_weights:  # heterogeneous cells: weights up to 0.2 area / n
        area = get_scenario(scenario).make_domain().area
        extra["weights"] = np.linspace(0.0, 0.2 * area / 5, 5)
    env = make_env(scenario=scenario, n_agents=5, max_cycles=25, dynamics=dynamics, **extra)
    ctrl = make_controller(name)
    r = rollout(env, ctrl, seed=0)
    assert r.steps == 25 and not env.agents
    for arr in (r.cost, r.covering_radius, r.positions, r.actions, r.rewards):
        assert np.all(np.isfinite(arr))
    assert np.all(np.abs(r.actions) <= 1.0)
    if isinstance(ctrl, ZeroController) and dynamics == "single_integrator":
        np.testing.assert_array_equal(r.positions[-1], r.positions[0])
    elif name not in ("random", "zero") and not _sensed(scenario):
        # every coverage law lowers H_V (under partial knowledge with limited-range cells
        # W(p_i, R) and a few agents it need not: that is what the lpac task is about)
        assert r.final_cost < r.cost[0]


def _slow_on_fig3(scenario: str):
    """paper-fig3 (a density with a jump: error-controlled quadrature) runs slow."""
    return pytest.param(scenario, marks=pytest.mark.slow) if scenario == "paper-fig3" else scenario


@pytest.mark.parametrize("scenario", [_slow_on_fig3(s) for s in scenario_names() if not _sensed(s)])
@pytest.mark.parametrize("radius", ["adaptive", 0.4])
def test_distributed_lloyd__runs_to_the_end_under_limited_sensing(scenario, radius, make_env):
    env = make_env(scenario=scenario, n_agents=5, max_cycles=25, sensing_radius=radius)
    r = rollout(env, make_controller("distributed_lloyd"), seed=0)
    assert r.steps == 25
    assert np.all(np.isfinite(r.positions)) and np.all(np.isfinite(r.cost))
    assert r.final_cost < r.cost[0]
