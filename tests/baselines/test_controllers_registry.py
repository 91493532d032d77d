"""Controllers as plug-ins: a law registered in this file only (the discrete Lloyd step,
p <- C in one step) runs through ``baselines.rollout`` and ``baselines.evaluate``'s command
line; laws declare what they need of the dynamics, so a registered model (a damped double
integrator, a first-order box integrator, both in this file only) runs with the laws whose
needs it meets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from baselines import CONTROLLERS, rollout
from baselines.controllers import (
    ACCELERATION_COMMAND,
    VELOCITY_COMMAND,
    Controller,
    Lloyd,
    RandomController,
    SecondOrderPD,
    ZeroController,
    dynamics_meets,
    make_controller,
    reference_controllers,
    register_controller,
    unregister_controller,
)
from coverage_env import voronoi_coverage_v0
from coverage_env.dynamics import (
    DYNAMICS_MODELS,
    AgentState,
    Dynamics,
    clip_actions,
    register_dynamics,
    saturate_norm,
)
from coverage_env.views import AgentView
from tests.twins.dynamics import DampedIntegrator


class LloydJump(Controller):
    """The discrete Lloyd algorithm: u = (C - p) / dt, so one unsaturated step lands on
    the centroid of the agent's cell."""

    name = "lloyd_jump"
    needs = VELOCITY_COMMAND

    def command(self, view: AgentView) -> np.ndarray:
        return (view.centroid - view.position) / view.dt


class BoxIntegrator(Dynamics):
    """p <- p + dt u with each component of u bounded by max_speed (clipped, not
    saturated to the disk): a first-order model like the single integrator."""

    name = "box_integrator"
    saturates = False

    def __init__(self, max_speed: float = 1.0) -> None:
        self.max_speed = float(max_speed)
        self.action_scale = np.array([self.max_speed, self.max_speed])

    def command(self, actions: np.ndarray) -> np.ndarray:
        return clip_actions(actions) * self.max_speed

    def integrate(self, state: AgentState, command: np.ndarray, dt: float) -> AgentState:
        return AgentState(state.positions + dt * command, command, state.headings)


# the unit square, a speed bound that one step never reaches (diameter 1.41 < dt v = 2)
TINY = {"scenario": "uniform", "n_agents": 3, "max_cycles": 6, "max_speed": 20.0}


@pytest.fixture
def jump():
    cls = register_controller(LloydJump)
    try:
        yield cls
    finally:
        unregister_controller(cls.name)


@pytest.fixture
def models():
    classes = [register_dynamics(DampedIntegrator), register_dynamics(BoxIntegrator)]
    try:
        yield classes
    finally:
        for cls in classes:
            del DYNAMICS_MODELS[cls.name]


def test_a_registered_law_is_the_discrete_lloyd_step_through_rollout(jump) -> None:
    assert CONTROLLERS["lloyd_jump"] is jump and isinstance(make_controller("lloyd_jump"), jump)
    r = rollout(voronoi_coverage_v0.parallel_env(**TINY), make_controller("lloyd_jump"), seed=2)
    assert r.steps == 6 and r.controller == "lloyd_jump"
    # p(t+1) = C(t): each step lands on the previous partition's centroids
    np.testing.assert_allclose(r.positions[1:], r.centroids[:-1], atol=1e-12)
    assert np.all(np.diff(r.cost) <= 1e-12)


