"""Compile (or load from the cache) every numba kernel of coverage-env ahead of use.

``python -m coverage_env.warmup`` runs tiny examples through the geometry engine and short
episodes of the parallel and the vector env in every configuration that reaches distinct
compiled code (the dynamics, the observation modes, full and sensed knowledge with its maps,
moving densities, the knowledge-aware baselines' raster centroids), so that the first
``reset()`` of a real run does not pause for the compile. A cold run (nothing loaded from the
cache) records its time beside the cache; the compile line of
:mod:`coverage_env._numba_setup` quotes it. Where the kernels are cached is decided by
:mod:`coverage_env._numba_setup` (``NUMBA_CACHE_DIR``, else a per-user cache folder);
``--print-cache-dir`` prints that folder and exits. A container image can run this once at
build time with ``NUMBA_CACHE_DIR`` set and ship the folder read-only.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

__all__ = ["compiled_signatures", "main", "warmup"]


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
        {"scenario": "lpac-small", "observation": "maps_flat"},
        {"scenario": "lpac-small", "observation": "dict"},
        {"scenario": "lpac-small"},
        {"scenario": "lpac-peaks-small", "observation": "maps"},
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


def _baseline_kernels() -> None:
    """The knowledge-aware baselines (clairvoyant, centralized and decentralized CVT: raster
    centroids of the read-only knowledge maps) and the view-reading laws (lloyd, pcenter:
    believed cell integrals, minimum enclosing circles) on a sensed scenario, and p-center
    under full knowledge."""
    try:
        from baselines import rollout
        from baselines.controllers import make_controller
    except ImportError:  # an install without the baselines package
        return
    from coverage_env import voronoi_coverage_v0

    plan = [
        ("lpac-small", name)
        for name in ("clairvoyant", "centralized_cvt", "decentralized_cvt", "lloyd", "pcenter")
    ]
    for scenario, name in [*plan, ("paper-fig1", "pcenter")]:
        env = voronoi_coverage_v0.parallel_env(scenario=scenario, max_cycles=2)
        rollout(env, make_controller(name), seed=0)
        env.close()


def _dispatchers() -> list[tuple[str, Any]]:
    """(module.name, dispatcher) of every numba kernel of coverage-env imported so far."""
    from numba.core.dispatcher import Dispatcher

    out = []
    for mod_name, mod in list(sys.modules.items()):
        if mod is None or not (mod_name == "coverage_env" or mod_name.startswith("coverage_env.")):
            continue
        for attr, obj in list(vars(mod).items()):
            if isinstance(obj, Dispatcher) and obj.py_func.__module__ == mod_name:
                out.append((f"{mod_name}.{attr}", obj))
    return out


def compiled_signatures() -> dict[str, set[str]]:
    """The signatures each imported coverage-env kernel holds (compiled or loaded)."""
    return {name: {str(sig) for sig in d.signatures} for name, d in _dispatchers()}


def _cache_counts() -> tuple[int, int]:
    """(loads from the cache, compiles) of the kernels imported so far."""
    hits = misses = 0
    for _, d in _dispatchers():
        hits += sum(d.stats.cache_hits.values())
        misses += sum(d.stats.cache_misses.values())
    return hits, misses


def warmup() -> float:
    """Compile or load every kernel; returns the seconds it took. A cold run (every kernel
    compiled, none loaded) is recorded beside the cache
    (:func:`coverage_env._numba_setup.record_compile_seconds`)."""
    t0 = time.perf_counter()
    from coverage_env import _numba_setup
    from coverage_env.geometry import warmup as geometry_warmup

    geometry_warmup()
    _episode_kernels()
    _baseline_kernels()
    seconds = time.perf_counter() - t0
    hits, misses = _cache_counts()
    if misses and not hits:
        _numba_setup.record_compile_seconds(seconds)
    return seconds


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
