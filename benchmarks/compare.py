"""Side-by-side step times of two source trees (e.g. a release and the working tree).

``python -m benchmarks.compare --old PATH --new PATH [--rounds 15] [--pairs 3]`` times the
cases that a change of the simulation core must not slow down:

- ``parallel n=16``: ``voronoi_coverage_v0.parallel_env()`` (paper-fig1, 16 agents) step
  with random actions, default infos of each tree (fixed-shape in the new one);
- ``parallel n=16 ragged infos``: the same with the release's variable-length infos in
  both trees (``info_level="ragged"`` where it exists);
- ``vector B=256 n=16 1 thread`` / ``2 threads``: ``VectorCoverageEnv(256)`` on paper-fig1
  (its Gaussian) with ``parallel=False`` / ``True``;
- ``parallel n=1024``: the parallel env with 1024 agents (``ragged infos``: as above);
- ``partition n=16`` (only with ``--cases``): ``geometry.partition`` alone, as the parallel
  env calls it on paper-fig1 (its fixed rule, no circles or rates), on 8 random
  configurations in turn: the compiled part of the n = 16 step; ``partition n=16 tol=1e-6``
  the same under error control (the Gaussian's edge integrals; trees after the release).

A shared machine's speed can drift by up to 2x within minutes, so each case runs in two
persistent worker processes, one per tree (its own ``PYTHONPATH`` and ``NUMBA_CACHE_DIR``),
that build the env once and then time short bursts of steps (about 0.1 s) on request, four
per round in the order old, new, new, old (the next round new, old, old, new): a drift of
the machine that is linear over a round cancels in the round's ratio. A worker keeps its
luck for its lifetime (the threaded case once measured 1.12 and then 1.01 with two fresh
pairs, each with tight quartiles), so the rounds are split over ``--pairs`` (3) fresh pairs
of workers in turn. The table
gives per case the median over rounds of each tree's time per step (CPU microseconds for
the parallel env, wall microseconds for the vector env, whose threads' CPU time would
double count), the median and the quartiles of the per-round ratio new / old (the figure to
read), each pair's median ratio, and each tree's fastest round.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import textwrap
from pathlib import Path

from benchmarks.partition_compare import CONFIGS

WORKER = r"""
import json, sys, time
import numpy as np
case = sys.argv[1]
rng = np.random.default_rng(0)
if case.startswith("parallel"):
    from coverage_env import voronoi_coverage_v0
    from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv
    n = int(case.split("=")[1].split()[0])
    # "ragged infos": the release's infos (variable-length neighbours) in both trees
    level = "ragged" if case.endswith("ragged infos") and "ragged" in getattr(
        VoronoiCoverageEnv, "INFO_LEVELS", ()) else "full"
    env = voronoi_coverage_v0.parallel_env(n_agents=n, max_cycles=10**9, info_level=level)
    env.reset(seed=0)
    names = env.possible_agents
    acts = [dict(zip(names, a)) for a in rng.uniform(-1, 1, (64, n, 2)).astype(np.float32)]
    clock = time.process_time
    def step(k):
        env.step(acts[k % 64])
elif case.startswith("partition"):
    import inspect
    from coverage_env import ConvexPolygon, geometry
    from coverage_env.densities import Gaussian
    n = int(case.split("=")[1].split()[0])
    Q = ConvexPolygon.paper_fig1()
    dens = Gaussian((0.35, 0.25), 0.1)
    kw = {"compute_mec": False, "compute_rates": False}
    tol = float(case.split("tol=")[1]) if "tol=" in case else float("inf")
    if "tol" in inspect.signature(geometry.partition).parameters:
        kw["tol"] = tol  # inf: the release's only rule, as paper-fig1 runs it
    elif tol != float("inf"):
        raise SystemExit(f"{case}: this tree's partition has no tol")
    CONFIGS
    clock = time.process_time
    def step(k):
        geometry.partition(confs[k % 8], Q, dens, 0.0, **kw)
else:
    from coverage_env.vector import VectorCoverageEnv
    threads = case.endswith("2 threads")
    venv = VectorCoverageEnv(256, scenario="paper-fig1", n_agents=16, parallel=threads)
    venv.reset(seed=0)
    acts = rng.uniform(-1, 1, (16, 256, 16, 2))
    clock = time.perf_counter
    def step(k):
        venv.step(acts[k % 16])
for k in range(20):
    step(k)
k = 0
for line in sys.stdin:
    steps = int(line)
    t0 = clock()
    for _ in range(steps):
        step(k)
        k += 1
    print(json.dumps({"us": (clock() - t0) / steps * 1e6}), flush=True)
