"""The env's keyword signature is spelled out where users and IDEs read it (the parallel env,
the centralized twin) and once more where it is validated (``envs.spec.make_task``): the
copies must agree, name for name, default for default."""

from __future__ import annotations

import inspect

from coverage_env.centralized import CoverageCentralizedEnv
from coverage_env.envs.spec import make_task
from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv

FRONT_END_ONLY = ("render_mode", "render_size", "trail_length")  # not part of the task


def _params(fn) -> dict[str, inspect.Parameter]:
    return {k: p for k, p in inspect.signature(fn).parameters.items() if k != "self"}


def test_parallel_env_signature__is_make_tasks_plus_rendering():
    env, task = _params(VoronoiCoverageEnv.__init__), _params(make_task)
    assert [k for k in env if k not in FRONT_END_ONLY] == list(task)
    for k, p in task.items():
        assert p.kind is inspect.Parameter.KEYWORD_ONLY, k
        assert env[k].kind is inspect.Parameter.KEYWORD_ONLY, k
        assert env[k].default == p.default, (k, env[k].default, p.default)


def test_centralized_signature__is_a_subset_with_the_same_defaults():
    env, cen = _params(VoronoiCoverageEnv.__init__), _params(CoverageCentralizedEnv.__init__)
    assert set(cen) <= set(env), set(cen) - set(env)
    for k, p in cen.items():
        assert p.default == env[k].default, (k, p.default, env[k].default)
