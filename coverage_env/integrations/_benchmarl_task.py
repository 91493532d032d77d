"""BenchMARL classes of :mod:`coverage_env.integrations.benchmarl` (imports BenchMARL).

At module level so that BenchMARL can pickle the task with its experiment.
"""

from __future__ import annotations

from typing import Any

from benchmarl.environments.common import Task, TaskClass

from coverage_env.integrations.benchmarl import DEFAULT_CONFIG
from coverage_env.integrations.torchrl import make_env

__all__ = ["CoverageTask", "CoverageTaskClass"]


def _keep(env: Any, wanted: str) -> Any:
    spec = env.observation_spec.clone()
    for group in env.group_map:
        g = spec[group]
        for key in list(g.keys()):
            if key != wanted:
                del g[key]
        if g.is_empty():
            del spec[group]
    if "state" in spec.keys():
        del spec["state"]
    return spec


class CoverageTaskClass(TaskClass):  # type: ignore[misc]
    """BenchMARL task class: ``config`` is the env's keyword arguments."""

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Any:
        if not continuous_actions:
            raise ValueError("the coverage env has continuous actions only")
        config = dict(self.config)
        return lambda: make_env(seed=seed, device=device, return_state=True, **config)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: Any) -> bool:
        return self.config.get("render_mode") == "rgb_array"

    def max_steps(self, env: Any) -> int:
        return int(env._env.max_cycles)

    def group_map(self, env: Any) -> dict[str, list[str]]:
        return dict(env.group_map)

    def state_spec(self, env: Any) -> Any:
        from torchrl.data import Composite

        if "state" in env.observation_spec.keys():
            return Composite({"state": env.observation_spec["state"].clone()})
        return None

    def action_mask_spec(self, env: Any) -> Any:
        spec = _keep(env, "action_mask")
        return None if spec.is_empty() else spec

    def observation_spec(self, env: Any) -> Any:
        return _keep(env, "observation")

    def info_spec(self, env: Any) -> Any:
        spec = _keep(env, "info")
        return None if spec.is_empty() else spec

    def action_spec(self, env: Any) -> Any:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "coverage_env"


class CoverageTask(Task):  # type: ignore[misc]
    """BenchMARL tasks of coverage-env."""

    VORONOI_COVERAGE = None

    @staticmethod
    def associated_class() -> type:
        return CoverageTaskClass

    def get_task(self, config: dict[str, Any] | None = None) -> Any:
        return CoverageTaskClass(name=self.name, config=dict(config or DEFAULT_CONFIG))
