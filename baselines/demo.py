"""A short demo: the continuous-time Lloyd descent (eq. (4)) on the paper's Figure 1 task.

Command line::

    python -m baselines.demo [--controller lloyd] [--n-agents 16] [--seed 0] [--out results/demo]

runs one episode of ``voronoi_coverage_v0`` (scenario ``paper-fig1``: Gaussian density on
an irregular convex polygon, agents starting clustered in a corner), prints how the
locational cost H_V = H_V,1 + H_V,2 and the covering radius evolve, compares the final
cost with the near-optimal reference H*, and writes a three-panel picture (initial
partition, trajectories, final partition) like the paper's Figure 1. Bad arguments and an
unwritable ``--out`` are reported (exit code 2) before the episode runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np

from baselines._cli import check_output_dir
from baselines.controllers import CONTROLLERS, make_controller
from baselines.optimal import optimal_cost
from baselines.plotting import import_pyplot, three_panel_figure
from baselines.rollout import rollout

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo (see the module docstring); returns the process exit code."""
    p = argparse.ArgumentParser(prog="python -m baselines.demo", description=__doc__.split("\n")[0])
    p.add_argument("--controller", default="lloyd", choices=list(CONTROLLERS))
    p.add_argument("--scenario", default="paper-fig1")
    p.add_argument("--n-agents", type=int, default=None, help="default: the scenario's (16)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/demo", help="output folder for the PNG")
    a = p.parse_args(argv)

    from coverage_env import voronoi_coverage_v0

    t0 = time.perf_counter()
    ctrl = make_controller(a.controller)
    try:
        out = check_output_dir(a.out)
        if not ctrl.supported_dynamics:
            raise ValueError(
                f"controller {a.controller!r} supports none of the registered dynamics"
            )
        env = voronoi_coverage_v0.parallel_env(
            scenario=a.scenario,
            n_agents=a.n_agents,
            dynamics=ctrl.supported_dynamics[0],
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    r = rollout(env, ctrl, seed=a.seed)
    cfg = env.config
    n = len(env.possible_agents)
    t_opt = 0.0 if cfg.density.is_static else float(r.times[-1])
    h_star = optimal_cost(cfg.domain, cfg.density, n, t=t_opt, n_starts=4).cost

    print(
        f"{a.controller} on {a.scenario}: n = {n}, dt = {cfg.dt}, {r.steps} steps, "
        f"seed {a.seed}, dynamics {r.dynamics}"
    )
    cols = ("step", "t", "H_V", "H_V,1", "H_V,2", "gap to H* %", "max ||p - C||", "cov. radius")
    print("  ".join(f"{c:>13}" for c in cols))
    marks = sorted({0, 5, 10, 20, 50, 100, r.steps} & set(range(r.steps + 1)))
    for k in marks:
        h, h1 = r.cost[k], r.cost_lower_bound[k]
        row = (
            f"{k:13d}",
            f"{r.times[k]:13.2f}",
            f"{h:13.6f}",
            f"{h1:13.6f}",
            f"{h - h1:13.3e}",
            f"{100 * (h - h_star) / h_star:13.2f}",
            f"{r.centroid_distance[k].max():13.3e}",
            f"{r.covering_radius[k]:13.4f}",
        )
        print("  ".join(row))
    print(f"H* (multi-start Lloyd + L-BFGS-B) = {h_star:.6f}")

    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{a.controller}_{a.scenario}.png"
    dens = cfg.density
    marks_pts = np.asarray(dens.mean)[None, :] if hasattr(dens, "mean") else None
    fig = three_panel_figure(
        cfg.domain,
        dens,
        r.positions,
        times=r.times,
        alive=r.alive,
        title=f"{a.controller} on {a.scenario} (n = {n})",
        caption=(
            f"H_V: {r.cost[0]:.4f} -> {r.final_cost:.5f} (H* = {h_star:.5f}); grey: density, "
            "hollow circles: initial positions, dots: final positions."
        ),
        marks=marks_pts,
    )
    fig.savefig(path, dpi=120)
    import_pyplot().close(fig)
    print(f"wrote {path}  ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
