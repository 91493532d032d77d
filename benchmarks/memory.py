"""Memory over a long run: ``python -m benchmarks.memory``.

Steps the PettingZoo parallel env and the batched :class:`~coverage_env.vector.
VectorCoverageEnv` for ``--steps`` steps each (default 100,000; random actions, episodes of
``max_cycles`` = 500 so resets are exercised too) and prints the resident set size (RSS,
from ``/proc/self/status``) after a warm-up and then every tenth of the run. A leak shows
as RSS rising steadily between the samples; allocator noise stays within a few MB.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def rss_mb() -> float:
    """Current resident set size of this process in MB (Linux; 0.0 elsewhere)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover - not Linux
        pass
    return 0.0


def run(kind: str, steps: int, scenario: str, n: int, num_envs: int) -> list[tuple[int, float]]:
    """(step, RSS MB) samples of one long run."""
    from coverage_env import voronoi_coverage_v0
    from coverage_env.vector import VectorCoverageEnv

    kw = {"scenario": scenario, "n_agents": n, "max_cycles": 500}
    rng = np.random.default_rng(0)
    if kind == "parallel":
        env = voronoi_coverage_v0.parallel_env(**kw)
        env.reset(seed=0)
        names = env.possible_agents

        def step(a: np.ndarray) -> None:
            env.step(dict(zip(names, a[0])))
            if not env.agents:
                env.reset()

    else:
        venv = VectorCoverageEnv(num_envs, **kw)
        venv.reset(seed=0)

        def step(a: np.ndarray) -> None:
            venv.step(a)

    B = 1 if kind == "parallel" else num_envs
    acts = rng.uniform(-1, 1, size=(16, B, n, 2))
    warm = min(2000, steps // 10)
    for k in range(warm):
        step(acts[k % 16])
    samples = [(0, rss_mb())]
    every = max(1, steps // 10)
    for k in range(1, steps + 1):
        step(acts[k % 16])
        if k % every == 0:
            samples.append((k, rss_mb()))
    return samples


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.memory", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--scenario", default="paper-fig1")
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--num-envs", type=int, default=8, help="B of the batched run")
    ap.add_argument("--env", choices=("parallel", "vector", "both"), default="both")
    args = ap.parse_args(argv)
    kinds = ("parallel", "vector") if args.env == "both" else (args.env,)
    for kind in kinds:
        t0 = time.perf_counter()
        s = run(kind, args.steps, args.scenario, args.n, args.num_envs)
        wall = time.perf_counter() - t0
        what = "parallel env" if kind == "parallel" else f"VectorCoverageEnv B={args.num_envs}"
        print(f"{what}, {args.scenario}, n={args.n}: {args.steps} steps in {wall:.0f} s")
        print("  step     : " + " ".join(f"{k:>8d}" for k, _ in s))
        print("  RSS (MB) : " + " ".join(f"{m:8.1f}" for _, m in s))
        growth = s[-1][1] - s[0][1]
        half = s[len(s) // 2][1]
        print(
            f"  RSS start {s[0][1]:.1f} MB, middle {half:.1f} MB, end {s[-1][1]:.1f} MB "
            f"(growth {growth:+.1f} MB over the run)"
        )


if __name__ == "__main__":
    main()
