"""Score a shipped policy on domains and densities it never saw in training.

Usage (from the repository root): ``PYTHONPATH=. python training/models/score_unseen.py lloyd_clone``
(environment: MODELS folder, NSEEDS, SIZES). Writes ``score__unseen.md`` / ``.json`` beside the model.
"""

import json
import os
import sys
import time

import torch

from coverage_env.densities import Gaussian, GaussianMixture
from coverage_env.domain import ConvexPolygon
from training.score import format_score_table, load_policy, score_policy

torch.set_num_threads(1)

name = sys.argv[1]
root = os.environ.get("MODELS", "training/models")
nseeds = int(os.environ.get("NSEEDS", "10"))
sizes = [int(s) for s in os.environ.get("SIZES", "16,32").split(",")]
model, base = load_policy(f"{root}/{name}/model.zip")
cases = {
    "hexagon r=3 at (10, -4), two Gaussian bumps": {
        "domain": ConvexPolygon.regular(6, radius=3.0, center=(10.0, -4.0)),
        "density": GaussianMixture([[9.0, -4.5], [11.5, -2.5]], covs=0.6, weights=[1.0, 0.6]),
        "max_speed": 1.0,
        "initial_positions": "uniform",
    },
    "triangle (0,0),(4,0),(1,3), Gaussian at (1.5, 1)": {
        "domain": ConvexPolygon([[0.0, 0.0], [4.0, 0.0], [1.0, 3.0]]),
        "density": Gaussian(mean=(1.5, 1.0), cov=0.3),
        "max_speed": 1.0,
        "initial_positions": "clustered",
    },
}
t0 = time.perf_counter()
out: dict[str, object] = {}
tables: list[str] = []
for label, kw in cases.items():
    res = score_policy(
        model, base, ["uniform"], sizes, seeds=list(range(nseeds)), label=name, env_overrides=kw
    )
    out[label] = res
    tables.append(format_score_table(res).replace("| uniform |", f"| {label} |"))
    print(tables[-1], flush=True)
out["wall_s"] = time.perf_counter() - t0
with open(f"{root}/{name}/score__unseen.json", "w") as fh:
    json.dump(out, fh, default=str)
with open(f"{root}/{name}/score__unseen.md", "w") as fh:
    fh.write("\n\n".join(tables) + "\n")
print("wall", out["wall_s"])
