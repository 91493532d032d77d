"""Shared test fixtures: env factories and action helpers.

A test module sets ``ENV_DEFAULTS`` (the keyword arguments of its usual env) and asks for
the ``make_env`` fixture: ``make_env(**overrides)`` builds
``voronoi_coverage_v0.parallel_env(**{**ENV_DEFAULTS, **overrides})``. Modules without
``ENV_DEFAULTS`` get a small uniform-density env (:data:`DEFAULT_ENV`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from coverage_env import voronoi_coverage_v0

DEFAULT_ENV: dict[str, Any] = {"scenario": "uniform", "n_agents": 4, "max_cycles": 25}


def zero_action_dict(env: Any) -> dict[str, np.ndarray]:
    """Zero actions for every live agent of ``env``."""
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


def random_action_dict(env: Any, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Uniform actions in [-1, 1]^2 for every live agent, from ``rng`` (reproducible)."""
    u = rng.uniform(-1.0, 1.0, (len(env.agents), 2)).astype(np.float32)
    return dict(zip(env.agents, u))


@pytest.fixture
def make_env(request: pytest.FixtureRequest) -> Callable[..., Any]:
    """Factory of parallel envs with the module's ``ENV_DEFAULTS``."""
    defaults = getattr(request.module, "ENV_DEFAULTS", DEFAULT_ENV)

    def factory(**overrides: Any) -> Any:
        return voronoi_coverage_v0.parallel_env(**{**defaults, **overrides})

    return factory


@pytest.fixture
def zero_actions() -> Callable[[Any], dict[str, np.ndarray]]:
    return zero_action_dict


@pytest.fixture
def random_actions() -> Callable[[Any, np.random.Generator], dict[str, np.ndarray]]:
    return random_action_dict
