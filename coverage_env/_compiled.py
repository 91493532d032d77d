"""Lazy access to the env's compiled kernels (:mod:`coverage_env._env_kernels`): importing
``coverage_env`` does not import numba; the first call does."""

from __future__ import annotations

import functools
from types import ModuleType

__all__ = ["env_kernels"]


@functools.cache
def env_kernels() -> ModuleType:
    """The module of the env's compiled kernels (imported, and so compiled, on first use)."""
    from coverage_env import _env_kernels

    return _env_kernels