def test_a_registered_law_runs_through_baselines_evaluate(
    jump, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from baselines import evaluate

    with pytest.raises(SystemExit):
        evaluate.main(["--help"])
    assert "lloyd_jump" in " ".join(capsys.readouterr().out.split())
    argv = ["--scenario", "uniform", "--controllers", "lloyd_jump,lloyd", "--n-agents", "3"]
    argv += ["--seeds", "2", "--max-cycles", "4", "--no-optimal", "--no-progress"]
    assert evaluate.main([*argv, "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "uniform__n3.json").read_text())
    runs = {(r["controller"], r["seed"]): r for r in doc["runs"]}
    for seed in (0, 1):
        env = voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=3, max_cycles=4)
        ref = rollout(env, LloydJump(), seed=seed)
        run = runs[("lloyd_jump", seed)]
        assert run["dynamics"] == "single_integrator" and run["final_cost"] == ref.final_cost
    assert "lloyd_jump" in capsys.readouterr().out  # its row of the printed table

    unregister_controller("lloyd_jump")
    try:
        assert evaluate.main([*argv, "--out", str(tmp_path)]) == 2
        assert "unknown controller 'lloyd_jump'" in capsys.readouterr().err
    finally:
        register_controller(jump)


def test_laws_take_every_model_that_meets_their_needs(models) -> None:
    damped, box = models
    assert Lloyd.supported_dynamics == ("single_integrator", "box_integrator")
    assert SecondOrderPD.supported_dynamics == ("double_integrator", "damped_integrator")
    for law in (RandomController, ZeroController):
        assert law.supported_dynamics[-2:] == ("damped_integrator", "box_integrator")
    assert dynamics_meets("damped_integrator", ACCELERATION_COMMAND)
    assert not Lloyd.supports("damped_integrator") and Lloyd().supports(box)
    env = voronoi_coverage_v0.parallel_env(**{**TINY, "dynamics": "damped_integrator"})
    with pytest.raises(ValueError, match="does not support the env's dynamics 'damped_integrator'"):
        rollout(env, Lloyd(), seed=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="it needs velocity_state=False, heading=False"):
        Lloyd().act(env.agent_views())


def test_random_runs_on_a_registered_model(models) -> None:
    """Its actions are its Generator's draws, and the damped integrator moves by them: from
    rest v(1) = dt u, p(1) = p(0) + dt^2 u, u = max_speed * the actions (norm <= 1 here
    after saturation)."""
    dt, speed = 0.05, 1.0
    env = voronoi_coverage_v0.parallel_env(
        scenario="uniform", n_agents=4, max_cycles=3, dt=dt, max_speed=speed,
        dynamics="damped_integrator",
    )  # fmt: skip
    r = rollout(env, RandomController(seed=7), seed=7)
    assert r.steps == 3 and r.dynamics == "damped_integrator"
    draws = np.random.default_rng(7).uniform(-1.0, 1.0, (3, 4, 2))
    np.testing.assert_allclose(r.actions, draws.astype(np.float32), atol=0)
    u = saturate_norm(draws[0].astype(np.float32).astype(np.float64)) * speed
    np.testing.assert_allclose(r.velocities[1], dt * u, atol=1e-12)
    np.testing.assert_allclose(r.positions[1], r.positions[0] + dt * dt * u, atol=1e-12)
    # Lloyd on the first-order model descends H_V as on the single integrator
    box = voronoi_coverage_v0.parallel_env(**{**TINY, "dynamics": "box_integrator"})
    assert np.all(np.diff(rollout(box, Lloyd(), seed=1).cost) <= 1e-12)


def test_register_refuses_bad_laws() -> None:
    with pytest.raises(ValueError, match="Controller subclass"):
        register_controller(Lloyd())  # type: ignore[arg-type]

    class Needy(LloydJump):
        name = "needy"
        needs = {"wheels": 2}

    with pytest.raises(ValueError, match="'wheels', not a dynamics declaration"):
        register_controller(Needy)

    class Taken(LloydJump):
        name = "lloyd"

    with pytest.raises(ValueError, match="'lloyd' is taken by Lloyd"):
        register_controller(Taken)
    with pytest.raises(ValueError, match="built-in controller"):
        unregister_controller("decentralized_cvt")
    with pytest.raises(ValueError, match="no controller named 'needy'"):
        unregister_controller("needy")


def test_training_evaluate_defaults_come_from_the_registry(jump) -> None:
    import training.evaluate as tev

    assert tev.FULL_CONTROLLERS == reference_controllers("full") == ("lloyd", "pcenter", "random")
    assert tev.SENSED_CONTROLLERS == (
        "clairvoyant", "centralized_cvt", "decentralized_cvt", "random",
    )  # fmt: skip
    jump.reference_on = ("full",)
    try:
        assert tev.FULL_CONTROLLERS == ("lloyd", "pcenter", "lloyd_jump", "random")
    finally:
        del jump.reference_on
