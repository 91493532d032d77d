"""The env's argument validation (:mod:`coverage_env.envs.spec`): every rejection is a
``ValueError`` that names the argument and quotes the bad value; numpy scalars count as
numbers and booleans never do; the task's derived values follow their definitions."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.envs import spec
from coverage_env.envs.spec import make_task

# (keyword arguments, the argument the message names, the value it quotes)
BAD = [
    ({"n_agents": 0}, "n_agents", "0"),
    ({"n_agents": 2.5}, "n_agents", "2.5"),
    ({"n_agents": True}, "n_agents", "True"),
    ({"n_agents": 5.0}, "n_agents", "5.0"),
    ({"max_cycles": 0}, "max_cycles", "0"),
    ({"dt": -0.1}, "dt", "-0.1"),
    ({"dt": float("nan")}, "dt", "nan"),
    ({"max_speed": 0.0}, "max_speed", "0.0"),
    ({"max_speed": "fast"}, "max_speed", "'fast'"),
    ({"knowledge": "partial"}, "knowledge", "'partial'"),
    ({"observation": "image"}, "observation", "'image'"),
    ({"observation_scale": "metres"}, "observation_scale", "'metres'"),
    ({"info_level": "verbose"}, "info_level", "'verbose'"),
    ({"initial_positions": "corner"}, "initial_positions", "'corner'"),
    ({"cluster_corner": 99}, "cluster_corner", "99"),
    ({"cluster_corner": -1}, "cluster_corner", "-1"),
    ({"failure_prob": 1.5}, "failure_prob", "1.5"),
    ({"terminate_on_convergence": -1.0}, "terminate_on_convergence", "-1.0"),
    ({"failure_schedule": {3: ["agent_99"]}}, "failure_schedule", "'agent_99'"),
    ({"failure_schedule": {3: [16]}}, "failure_schedule", "16"),
    ({"communication_range": 10.0}, "communication_range", "10.0"),
    ({"sensor_size": 0.5}, "sensor_size", "0.5"),
    ({"share_maps": True}, "share_maps", "True"),
    ({"scenario": "paper-fig9"}, "scenario", "'paper-fig9'"),
]


@pytest.mark.parametrize(("kw", "name", "value"), BAD, ids=[f"{b[1]}={b[2]}" for b in BAD])
def test_make_task__a_bad_argument_is_a_value_error_naming_it_and_its_value(kw, name, value):
    with pytest.raises(ValueError) as err:
        make_task(**kw)
    msg = str(err.value)
    assert name in msg, msg
    assert value in msg, msg


def test_make_task__initial_positions_of_the_wrong_shape_name_the_shape():
    with pytest.raises(ValueError, match=r"initial_positions must have shape \(4, 2\)"):
        make_task(scenario="uniform", n_agents=4, initial_positions=np.zeros((3, 2)))


def test_make_task__coinciding_initial_positions_name_the_pair():
    p = np.array([[0.1, 0.1], [0.5, 0.5], [0.1, 0.1]])
    with pytest.raises(ValueError, match=r"initial_positions\[0\] and \[2\] coincide"):
        make_task(scenario="uniform", n_agents=3, initial_positions=p)


@pytest.mark.parametrize(
    "kw",
    [
        {"n_agents": np.int64(5), "max_cycles": np.int32(9)},
        {"n_agents": 5, "max_cycles": 9, "dt": np.float32(0.1), "max_speed": np.float64(0.5)},
    ],
)
def test_make_task__numpy_scalars_are_numbers(kw):
    cfg, task = make_task(scenario="uniform", **kw)
    assert (task.n_agents, task.max_cycles) == (5, 9)
    assert type(task.n_agents) is int and type(cfg.dt) is float


def test_check_helpers__accept_numpy_scalars_and_refuse_booleans():
    assert spec.check_int("k", np.int16(3), 1) == 3
    assert spec.check_positive("x", np.float32(0.25)) == 0.25
    assert spec.check_probability("p", np.float64(1.0)) == 1.0
    assert spec.check_seed(np.uint8(7)) == 7 and spec.check_seed(None) is None
    for check, args in [
        (spec.check_int, ("k", np.bool_(True), 0)),
        (spec.check_positive, ("x", True)),
        (spec.check_probability, ("p", False)),
        (spec.check_seed, (True,)),
    ]:
        with pytest.raises(ValueError, match="got"):
            check(*args)
    with pytest.raises(ValueError, match="seed must be non-negative, got -1"):
        spec.check_seed(-1)
    with pytest.raises(ValueError, match="x must be finite and positive, got inf"):
        spec.check_positive("x", float("inf"))


def test_local_length_scale__is_three_cell_widths():
    """3 sqrt(area / n): on the unit square with n = 9 (a 3 x 3 grid of cells of side 1/3)
    it is one unit, on a 2 x 8 box with n = 4 it is 6."""
    assert spec.local_length_scale(ConvexPolygon.unit_square(), 9) == pytest.approx(1.0)
    assert spec.local_length_scale(ConvexPolygon.box(0, 0, 2, 8), 4) == pytest.approx(6.0)
    cfg, _ = make_task(scenario="uniform", n_agents=9, observation_scale="local")
    assert cfg.observation.length_scale == pytest.approx(1.0)
    cfg, _ = make_task(scenario="uniform", n_agents=9)
    assert cfg.observation.length_scale is None  # "diameter": lengths over D


def test_make_task__schedules_accept_names_indices_and_json_keys():
    _, a = make_task(scenario="uniform", n_agents=4, failure_schedule={2: ["agent_1", 3]})
    _, b = make_task(scenario="uniform", n_agents=4, failure_schedule={"2": [1, "agent_3"]})
    assert a.failure_schedule == b.failure_schedule == {2: [1, 3]}
    assert a.has_failures and not a.has_arrivals


def test_task_spec__initial_agents_are_all_but_the_scheduled_arrivals():
    _, task = make_task(
        scenario="uniform", n_agents=5, arrival_schedule={3: {"agent_1": None, 4: [0.5, 0.5]}}
    )
    np.testing.assert_array_equal(task.initial_agents, [0, 2, 3])
    assert task.has_arrivals
    assert task.possible_agents == [f"agent_{i}" for i in range(5)]


def test_make_task__a_step_beyond_the_size_of_q_is_refused_naming_both_factors():
    with pytest.raises(ValueError, match=r"dt \* max_speed = 1e\+300 \* 1e\+300"):
        make_task(scenario="uniform", dt=1e300, max_speed=1e300)


def test_make_task__sensing_radius_defaults_to_the_communication_range_when_sensed():
    cfg, task = make_task(scenario="lpac-small")
    assert task.knowledge.sensed
    assert cfg.sensing_radius == task.knowledge.communication_range == 128.0
    cfg, _ = make_task(scenario="lpac-small", sensing_radius=50.0)
    assert cfg.sensing_radius == 50.0


def test_make_task__huge_knowledge_maps_are_refused_before_any_raster_is_laid_out(monkeypatch):
    from coverage_env.knowledge import Raster

    def no_layout(*args, **kwargs):
        raise AssertionError("the raster was laid out before the memory check")

    monkeypatch.setattr(Raster, "_layout", staticmethod(no_layout))
    with pytest.raises(
        ValueError, match=r"map_resolution=8000 gives knowledge maps of 4456 MiB per env for 64 "
    ):
        make_task(scenario="lpac-small", map_resolution=8000, n_agents=64)


def test_make_task__the_memory_check_counts_the_laid_out_raster_of_a_thin_q(monkeypatch):
    # no pixel centre of the 1 x 4 raster of this sliver's bounding box lies in it: the
    # layout halves the pixel side to 1/32 (1 x 32 pixels, 8 times the bounding-box
    # estimate), and the check counts those pixels
    from coverage_env import knowledge
    from coverage_env.knowledge import Raster

    thin = ConvexPolygon([(0.0, 0.0), (1.0, 0.0), (1.0, 0.02)])
    assert Raster.shape_of(thin, 4)[1:] == (1, 32)
    kw = {"scenario": "uniform", "domain": thin, "knowledge": "sensed", "map_resolution": 4}
    limit = (1 + 9) * 32 - 1  # above the estimate (10 * 4 bytes), below the maps
    for module in (knowledge, spec):
        monkeypatch.setattr(module, "MAX_MAP_BYTES", limit)
    with pytest.raises(ValueError, match="map_resolution=4 gives knowledge maps of .* MiB per env"):
        make_task(n_agents=1, **kw)
    for module in (knowledge, spec):
        monkeypatch.setattr(module, "MAX_MAP_BYTES", limit + 1)
    _, task = make_task(n_agents=1, **kw)
    assert task.knowledge.sensed
