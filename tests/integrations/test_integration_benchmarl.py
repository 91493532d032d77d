"""BenchMARL: the shipped task definition and MAPPO for a few thousand frames
(make test-benchmarl: BenchMARL needs torchrl < 0.12, its own venv)."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="torch not installed (make test-benchmarl)")
pytest.importorskip(
    "benchmarl", reason="benchmarl not installed (make test-benchmarl; needs torchrl < 0.12)"
)

from coverage_env.integrations import benchmarl as cb  # noqa: E402

pytestmark = pytest.mark.integration

CONFIG = {"scenario": "uniform", "n_agents": 4, "max_cycles": 25}


def test_task_specs() -> None:
    task = cb.CoverageTask.VORONOI_COVERAGE.get_task(CONFIG)
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")()
    assert task.group_map(env) == {"agents": [f"agent_{i}" for i in range(4)]}
    assert task.max_steps(env) == 25
    assert task.observation_spec(env)["agents", "observation"].shape == (4, 87)
    assert task.state_spec(env) is not None
    assert task.action_mask_spec(env) is None
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


def test_mappo_few_thousand_frames(tmp_path) -> None:
    task = cb.CoverageTask.VORONOI_COVERAGE.get_task(CONFIG)
    exp = cb.make_experiment(
        task,
        algorithm="mappo",
        max_n_frames=2000,
        frames_per_batch=1000,
        n_envs=2,
        minibatch_size=250,
        minibatch_iters=2,
        save_folder=tmp_path,
    )
    policy = exp.policy
    before = [p.detach().clone() for p in policy.parameters()]
    exp.run()
    assert exp.total_frames == 2000 and exp.n_iters_performed == 2
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters()))
    assert all(torch.isfinite(p).all() for p in policy.parameters())
    assert list(tmp_path.rglob("*.csv")), "BenchMARL wrote no csv log"


def test_unknown_algorithm() -> None:
    with pytest.raises(ValueError, match="unknown algorithm"):
        cb.make_experiment(algorithm="nope")
