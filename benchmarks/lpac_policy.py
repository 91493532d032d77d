"""Inference cost of the LPAC policy (training.lpac) beside the env step it drives.

    python -m benchmarks.lpac_policy [--model training/models/lpac_gnn] [--repeats 30]

Rows, all measured in this run (CPU time of this process, median of repeats, torch on one
thread): the policy's forward pass for one team of n = 32 and n = 64 and for B = 16 teams of
32 at once (batched over agents and envs), the ``lpac`` env step with ``observation="maps"``
(random actions), and ``clairvoyant``'s action (the expert it imitates). Without a trained
model an untrained network of the default shape is timed (the cost does not depend on the
weights).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def _median_cpu(fn, repeats: int) -> float:
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return float(np.median(out))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.lpac_policy", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--model", default="training/models/lpac_gnn")
    ap.add_argument("--repeats", type=int, default=30)
    a = ap.parse_args(argv)
    if a.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {a.repeats}")
    import torch

    from baselines.controllers import make_controller
    from coverage_env import voronoi_coverage_v0
    from training.lpac import LPACPolicy

    torch.set_num_threads(1)
    pol = LPACPolicy.load(a.model) if Path(a.model, "model.pt").exists() else LPACPolicy()
    rng = np.random.default_rng(0)
    rows = []
    for B, n, side in [(1, 32, 1024.0), (1, 64, 1448.0), (16, 32, 1024.0)]:
        maps = rng.uniform(0, 1, (B, n, 5, 32, 32)).astype(np.float32)
        pos = rng.uniform(0, side, (B, n, 2))
        t = _median_cpu(lambda m=maps, p=pos: pol.act(m, p), a.repeats)
        rows.append((f"policy forward, B = {B}, n = {n}", t, t / (B * n)))
    env = voronoi_coverage_v0.parallel_env(scenario="lpac", observation="maps")
    env.reset(seed=0)
    acts = {ag: np.zeros(2, np.float32) for ag in env.agents}

    def step() -> None:
        for ag in acts:
            acts[ag] = rng.uniform(-1, 1, 2).astype(np.float32)
        env.step(acts)

    t = _median_cpu(step, a.repeats)
    rows.append(("env.step lpac (observation='maps'), n = 32", t, t / 32))
    expert = make_controller("clairvoyant")
    expert.reset(0)
    expert.bind(env)
    t = _median_cpu(lambda: expert.act(env.agent_views()), a.repeats)
    rows.append(("clairvoyant action, n = 32", t, t / 32))
    print("| case | ms per call | us per agent |")
    print("|---|---|---|")
    for name, t, per in rows:
        print(f"| {name} | {t * 1e3:.2f} | {per * 1e6:.1f} |")


if __name__ == "__main__":
    main()
