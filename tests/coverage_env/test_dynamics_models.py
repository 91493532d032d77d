"""Dynamics as plug-ins: the models declare their state, nothing compares them by name; a new
model (a damped double integrator, in this file only) runs through the env and PettingZoo's
API test."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from coverage_env import ConvexPolygon, voronoi_coverage_v0
from coverage_env.dynamics import (
    DYNAMICS_MODELS,
    AgentState,
    DoubleIntegrator,
    Dynamics,
    SingleIntegrator,
    Unicycle,
    dynamics_class,
    make_dynamics,
    register_dynamics,
)
from coverage_env.observations import ObservationConfig, observation_layout
from coverage_env.views import DYNAMICS_KINDS
from tests.twins.dynamics import DampedIntegrator


@pytest.fixture
def damped():
    cls = register_dynamics(DampedIntegrator)
    try:
        yield cls
    finally:
        del DYNAMICS_MODELS[cls.name]


def test_the_built_in_declarations() -> None:
    assert DYNAMICS_KINDS == ("single_integrator", "double_integrator", "unicycle")
    table = {
        c.name: (c.heading, c.velocity_state, c.observed_motion, c.rotates_frame, c.saturates)
        for c in (SingleIntegrator, DoubleIntegrator, Unicycle)
    }
    assert table == {
        "single_integrator": (False, False, None, False, True),
        "double_integrator": (False, True, "velocity", False, True),
        "unicycle": (True, False, "heading", True, False),
    }
    assert [c.state_dims() for c in (SingleIntegrator, DoubleIntegrator, Unicycle)] == [2, 4, 3]
    assert make_dynamics("double_integrator", max_speed=2.0).reach(0.1) == pytest.approx(0.4)
    assert make_dynamics("unicycle", max_speed=2.0).reach(0.1) == pytest.approx(0.2)
    for name in DYNAMICS_KINDS:
        cfg = ObservationConfig(dynamics=name)
        c = dynamics_class(name)
        assert cfg.has_velocity == ("velocity" in observation_layout(cfg))
        assert cfg.has_velocity == (c.observed_motion is not None)
        assert cfg.rotates == c.rotates_frame


def test_make_dynamics_passes_the_declared_options() -> None:
    assert make_dynamics("unicycle", max_turn_rate=2.0).max_turn_rate == 2.0  # type: ignore[attr-defined]
    assert make_dynamics("unicycle").max_turn_rate == np.pi  # type: ignore[attr-defined]
    assert make_dynamics("double_integrator", max_speed=1.5).max_accel == 3.0  # type: ignore[attr-defined]
    assert make_dynamics("double_integrator", max_accel=0.5).max_accel == 0.5  # type: ignore[attr-defined]
    si = make_dynamics("single_integrator", max_speed=2.0, max_accel=9.0, max_turn_rate=1.0)
    assert isinstance(si, SingleIntegrator) and si.max_speed == 2.0
    with pytest.raises(ValueError, match="max_turn_rate"):
        make_dynamics("unicycle", max_turn_rate=0.0)


def test_motion_and_headings_from_the_declarations() -> None:
    v = np.array([[0.5, -0.25], [0.0, 1.0]])
    h = np.array([0.3, -2.0])
    np.testing.assert_array_equal(DoubleIntegrator(2.0).motion(v, h), v / 2.0)
    np.testing.assert_array_equal(Unicycle().motion(v, h), np.stack([np.cos(h), np.sin(h)], axis=1))
    rng = np.random.default_rng(5)
    assert SingleIntegrator().draw_headings(rng, 3) is None
    heads = Unicycle().draw_headings(np.random.default_rng(5), 3)
    np.testing.assert_array_equal(heads, np.random.default_rng(5).uniform(-np.pi, np.pi, 3))
    # the env's action of a command: clipped (unicycle) or saturated to the unit disk
    a = np.array([3.0, 4.0])
    np.testing.assert_allclose(SingleIntegrator.action_from_command(a), [0.6, 0.8])
    np.testing.assert_array_equal(Unicycle.action_from_command(a), [1.0, 1.0])


def test_register_rejects_inconsistent_models() -> None:
    with pytest.raises(ValueError, match="Dynamics subclass"):
        register_dynamics(int)  # type: ignore[arg-type]

    class Nameless(DampedIntegrator):
        name = ""

    with pytest.raises(ValueError, match="needs a name"):
        register_dynamics(Nameless)

    class Taken(DampedIntegrator):
        name = "unicycle"

    with pytest.raises(ValueError, match="taken by Unicycle"):
        register_dynamics(Taken)

    class Turning(DampedIntegrator):
        name = "turning"
        rotates_frame = True

    with pytest.raises(ValueError, match="rotates_frame"):
        register_dynamics(Turning)
    with pytest.raises(ValueError, match="unknown dynamics 'damped_integrator'"):
        make_dynamics("damped_integrator")


def test_a_new_model_follows_its_law(damped: type[Dynamics]) -> None:
    dyn = make_dynamics("damped_integrator", max_speed=1.0)
    assert isinstance(dyn, DampedIntegrator) and dyn.state_dims() == 4
    dom = ConvexPolygon.unit_square()
    dt, c = 0.1, 0.5
    s = AgentState.at(np.array([[0.2, 0.5]]), velocities=np.array([[0.4, 0.0]]))
    for k in range(1, 4):  # no command: v_k = v_0 (1 - c dt)^k, p_k = p_0 + dt sum v_j
        s = dyn.step(s, np.zeros((1, 2)), dt, dom)
        f = 1.0 - c * dt
        np.testing.assert_allclose(s.velocities, [[0.4 * f**k, 0.0]], rtol=1e-12)
        x = 0.2 + dt * 0.4 * sum(f**j for j in range(1, k + 1))
        np.testing.assert_allclose(s.positions, [[x, 0.5]], rtol=1e-12)


def test_the_env_runs_a_new_model(damped: type[Dynamics]) -> None:
    env = voronoi_coverage_v0.parallel_env(
        scenario="uniform", n_agents=4, dynamics="damped_integrator", max_speed=0.5
    )
    assert isinstance(env.config.dynamics, DampedIntegrator)
    lay = observation_layout(env.config.observation)
    assert "velocity" in lay  # observed_motion="velocity": the velocity block
    obs, _ = env.reset(seed=1)
    acts = {a: np.array([1.0, 0.0], dtype=np.float32) for a in env.agents}
    obs, *_ = env.step(acts)
    v = env.velocities
    # one step from rest: v = dt a, ||a|| <= max_speed; observed as v / v_max
    np.testing.assert_allclose(v[:, 0], env.config.dt * 0.5, rtol=1e-12)
    got = np.stack([obs[a][lay["velocity"]] for a in env.agents])
    np.testing.assert_allclose(got, v / 0.5, rtol=1e-6)
    st = env.state()
    assert env.state_space.contains(st)
    parallel_api_test(
        voronoi_coverage_v0.parallel_env(
            scenario="uniform", n_agents=4, dynamics="damped_integrator"
        ),
        40,
    )
