"""The declared argument set (:mod:`coverage_env.envs.args`): the documentation table is the
generated one, scenario defaults merge in one order, unknown names are errors naming them,
an ``EnvArgs`` builds the task its keywords build, and the front-ends still pickle."""

from __future__ import annotations

import copy
import json
import pickle

import numpy as np
import pytest

from coverage_env import scenarios, voronoi_coverage_v0, voronoi_coverage_v1
from coverage_env.centralized import CoverageCentralizedEnv
from coverage_env.envs import voronoi_coverage
from coverage_env.envs.args import (
    ARG_NAMES,
    EnvArgs,
    UnknownArgumentError,
    argument_table,
    docstring_table,
    resolve,
)
from coverage_env.envs.spec import make_task
from coverage_env.vector import VectorCoverageEnv


def test_docstring_table__is_the_generated_one():
    """Regenerate with ``coverage_env.envs.args.write_table()``."""
    assert docstring_table(voronoi_coverage.__doc__ or "") == argument_table()


def test_table__lists_every_argument_once_and_every_scenario():
    table = argument_table()
    for name in ARG_NAMES:
        assert table.count(f"``{name}``  ") == 1, name
    flat = " ".join(table.split())
    for name in scenarios.scenario_names():
        assert f"``{name}``" in flat, name


@pytest.mark.parametrize("name", scenarios.scenario_names())
def test_resolve__scenario_defaults_then_fallbacks(name):
    sc = scenarios.get_scenario(name)
    a = resolve({"scenario": name})
    for k, v in sc.defaults.items():
        assert getattr(a, k) == v, k
    if "patch_size" not in sc.defaults:
        assert a.patch_size == 5
    if "knowledge" not in sc.defaults:
        assert a.knowledge == "full"


def test_resolve__explicit_values_override_and_none_keeps_the_scenarios():
    a = resolve({"scenario": "lpac", "patch_size": 5, "max_cycles": None, "dt": 0.5})
    assert a.patch_size == 5  # explicit, although it equals the fallback
    assert a.max_cycles == 600  # None: the scenario's value
    assert a.dt == 0.5
    assert a.communication_range == 128.0


def test_resolve__a_scenario_may_set_an_argument_with_a_non_none_default(monkeypatch):
    sc = scenarios.Scenario(
        "uni-test", "unicycles", scenarios.ConvexPolygon.unit_square,
        scenarios.densities.Uniform,
        {"dt": 0.1, "max_speed": 0.5, "max_cycles": 20, "n_agents": 4,
         "initial_positions": "uniform", "dynamics": "unicycle"},
    )  # fmt: skip
    monkeypatch.setitem(scenarios.SCENARIOS, "uni-test", sc)
    cfg, _ = make_task(scenario="uni-test")
    assert cfg.dynamics.name == "unicycle"
    cfg, _ = make_task(scenario="uni-test", dynamics="single_integrator")
    assert cfg.dynamics.name == "single_integrator"


def test_unknown_scenario_default__is_an_error_naming_it(monkeypatch):
    sc = scenarios.Scenario(
        "typo-test", "a typo in its defaults", scenarios.ConvexPolygon.unit_square,
        scenarios.densities.Uniform,
        {"dt": 0.1, "max_speed": 0.5, "max_cycles": 20, "n_agents": 4, "max_sped": 2.0},
    )  # fmt: skip
    monkeypatch.setitem(scenarios.SCENARIOS, "typo-test", sc)
    with pytest.raises(ValueError, match=r"scenario 'typo-test'.*max_sped=2.0.*'max_speed'"):
        make_task(scenario="typo-test")


@pytest.mark.parametrize(
    "build",
    [
        lambda **kw: make_task(**kw),
        lambda **kw: voronoi_coverage_v0.parallel_env(**kw),
        lambda **kw: voronoi_coverage_v1.parallel_env(**kw),
        lambda **kw: VectorCoverageEnv(2, **kw),
        lambda **kw: CoverageCentralizedEnv(**kw),
    ],
    ids=["make_task", "parallel_env", "v1", "vector", "centralized"],
)
def test_unknown_argument__is_a_value_error_naming_it_with_a_close_match(build):
    with pytest.raises(ValueError, match=r"unknown argument n_agent=4; did you mean 'n_agents'"):
        build(scenario="uniform", n_agent=4)
    with pytest.raises(UnknownArgumentError):
        build(scenario="uniform", n_agent=4)
    assert issubclass(UnknownArgumentError, TypeError)  # what Python raises for an unknown keyword


