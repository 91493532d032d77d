"""Side-by-side times of ``coverage_env.geometry.partition`` in several source trees.

``python -m benchmarks.partition_compare --tree rel=PATH --tree main=PATH --tree new=.
[--rounds 5]`` times, in fresh processes that alternate between the trees (the order
rotates every round), ``partition`` on ``paper-fig1`` (its heptagon and Gaussian) as the
parallel env calls it (``compute_mec=False, compute_rates=False``):

- ``n=16 tol=inf`` / ``n=1024 tol=inf``: the fixed rule (a tree whose ``partition`` has no
  ``tol`` argument, such as the release 58621ec, runs its only rule, the same one);
- ``n=16 tol=1e-6`` / ``n=1024 tol=1e-6``: the default error control (trees without it are
  skipped).

Each process compiles or loads its kernels first (its own ``NUMBA_CACHE_DIR`` per tree),
cycles through 8 fixed random configurations (uniform in the heptagon) in 25 batches and
reports the CPU microseconds per call of its fastest batch (on a shared machine the other
batches mostly measure the neighbours); the table gives the median of those over rounds
and the spread (min .. max).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

# 8 fixed configurations of n agents, uniform in Q (source text: it runs in each tree's
# own process, which may predate it; ``benchmarks.compare`` uses it too)
CONFIGS = r"""
rng = np.random.default_rng(0)
x0, y0, x1, y1 = Q.bounds
confs = []
while len(confs) < 8:
    q = rng.uniform((x0, y0), (x1, y1), (8 * n, 2))
    inside = np.all(q @ np.asarray(Q.edge_normals).T - np.asarray(Q.edge_offsets) < -1e-9, axis=1)
    if inside.sum() >= n:
        confs.append(np.ascontiguousarray(q[inside][:n]))
"""

SNIPPET = r"""
import inspect, json, sys, time
import numpy as np
from coverage_env import ConvexPolygon, geometry
from coverage_env.densities import Gaussian
n, tol, calls = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
Q = ConvexPolygon.paper_fig1()
dens = Gaussian((0.35, 0.25), 0.1)
kw = {"compute_mec": False, "compute_rates": False}
if "tol" in inspect.signature(geometry.partition).parameters:
    kw["tol"] = tol
elif tol != float("inf"):
    print(json.dumps({"us": None}))
    sys.exit(0)
CONFIGS
for c in confs:
    geometry.partition(c, Q, dens, 0.0, **kw)
reps = max(1, calls // (len(confs) * BATCHES))
best = float("inf")
for _ in range(BATCHES):
    t0 = time.process_time()
    for _ in range(reps):
        for c in confs:
            geometry.partition(c, Q, dens, 0.0, **kw)
    best = min(best, (time.process_time() - t0) / (reps * len(confs)))
print(json.dumps({"us": best * 1e6}))
""".replace("BATCHES", "25").replace("CONFIGS\n", CONFIGS.lstrip("\n"))

CASES = {  # (n, tol): calls per process
    (16, float("inf")): 20000,
    (16, 1e-6): 10000,
    (1024, float("inf")): 400,
    (1024, 1e-6): 200,
}


def run(tree: Path, n: int, tol: float, calls: int) -> float | None:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["NUMBA_CACHE_DIR"] = str(tree / ".numba_cache")
    out = subprocess.run(
        [sys.executable, "-c", SNIPPET, str(n), repr(tol), str(calls)],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(tree),
        check=True,
    )
    us = json.loads(out.stdout.strip().splitlines()[-1])["us"]
    return None if us is None else float(us)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.partition_compare", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument(
        "--tree", action="append", required=True, help="NAME=PATH of a source tree (repeat)"
    )
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--scale", type=float, default=1.0, help="multiply the calls per process")
    args = ap.parse_args(argv)
    trees = {}
    for spec in args.tree:
        name, _, path = spec.partition("=")
        trees[name] = Path(path).resolve()
    names = list(trees)
    for tree in trees.values():  # compile or load each tree's kernels once
        for n, tol in CASES:
            run(tree, n, tol, 8)
    times: dict[tuple[tuple[int, float], str], list[float]] = {}
    for r in range(args.rounds):
        order = names[r % len(names) :] + names[: r % len(names)]
        for case, calls in CASES.items():
            for name in order:
                us = run(trees[name], *case, max(8, int(calls * args.scale)))
                if us is not None:
                    times.setdefault((case, name), []).append(us)
    head = " | ".join(f"{k} (us)" for k in names)
    print(
        f"| case | {head} | {names[-1]} / {names[0]} |   ({args.rounds} rounds, median [min..max])"
    )
    print("|---|" + "---|" * (len(names) + 1))
    for case in CASES:
        cells = []
        meds = {}
        for k in names:
            v = times.get((case, k))
            if not v:
                cells.append("-")
                continue
            meds[k] = statistics.median(v)
            cells.append(f"{meds[k]:.1f} [{min(v):.1f}..{max(v):.1f}]")
        ratio = "-"
        if names[0] in meds and names[-1] in meds:
            ratio = f"{meds[names[-1]] / meds[names[0]]:.3f}"
        print(f"| n={case[0]} tol={case[1]:g} | " + " | ".join(cells) + f" | {ratio} |")


if __name__ == "__main__":
    main()
