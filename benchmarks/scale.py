"""Scale in n: ``python -m benchmarks.scale``.

One env step with random actions for n = 64 ... 10,000 agents (uniform density on the unit
square, agents uniform in Q) through the PettingZoo parallel API and through
:class:`coverage_env.vector.VectorCoverageEnv` with B = 1, beside the floor measured in the
same run: ``scipy.spatial.Delaunay`` on the same points (qhull, triangulation only, no
cells). The step is split into its parts (the pure functions of
:mod:`coverage_env.envs.core`): dynamics (``advance``), partition (``evaluate``),
observations (``observe``), rewards, and the PettingZoo dict plumbing (the rest).

Times are this process's CPU time (medians; see :func:`benchmarks.vector.timed`).
Targets: step(1024) <= 6 ms and step(1024) / step(64) <= 25.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

import numpy as np

SIZES = (64, 256, 1024, 4096, 10000)


def _median(fn: Callable[[], Any], repeats: int, min_time: float = 0.05) -> float:
    from benchmarks.vector import median_time

    return median_time(fn, repeats, min_time)


def measure(n: int, repeats: int = 5) -> dict[str, float]:
    """Seconds per step and per part for n agents."""
    from scipy.spatial import Delaunay

    from coverage_env import voronoi_coverage_v0
    from coverage_env.envs import core
    from coverage_env.vector import VectorCoverageEnv

    kw = {"scenario": "uniform", "n_agents": n, "max_cycles": 10**9}
    env = voronoi_coverage_v0.parallel_env(**kw)
    env.reset(seed=0)
    names = env.possible_agents
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, size=(4, n, 2))
    dicts = [dict(zip(names, a)) for a in acts]
    it = iter(range(10**12))
    out: dict[str, float] = {}
    out["parallel"] = _median(lambda: env.step(dicts[next(it) % 4]), repeats)
    venv = VectorCoverageEnv(1, **kw)
    venv.reset(seed=0)
    out["vector"] = _median(lambda: venv.step(acts[next(it) % 4][None]), repeats)
    cfg = env.config
    state = env._state  # the live state (read only here)
    if state is None:  # pragma: no cover - reset above
        raise RuntimeError("env not reset")
    p = state.positions.copy()
    t = env.time
    out["advance"] = _median(lambda: core.advance_checked(cfg, state, acts[0]), repeats)
    out["partition"] = _median(lambda: core.evaluate(cfg, p, t), repeats)
    part = core.evaluate(cfg, p, t)
    out["observe"] = _median(lambda: core.observe(cfg, state, part, None, t), repeats)
    out["rewards"] = _median(lambda: core.rewards(cfg, part, part.cost), repeats)
    out["delaunay"] = _median(lambda: Delaunay(p), repeats)
    return out


def _fmt(sec: float) -> str:
    return f"{sec * 1e3:8.3f}"


def table(sizes=SIZES, repeats: int = 5) -> list[dict[str, Any]]:
    """Rows of the scale table (and print it)."""
    from coverage_env import geometry

    geometry.warmup()
    cols = ("n", "parallel", "vector B=1", "delaunay", "vs floor", "advance", "partition",
            "observe", "rewards", "dicts")  # fmt: skip
    from benchmarks.vector import load_note

    print(
        f"env step vs n (uniform density, unit square), CPU milliseconds per step ({load_note()})"
    )
    print(" ".join(f"{c:>10s}" for c in cols))
    rows = []
    for n in sizes:
        r = measure(n, repeats if n <= 1024 else max(3, repeats // 2))
        dicts = r["parallel"] - r["advance"] - r["partition"] - r["observe"] - r["rewards"]
        print(
            f"{n:10d} {_fmt(r['parallel']):>10s} {_fmt(r['vector']):>10s} "
            f"{_fmt(r['delaunay']):>10s} {r['parallel'] / r['delaunay']:9.1f}x "
            f"{_fmt(r['advance']):>10s} {_fmt(r['partition']):>10s} {_fmt(r['observe']):>10s} "
            f"{_fmt(r['rewards']):>10s} {_fmt(dicts):>10s}"
        )
        rows.append({"n": n, **r})
    by_n = {r["n"]: r for r in rows}
    if 64 in by_n and 1024 in by_n:
        for key in ("parallel", "vector", "partition", "delaunay"):
            ratio = by_n[1024][key] / by_n[64][key]
            print(f"time(1024) / time(64), {key}: {ratio:.1f} (target <= 25 for the env step)")
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.scale", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--n", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    table(tuple(args.n), args.repeats)


if __name__ == "__main__":
    main()
