"""Side-by-side step times of two source trees (e.g. a release and the working tree).

``python -m benchmarks.compare --old PATH --new PATH [--rounds 3]`` times, in fresh
processes that alternate between the two trees (old, new, new, old, ...), the cases that a
change of the simulation core must not slow down:

- ``parallel n=16``: ``voronoi_coverage_v0.parallel_env()`` (paper-fig1, 16 agents) step
  with random actions, default infos of each tree (fixed-shape in the new one);
- ``parallel n=16 ragged infos``: the same with the release's variable-length infos in
  both trees (``info_level="ragged"`` where it exists);
- ``vector B=256 n=16 1 thread`` / ``2 threads``: ``VectorCoverageEnv(256)`` on paper-fig1
  (its Gaussian) with ``parallel=False`` / ``True``;
- ``parallel n=1024``: the parallel env with 1024 agents.

Each process compiles or loads its own kernels first (its own ``NUMBA_CACHE_DIR`` per
tree) and then reports CPU microseconds per step (parallel env) or wall microseconds per
step (vector env, whose threads CPU time would double count); the table gives the median
over rounds and the ratio new / old. Both trees must provide the public names above.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

SNIPPET = r"""
import json, sys, time
import numpy as np
case, steps = sys.argv[1], int(sys.argv[2])
rng = np.random.default_rng(0)
if case.startswith("parallel"):
    from coverage_env import voronoi_coverage_v0
    from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv
    n = int(case.split("=")[1].split()[0])
    # "ragged infos": the release's infos (variable-length neighbours) in both trees
    level = "ragged" if case.endswith("ragged infos") and "ragged" in getattr(
        VoronoiCoverageEnv, "INFO_LEVELS", ()) else "full"
    env = voronoi_coverage_v0.parallel_env(n_agents=n, max_cycles=10**6, info_level=level)
    env.reset(seed=0)
    names = env.possible_agents
    acts = [dict(zip(names, a)) for a in rng.uniform(-1, 1, (steps + 20, n, 2)).astype(np.float32)]
    for d in acts[:20]:
        env.step(d)
    t0 = time.process_time()
    for d in acts[20:]:
        env.step(d)
    dt = (time.process_time() - t0) / steps
else:
    from coverage_env.vector import VectorCoverageEnv
    threads = case.endswith("2 threads")
    venv = VectorCoverageEnv(256, scenario="paper-fig1", n_agents=16, parallel=threads)
    venv.reset(seed=0)
    a = rng.uniform(-1, 1, (steps + 5, 256, 16, 2))
    for x in a[:5]:
        venv.step(x)
    t0 = time.perf_counter()
    for x in a[5:]:
        venv.step(x)
    dt = (time.perf_counter() - t0) / steps
print(json.dumps({"us": dt * 1e6}))
"""

CASES = {
    "parallel n=16": 3000,
    "parallel n=16 ragged infos": 3000,
    "vector B=256 n=16 1 thread": 60,
    "vector B=256 n=16 2 threads": 60,
    "parallel n=1024": 60,
}


def run(tree: Path, case: str, steps: int) -> float:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["NUMBA_CACHE_DIR"] = str(tree / ".numba_cache")
    env["COVERAGE_ENV_NUM_THREADS"] = "2"
    out = subprocess.run(
        [sys.executable, "-c", SNIPPET, case, str(steps)],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(tree),
        check=True,
    )
    return float(json.loads(out.stdout.strip().splitlines()[-1])["us"])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--old", type=Path, required=True, help="source tree of the old version")
    ap.add_argument("--new", type=Path, default=Path("."), help="source tree of the new one")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    args = ap.parse_args(argv)
    trees = {"old": args.old.resolve(), "new": args.new.resolve()}
    for tree in trees.values():  # compile or load each tree's kernels once
        run(tree, "parallel n=16", 10)
    times: dict[tuple[str, str], list[float]] = {}
    for r in range(args.rounds):
        order = ["old", "new"] if r % 2 == 0 else ["new", "old"]
        for case in args.cases:
            for name in order:
                times.setdefault((case, name), []).append(run(trees[name], case, CASES[case]))
    print(f"| case | old (us/step) | new (us/step) | new / old |   ({args.rounds} rounds)")
    print("|---|---|---|---|")
    for case in args.cases:
        o = statistics.median(times[case, "old"])
        n = statistics.median(times[case, "new"])
        print(f"| {case} | {o:.1f} | {n:.1f} | {n / o:.3f} |")


if __name__ == "__main__":
    main()