def test_centralized__refuses_an_env_argument_it_does_not_take():
    with pytest.raises(ValueError, match="failure_prob=0.1"):
        CoverageCentralizedEnv(scenario="uniform", failure_prob=0.1)


def test_make_task__envargs_builds_the_task_its_keywords_build():
    kw = dict(scenario="lpac-small", n_agents=5, patch_size=3, max_cycles=11)
    cfg1, t1 = make_task(**kw)
    cfg2, t2 = make_task(EnvArgs(**kw))
    cfg3, t3 = make_task(EnvArgs(scenario="lpac-small", n_agents=2), n_agents=5, patch_size=3,
                         max_cycles=11)  # fmt: skip
    for cfg, t in ((cfg2, t2), (cfg3, t3)):
        assert t.n_agents == t1.n_agents == 5 and t.max_cycles == 11
        assert cfg.observation == cfg1.observation
        assert repr(t.knowledge) == repr(t1.knowledge)
        assert cfg.dt == cfg1.dt and cfg.subdivisions == cfg1.subdivisions
    assert t1.args is not None and t1.args.map_resolution == 128
    with pytest.raises(ValueError, match="args must be an EnvArgs"):
        make_task({"n_agents": 3})  # type: ignore[arg-type]


def test_envargs_from_kwargs__checks_names():
    assert EnvArgs.from_kwargs({"n_agents": 3}).n_agents == 3
    with pytest.raises(ValueError, match="did you mean 'dynamics'"):
        EnvArgs.from_kwargs({"dynamic": "unicycle"})


def _rollout(env, steps: int = 6) -> list[np.ndarray]:
    env.reset(seed=3)
    out = []
    for k in range(steps):
        if not env.agents:
            break
        acts = {a: np.array([np.cos(k + i), np.sin(k - i)]) for i, a in enumerate(env.agents)}
        env.step(acts)
        out.append(env.positions)
    return out


@pytest.mark.parametrize("module", [voronoi_coverage_v0, voronoi_coverage_v1])
def test_pickle_and_copy__rebuild_the_same_env(module):
    env = module.parallel_env(scenario="uniform", n_agents=5, max_cycles=9, reward="local")
    for other in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert type(other) is type(env)
        assert other.observation_space("agent_0") == env.observation_space("agent_0")
        assert other.max_cycles == 9
        for p, q in zip(_rollout(env), _rollout(other)):
            np.testing.assert_array_equal(p, q)


def test_centralized__pickles():
    env = CoverageCentralizedEnv(scenario="uniform", n_agents=3, reward="improvement")
    other = pickle.loads(pickle.dumps(env))
    assert other.n_agents == 3
    a, _ = env.reset(seed=1)
    b, _ = other.reset(seed=1)
    np.testing.assert_array_equal(a, b)


def test_schedules_from_json__equal_the_int_keyed_ones(make_env):
    """``--env-kwargs`` gives JSON: step keys and agent-index keys are strings."""
    fail_json = json.loads('{"3": ["agent_1"], "5": [2]}')
    arrive_json = json.loads('{"2": {"agent_4": [0.5, 0.5]}, "4": {"3": null}}')
    kw = dict(scenario="uniform", n_agents=5, max_cycles=20)
    env_j = make_env(**kw, failure_schedule=fail_json, arrival_schedule=arrive_json)
    env_i = make_env(
        **kw,
        failure_schedule={3: ["agent_1"], 5: [2]},
        arrival_schedule={2: {4: (0.5, 0.5)}, 4: {3: None}},
    )
    assert env_j.task.failure_schedule == env_i.task.failure_schedule == {3: [1], 5: [2]}
    assert env_j.task.arrival_schedule.keys() == {2, 4}
    tj, ti = _rollout(env_j, 8), _rollout(env_i, 8)
    assert len(tj) == len(ti) == 8
    for p, q in zip(tj, ti):
        np.testing.assert_array_equal(p, q)
    assert env_j.agents == env_i.agents == ["agent_0", "agent_3", "agent_4"]
