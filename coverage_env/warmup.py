"""Compile (or load from the cache) every numba kernel of coverage-env ahead of use.

``python -m coverage_env.warmup`` runs tiny examples through the geometry engine and short
episodes of the parallel and the vector env, so that the first ``reset()`` of a real run
does not pause for the compile. Where the kernels are cached is decided by
:mod:`coverage_env._numba_setup` (``NUMBA_CACHE_DIR``, else a per-user cache folder);
``--print-cache-dir`` prints that folder and exits. A container image can run this once at
build time with ``NUMBA_CACHE_DIR`` set and ship the folder read-only.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

__all__ = ["main", "warmup"]


def _episode_kernels() -> None:
    """Reset and step the envs in the configurations that reach distinct compiled code."""
    from coverage_env import voronoi_coverage_v0
    from coverage_env.vector import VectorCoverageEnv

    configs: list[dict[str, object]] = [
        {},
        {"observation": "dict", "dynamics": "unicycle"},
        {"dynamics": "double_integrator", "sensing_radius": 0.3},
        {"scenario": "moving-target", "n_agents": 40},
        {"scenario": "lpac-small", "observation": "maps"},
    ]
    for kwargs in configs:
        env = voronoi_coverage_v0.parallel_env(max_cycles=3, **kwargs)  # type: ignore[arg-type]
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        while env.agents:
            env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        env.close()
    for parallel in (False, True):
        venv = VectorCoverageEnv(2, parallel=parallel, max_cycles=3)
        venv.reset(seed=0)
        rng = np.random.default_rng(1)
        for _ in range(3):
            act = rng.uniform(-1, 1, size=(venv.num_envs, venv.num_agents, 2))
            venv.step(act.astype(np.float32))
        venv.close()


def warmup() -> float:
    """Compile or load every kernel; returns the seconds it took."""
    t0 = time.perf_counter()
    from coverage_env.geometry import warmup as geometry_warmup

    geometry_warmup()
    _episode_kernels()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m coverage_env.warmup",
        description="Compile coverage-env's numba kernels into the cache ahead of use.",
    )
    parser.add_argument(
        "--print-cache-dir", action="store_true", help="print the cache folder and exit"
    )
    args = parser.parse_args(argv)
    from coverage_env import _numba_setup

    root, source = _numba_setup.cache_root()
    if args.print_cache_dir:
        print(root)
        return 0
    seconds = warmup()
    status = _numba_setup.cache_status()
    mode = status.get("mode", "none")
    print(f"coverage-env kernels ready in {seconds:.1f} s; cache: {mode} ({root}, from {source})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