""".replace("    CONFIGS\n", textwrap.indent(CONFIGS.lstrip("\n"), "    "))

# steps per round and tree (about 0.3 s: two bursts of a third of it, see compare)
CASES = {
    "parallel n=16": 2000,
    "parallel n=16 ragged infos": 2000,
    "vector B=256 n=16 1 thread": 16,
    "vector B=256 n=16 2 threads": 24,
    "parallel n=1024": 30,
    "parallel n=1024 ragged infos": 30,
    "partition n=16": 6000,
    "partition n=16 tol=1e-6": 6000,
}
DEFAULT_CASES = [c for c in CASES if not c.startswith("partition")]


def _worker(tree: Path, case: str) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["NUMBA_CACHE_DIR"] = str(tree / ".numba_cache")
    env["COVERAGE_ENV_NUM_THREADS"] = "2"
    return subprocess.Popen(
        [sys.executable, "-c", WORKER, case],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=str(tree),
    )


def _burst(proc: subprocess.Popen, steps: int) -> float:
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write(f"{steps}\n")
    proc.stdin.flush()
    line = proc.stdout.readline()
    if not line:
        raise RuntimeError(f"worker exited with {proc.wait()}")
    return float(json.loads(line)["us"])


def compare(
    trees: dict[str, Path], case: str, rounds: int, pairs: int = 3
) -> tuple[list[float], list[float], list[float]]:
    """Per-round times (old, new) of one case and each pair's median ratio: ``pairs`` pairs
    of fresh workers in turn, each pair the two trees' bursts interleaved over its share of
    the rounds (a process keeps its luck, e.g. where its threads run, for its lifetime: one
    pair alone measured the same two trees 1.12 and 1.01 apart, each with tight
    quartiles)."""
    old: list[float] = []
    new: list[float] = []
    per_pair: list[float] = []
    for k in range(pairs):
        share = rounds // pairs + (1 if k < rounds % pairs else 0)
        if share > 0:
            a, b = _compare_pair(trees, case, share)
            old += a
            new += b
            per_pair.append(statistics.median(y / x for x, y in zip(a, b)))
    return old, new, per_pair


def _compare_pair(
    trees: dict[str, Path], case: str, rounds: int
) -> tuple[list[float], list[float]]:
    """Per-round times (old, new) of one case, the bursts of two workers interleaved."""
    procs = {name: _worker(tree, case) for name, tree in trees.items()}
    try:
        for proc in procs.values():  # warm: the env built, its kernels loaded
            _burst(proc, max(1, CASES[case] // 4))
        times: dict[str, list[float]] = {"old": [], "new": []}
        steps = max(1, CASES[case] // 3)
        for r in range(rounds):
            # a b b a: a drift that is linear over the round cancels in its ratio
            order = ("old", "new", "new", "old") if r % 2 == 0 else ("new", "old", "old", "new")
            got: dict[str, float] = {"old": 0.0, "new": 0.0}
            for name in order:
                got[name] += 0.5 * _burst(procs[name], steps)
            times["old"].append(got["old"])
            times["new"].append(got["new"])
        return times["old"], times["new"]
    finally:
        for proc in procs.values():
            if proc.stdin is not None:
                proc.stdin.close()
            proc.wait()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.compare", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--old", type=Path, required=True, help="source tree of the old version")
    ap.add_argument("--new", type=Path, default=Path("."), help="source tree of the new one")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--pairs", type=int, default=3, help="fresh worker pairs per case")
    ap.add_argument("--cases", nargs="+", default=DEFAULT_CASES, choices=list(CASES))
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be at least 1, got {args.rounds}")
    if not 1 <= args.pairs <= args.rounds:
        ap.error(f"--pairs must be between 1 and --rounds, got {args.pairs}")
    trees = {"old": args.old.resolve(), "new": args.new.resolve()}
    print(
        f"| case | old (us/step) | new (us/step) | new / old: median | quartiles | per pair "
        f"| fastest old / new |   ({args.rounds} rounds, {args.pairs} worker pairs)"
    )
    print("|---|---|---|---|---|---|---|")
    for case in args.cases:
        old, new, per_pair = compare(trees, case, args.rounds, args.pairs)
        ratios = sorted(b / a for a, b in zip(old, new))
        q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else ratios * 3
        print(
            f"| {case} | {statistics.median(old):.1f} | {statistics.median(new):.1f} "
            f"| {statistics.median(ratios):.3f} | {q[0]:.3f} - {q[2]:.3f} "
            f"| {' '.join(f'{r:.3f}' for r in per_pair)} "
            f"| {min(old):.1f} / {min(new):.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
