"""A BenchMARL task for the coverage env, and a one-call experiment.

BenchMARL (1.5, with torchrl < 0.12) runs its algorithms (MAPPO, IPPO, MADDPG, ...) on
TorchRL envs. :class:`CoverageTask` is a BenchMARL ``Task`` enum whose one member,
``CoverageTask.VORONOI_COVERAGE``, builds :func:`coverage_env.integrations.torchrl.make_env`
envs (one group ``"agents"``, continuous actions, the global state for centralised critics):

>>> from coverage_env.integrations.benchmarl import CoverageTask, make_experiment  # doctest: +SKIP
>>> task = CoverageTask.VORONOI_COVERAGE.get_task({"scenario": "uniform", "n_agents": 4})
>>> experiment = make_experiment(task, algorithm="mappo", max_n_frames=6000)   # doctest: +SKIP
>>> experiment.run()                                                            # doctest: +SKIP

The task's config is the env's keyword arguments (``get_task()`` without one uses
:data:`DEFAULT_CONFIG`). Both names are built on first access, so importing this module does
not import BenchMARL (they live in ``_benchmarl_task``, importable for pickling).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_CONFIG", "make_experiment"]  # and CoverageTask, CoverageTaskClass

DEFAULT_CONFIG: dict[str, Any] = {"scenario": "paper-fig1", "n_agents": 8, "max_cycles": 100}


def __getattr__(name: str) -> Any:
    if name in ("CoverageTask", "CoverageTaskClass"):
        from coverage_env.integrations import _benchmarl_task

        return getattr(_benchmarl_task, name)
    raise AttributeError(name)


def make_experiment(
    task: Any = None,
    *,
    algorithm: str = "mappo",
    seed: int = 0,
    max_n_frames: int = 60_000,
    frames_per_batch: int = 2_000,
    n_envs: int = 4,
    minibatch_size: int = 400,
    minibatch_iters: int = 4,
    save_folder: str | Path | None = None,
    loggers: list[str] | None = None,
    **experiment_overrides: Any,
) -> Any:
    """A BenchMARL ``Experiment`` of ``algorithm`` (``"mappo"``, ``"ippo"``, ``"maddpg"``,
    ``"masac"``, ...) on ``task`` (default: ``CoverageTask.VORONOI_COVERAGE`` with
    :data:`DEFAULT_CONFIG`) with an MLP policy shared by all agents. Call ``.run()``.

    Sizes are BenchMARL's on-policy knobs (off-policy algorithms take the same number of
    frames per batch); ``experiment_overrides`` set any other ``ExperimentConfig`` field.
    Evaluation and rendering are off and the loggers default to ``["csv"]``.
    """
    import benchmarl.algorithms as algorithms
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    if task is None:
        from coverage_env.integrations._benchmarl_task import CoverageTask

        member: Any = CoverageTask.VORONOI_COVERAGE
        task = member.get_task()
    configs: dict[str, Any] = {
        name[: -len("Config")].lower(): cls
        for name, cls in vars(algorithms).items()
        if name.endswith("Config") and name != "AlgorithmConfig" and isinstance(cls, type)
    }
    if algorithm.lower() not in configs:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose from {sorted(configs)}")
    algorithm_config = configs[algorithm.lower()].get_from_yaml()
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = int(max_n_frames)
    config.on_policy_collected_frames_per_batch = int(frames_per_batch)
    config.off_policy_collected_frames_per_batch = int(frames_per_batch)
    config.on_policy_n_envs_per_worker = int(n_envs)
    config.off_policy_n_envs_per_worker = int(n_envs)
    config.on_policy_minibatch_size = int(minibatch_size)
    config.on_policy_n_minibatch_iters = int(minibatch_iters)
    config.evaluation = False
    config.render = False
    config.loggers = list(loggers) if loggers is not None else ["csv"]
    config.checkpoint_interval = 0
    config.checkpoint_at_end = False
    config.create_json = False
    if save_folder is not None:
        config.save_folder = str(save_folder)
    for key, value in experiment_overrides.items():
        if not hasattr(config, key):
            raise ValueError(f"unknown ExperimentConfig field {key!r}")
        setattr(config, key, value)
    return Experiment(
        task=task,
        algorithm_config=algorithm_config,
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=seed,
        config=config,
    )
