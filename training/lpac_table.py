"""Per-seed table of an LPAC policy beside the knowledge-aware baselines (issue goals a, b, e).

Usage
-----
    python -m training.lpac_table --model training/models/lpac_gnn --scenario lpac --seeds 20
    python -m training.lpac_table --model training/models/lpac_gnn --scenario lpac --features 16
    python -m training.lpac_table merge A.json,B.json [POLICY.json]

For every seed it runs the policy, ``clairvoyant``, ``centralized_cvt`` (unknown importance 0,
CoverageControl's default, and ``--explore`` values, e.g. 0.1, 0.5) and
``decentralized_cvt`` on the same instance (the env's own draw for that seed), and prints the
normalized cost H_V(T) / H_V(0) of each, then the mean, std and how many seeds the policy
ends below each baseline. Writes the rows as JSON to ``--out``.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines._cli import RESULTS, write_json


@dataclass
class Args:
    """Score an LPAC policy per seed beside the knowledge-aware baselines."""

    model: str = "training/models/lpac_gnn"
    """folder (or model.pt) of a training.lpac policy"""
    scenario: str = "lpac"
    """sensed scenario"""
    seeds: int = 20
    """number of seeds"""
    seed_offset: int = 0
    """first seed (seeds seed_offset .. seed_offset + seeds - 1)"""
    features: int | None = None
    """number of normal features of the draw (none: the scenario's)"""
    n_agents: int | None = None
    """team size (none: the scenario's)"""
    explore: str = "0.1,0.5"
    """extra unknown_importance values of centralized_cvt (comma-separated; empty: none)"""
    baselines: bool = True
    """run the baselines (off: the policy only)"""
    out: str | None = None
    """JSON output (none: results/lpac_table/<scenario>[_f<features>][_n<n>].json)"""
    figure: bool = True
    """also write <out>.png: mean normalized cost over time per controller, and the policy's
    final configuration on the first seed (its explored area over the density)"""


def run(args: Args) -> dict[str, Any]:
    import torch

    from baselines.controllers import make_controller
    from baselines.rollout import rollout
    from coverage_env import voronoi_coverage_v0
    from coverage_env.scenarios import NormalFeatureDraw, get_scenario
    from training.evaluate import ObservationTap
    from training.lpac import LPACPolicy

    torch.set_num_threads(1)
    policy = LPACPolicy.load(args.model)
    kw: dict[str, Any] = {"scenario": args.scenario, "observation": "maps"}
    if args.n_agents is not None:
        kw["n_agents"] = args.n_agents
    if args.features is not None:
        draw = get_scenario(args.scenario).sample_density
        if not isinstance(draw, NormalFeatureDraw):
            raise ValueError(
                f"--features needs a NormalFeatureDraw scenario, not {args.scenario!r}"
            )
        kw["density"] = NormalFeatureDraw(
            side=draw.side, n=args.features, sigma=draw.sigma, scale=draw.scale,
            truncation=draw.truncation,
        )  # fmt: skip
    env = ObservationTap(voronoi_coverage_v0.parallel_env(**kw))
    policy.check_env(env.env)
    actors: list[tuple[str, Any]] = [("lpac", policy.controller(env))]
    if args.baselines:
        actors += [("clairvoyant", make_controller("clairvoyant"))]
        actors += [("centralized_cvt", make_controller("centralized_cvt"))]
        for u in [float(x) for x in args.explore.split(",") if x.strip()]:
            actors += [
                (
                    f"centralized_cvt u={u:g}",
                    make_controller("centralized_cvt", unknown_importance=u),
                )
            ]
        actors += [("decentralized_cvt", make_controller("decentralized_cvt"))]
    rows: list[dict[str, Any]] = []
    wall: dict[str, float] = {}
    curves: dict[str, list[np.ndarray]] = {}
    final: dict[str, Any] = {}
    for s in range(args.seed_offset, args.seed_offset + args.seeds):
        row: dict[str, Any] = {"seed": s}
        for name, ctrl in actors:
            t0 = time.perf_counter()
            r = rollout(env, ctrl, seed=s)
            wall[name] = wall.get(name, 0.0) + time.perf_counter() - t0
            row[name] = float(r.cost[-1] / r.cost[0])
            curves.setdefault(name, []).append(r.cost / r.cost[0])
            if s == args.seed_offset and name == "lpac":
                final = {
                    "positions": r.positions[-1], "known": env.env.knowledge_maps.any(0),
                    "phi": env.env.density_pixels, "raster": env.env.knowledge_raster,
                    "times": r.times,
                }  # fmt: skip
        rows.append(row)
        print("  ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()),
              flush=True)  # fmt: skip
    names = [n for n, _ in actors]
    summary = summarise(rows, names, {n: wall[n] / len(rows) for n in names})
    last = args.seed_offset + args.seeds - 1
    print(f"\n{args.scenario} (features {args.features or 'default'}, "
          f"seeds {args.seed_offset}..{last}, {env.env.max_cycles} steps)")  # fmt: skip
    print_table(summary, len(rows))
    res = {"args": asdict(args), "env_kwargs": {k: repr(v) for k, v in kw.items()},
           "rows": rows, "summary": summary}  # fmt: skip
    stem = args.scenario + (f"_f{args.features}" if args.features else "")
    stem += f"_n{args.n_agents}" if args.n_agents else ""
    stem += f"_s{args.seed_offset}" if args.seed_offset else ""
    out = Path(args.out) if args.out else RESULTS / "lpac_table" / f"{stem}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, res)  # null where a value is undefined
    print(f"wrote {out}")
    if args.figure:
        _figure(out.with_suffix(".png"), curves, final, f"{stem}, seeds {args.seed_offset}..{last}")
        print(f"wrote {out.with_suffix('.png')}")
    return res


def summarise(rows: list[dict[str, Any]], names: list[str], s_per_episode: dict[str, float]):
    """Mean, std and the number of seeds the policy (column ``lpac``) ends below each."""
    out = {}
    for n in names:
        v = np.array([r[n] for r in rows if n in r])
        both = [r for r in rows if n in r and "lpac" in r]
        out[n] = {
            "mean": float(v.mean()), "std": float(v.std()),
            "policy_below_on": int(sum(r["lpac"] < r[n] for r in both)), "seeds": len(both),
            "s_per_episode": s_per_episode.get(n, float("nan")),
        }  # fmt: skip
    return out


def print_table(summary: dict[str, Any], n_rows: int) -> None:
    print("| controller | normalized cost (mean +- std) | lpac below it on | s / episode |")
    print("|---|---|---|---|")
    for n, m in summary.items():
        print(f"| {n} | {m['mean']:.3f} +- {m['std']:.3f} | {m['policy_below_on']} / {m['seeds']} "
              f"| {m['s_per_episode']:.1f} |")  # fmt: skip


def merge(paths: list[str], policy_from: str | None = None) -> dict[str, Any]:
    """One table from several runs' JSON (seed ranges of one setting); with ``policy_from``,
    the ``lpac`` column of that JSON replaces the policy's (another training seed scored on
    the same instances)."""
    rows: dict[int, dict[str, Any]] = {}
    for p in paths:
        for r in json.loads(Path(p).read_text())["rows"]:
            rows.setdefault(r["seed"], {}).update(r)
    if policy_from:
        for r in json.loads(Path(policy_from).read_text())["rows"]:
            if r["seed"] in rows:
                rows[r["seed"]]["lpac"] = r["lpac"]
    ordered = [rows[k] for k in sorted(rows)]
    names = list(dict.fromkeys(k for r in ordered for k in r if k != "seed"))  # every column
    summary = summarise(ordered, names, {})
    print_table(summary, len(ordered))
    return {"rows": ordered, "summary": summary}


def _figure(path: Path, curves: dict[str, list[np.ndarray]], final: dict[str, Any], title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5))
    t = final["times"]
    for name, cs in curves.items():
        w = min(c.size for c in cs)
        m = np.mean([c[:w] for c in cs], 0)
        ax.plot(t[:w], m, lw=2.2 if name == "lpac" else 1.2, label=name)
    ax.set_xlabel("t")
    ax.set_ylabel("H_V(t) / H_V(0), mean over seeds")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    ras = final["raster"]
    H, W = final["phi"].shape
    (x0, y0), h = ras.origin, ras.pixel
    ext = (x0, x0 + W * h, y0, y0 + H * h)
    bx.imshow(final["phi"], origin="lower", extent=ext, cmap="Greys")
    bx.imshow(np.where(final["known"], 1.0, np.nan), origin="lower", extent=ext, cmap="autumn",
              alpha=0.35, vmin=0, vmax=1)  # fmt: skip
    p = final["positions"]
    bx.scatter(p[:, 0], p[:, 1], s=14, c="tab:blue")
    bx.set_title("lpac policy, first seed, final: density (grey), explored (yellow)")
    bx.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    import sys

    from baselines._cli import BadArguments
    from training.cli import parse_args, usage_error

    rest = list(sys.argv[1:] if argv is None else argv)
    if rest and rest[0] == "merge":  # merge A.json,B.json [POLICY.json]
        if len(rest) not in (2, 3):
            print(
                "usage: python -m training.lpac_table merge A.json,B.json [POLICY.json]\n"
                "python -m training.lpac_table: error: merge takes the runs' JSON files "
                "(comma-separated) and optionally a policy's",
                file=sys.stderr,
            )
            raise BadArguments("merge takes A.json,B.json [POLICY.json]")
        return merge(rest[1].split(","), rest[2] if len(rest) == 3 else None)
    try:
        return run(parse_args(Args, argv))
    except ValueError as e:
        usage_error(Args, e)


if __name__ == "__main__":
    main()
