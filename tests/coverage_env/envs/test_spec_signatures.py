"""Every front-end's keyword signature is the declared argument set
(:class:`coverage_env.envs.args.EnvArgs`, plus the rendering arguments where the front-end
renders): what ``inspect.signature``, ``help`` and the docs show is what the front-end
accepts, name for name, default for default."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from coverage_env import voronoi_coverage_v0, voronoi_coverage_v1
from coverage_env.centralized import TEAM_ARGS, CoverageCentralizedEnv
from coverage_env.envs.args import ARG_NAMES, RENDER_NAMES, EnvArgs, RenderArgs
from coverage_env.envs.spec import make_task
from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv
from coverage_env.vector import VectorCoverageEnv

KW = inspect.Parameter.KEYWORD_ONLY
DEFAULTS = {
    f.name: f.default for f in (*dataclasses.fields(EnvArgs), *dataclasses.fields(RenderArgs))
}


def _params(fn) -> dict[str, inspect.Parameter]:
    return {k: p for k, p in inspect.signature(fn).parameters.items() if k != "self"}


def _keywords(fn) -> dict[str, object]:
    """Keyword-only parameter -> default of ``fn``'s signature."""
    return {k: p.default for k, p in _params(fn).items() if p.kind is KW}


@pytest.mark.parametrize(
    "fn",
    [VoronoiCoverageEnv, VoronoiCoverageEnv.__init__, voronoi_coverage_v0.parallel_env,
     voronoi_coverage_v0.env],
    ids=["class", "__init__", "v0.parallel_env", "v0.env"],
)  # fmt: skip
def test_parallel_env_signature__is_env_args_then_render_args(fn):
    assert _keywords(fn) == {k: DEFAULTS[k] for k in (*ARG_NAMES, *RENDER_NAMES)}
    assert list(_keywords(fn)) == [*ARG_NAMES, *RENDER_NAMES]


@pytest.mark.parametrize(
    "fn", [voronoi_coverage_v1.raw_env, voronoi_coverage_v1.parallel_env, voronoi_coverage_v1.env]
)
def test_v1_signature__shows_the_v1_defaults(fn):
    expected = {k: DEFAULTS[k] for k in (*ARG_NAMES, *RENDER_NAMES)}
    expected.update(voronoi_coverage_v1.V1_DEFAULTS)
    assert _keywords(fn) == expected


def test_make_task_signature__is_env_args_after_an_optional_envargs():
    params = _params(make_task)
    first = next(iter(params.values()))
    assert first.name == "args" and first.kind is inspect.Parameter.POSITIONAL_ONLY
    assert _keywords(make_task) == {k: DEFAULTS[k] for k in ARG_NAMES}


def test_centralized_signature__is_its_subset_of_env_args_with_the_same_defaults():
    assert _keywords(CoverageCentralizedEnv) == {
        k: DEFAULTS[k] for k in (*TEAM_ARGS, "render_mode", "render_size")
    }
    assert set(TEAM_ARGS) <= set(ARG_NAMES)


def test_vector_signature__num_envs_and_parallel_then_env_args():
    params = _params(VectorCoverageEnv)
    assert list(params)[:2] == ["num_envs", "parallel"]
    assert params["parallel"].default is None
    assert _keywords(VectorCoverageEnv) == {
        "parallel": None,
        **{k: DEFAULTS[k] for k in (*ARG_NAMES, *RENDER_NAMES)},
    }


def test_signatures_carry_the_declared_types():
    types = {f.name: f.type for f in dataclasses.fields(EnvArgs)}
    params = _params(VoronoiCoverageEnv)
    assert {k: params[k].annotation for k in ARG_NAMES} == types
