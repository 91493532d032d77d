"""Regenerate the paper's Figures 1-4, the line formation and the moving-target tracking.

Command line::

    python -m baselines.figures [--out results/figures] [--only fig1,fig4] [--seed 0]

Every figure runs the paper's controller in ``voronoi_coverage_v0`` and draws three panels
like the paper's: initial configuration and Voronoi partition, the trajectories, final
configuration and partition (density shaded in grey; hollow circles are the initial
positions, dots the final ones).

=================== ================== =========================================== ==========
file                scenario           controller                                  paper
=================== ================== =========================================== ==========
fig1_gaussian.png   ``paper-fig1``     continuous-time Lloyd, eq. (4)              Figure 1
fig2_ring.png       ``paper-fig2``     Lloyd on the ellipse ring phi_2             Figure 2
fig3_disk.png       ``paper-fig3``     Lloyd on the elliptic disk phi_3            Figure 3
fig4_unicycle.png   ``paper-fig1``     unicycle law of Section 6 (headings: red)   Figure 4
line_formation.png  ``line``           Lloyd on the line density phi_1             Section 5
moving_target.png   ``moving-target``  feedforward tracking law, eq. (6) (4 times)  Section 5
=================== ================== =========================================== ==========
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines._cli import check_output_dir
from baselines.controllers import Controller, Lloyd, Tracking, Unicycle, make_controller
from baselines.plotting import (
    import_pyplot,
    knowledge_figure,
    snapshot_figure,
    three_panel_figure,
)
from baselines.rollout import Rollout, rollout
from coverage_env.dynamics import dynamics_class

__all__ = ["FIGURES", "make_figure", "main"]


@dataclass(frozen=True)
class FigureSpec:
    """One figure: file name, env settings, controller factory and caption."""

    filename: str
    title: str
    caption: str
    env_kwargs: dict[str, Any]
    controller: Callable[[], Controller]


FIGURES: dict[str, FigureSpec] = {
    "fig1": FigureSpec(
        "fig1_gaussian.png",
        "Figure 1: continuous-time Lloyd descent, Gaussian density",
        "Lloyd (4) on a convex polygon; Gaussian density centred about the grey point. "
        "Left: initial partition; centre: gradient flow; right: final (centroidal) partition.",
        {"scenario": "paper-fig1"},
        Lloyd,
    ),
    "fig2": FigureSpec(
        "fig2_ring.png",
        "Figure 2: coverage with the 'circular' density phi_2",
        "phi_2 = exp(-k (a x^2 + b y^2 - r^2)^2), k = 500, a = 1.4, b = 0.6, r^2 = 0.3: "
        "the agents gather on the ellipse.",
        {"scenario": "paper-fig2"},
        Lloyd,
    ),
    "fig3": FigureSpec(
        "fig3_disk.png",
        "Figure 3: coverage of an ellipsoidal disk (phi_3)",
        "phi_3 = exp(-k SR_k(a x^2 + b y^2 - r^2)), parameters as in Figure 2: "
        "the agents spread uniformly inside the disk.",
        {"scenario": "paper-fig3"},
        Lloyd,
    ),
    "fig4": FigureSpec(
        "fig4_unicycle.png",
        "Figure 4: coverage with mobile wheeled (unicycle) dynamics",
        "Unicycle law of Section 6 (omega = 2k arctan(..), v = -k h.(p - C), heading flip); "
        "environment and density as in Figure 1; red arrows: headings.",
        {"scenario": "paper-fig1", "dynamics": "unicycle"},
        Unicycle,
    ),
    "line": FigureSpec(
        "line_formation.png",
        "Section 5: formation on a line (phi_1)",
        "phi_1 = exp(-k (a x + b y + c)^2) with the line y = x, k = 50: "
        "the agents line up along the diagonal.",
        {"scenario": "line"},
        Lloyd,
    ),
    "tracking": FigureSpec(
        "moving_target.png",
        "Section 5: tracking a moving target with the feedforward law (6)",
        "Target exp(-5 ||q - q_target(t)||^2) (grey dot) moving on the dashed circle; "
        "lines: the last 2.5 s of each path; p_dot = C_dot - (k + M_dot/M)(p - C).",
        {"scenario": "moving-target", "max_cycles": 150},
        Tracking,
    ),
    "lpac": FigureSpec(
        "lpac_decentralized_cvt.png",
        "Partial knowledge (lpac-small): decentralized CVT after 300 steps",
        "Grey: the true density (unknown to the agents); blue: where the team has sensed it "
        "(squares of side 64 around each agent, every step); cells W(p_i, R) from the agents "
        "within the communication range R = 128 (orange links).",
        {"scenario": "lpac-small", "max_cycles": 300},
        lambda: make_controller("decentralized_cvt"),
    ),
    "tracking-exact": FigureSpec(
        "tracking_comparison.png",
        "Tracking laws: H_V,2 from a centroidal start (law (6), distributed, exact)",
        "",
        {},
        Tracking,
    ),
}


def _marks(density: Any, t: float) -> np.ndarray | None:
    if hasattr(density, "mean"):
        return np.asarray(density.mean, dtype=np.float64)[None, :]
    if hasattr(density, "target"):
        return np.asarray(density.target(t), dtype=np.float64)[None, :]
    return None


def make_figure(key: str, out_dir: str | Path, seed: int = 0) -> tuple[Path, Rollout]:
    """Run the rollout of figure ``key`` (see :data:`FIGURES`) and write its PNG."""
    from coverage_env import voronoi_coverage_v0

    if key not in FIGURES:
        raise ValueError(f"unknown figure {key!r}; choose from {', '.join(FIGURES)}")
    spec = FIGURES[key]
    out = Path(out_dir)
    if key == "tracking-exact":  # not one rollout: the three laws side by side
        from baselines.plotting import (
            TRACKING_COMPARISON_CAPTION,
            tracking_comparison_runs,
            tracking_error_figure,
        )

        runs = tracking_comparison_runs(seed=seed)
        fig = tracking_error_figure(runs, caption=TRACKING_COMPARISON_CAPTION)
        out.mkdir(parents=True, exist_ok=True)
        path = out / spec.filename
        fig.savefig(path, dpi=120)
        import_pyplot().close(fig)
        env = voronoi_coverage_v0.parallel_env(scenario="moving-target", max_cycles=1)
        return path, rollout(env, Tracking(), seed=seed)
    env = voronoi_coverage_v0.parallel_env(**spec.env_kwargs)
    r = rollout(env, spec.controller(), seed=seed)
    cfg = env.config
    dens = cfg.density
    path_marks = None
    if hasattr(dens, "target"):
        ts = np.linspace(0.0, float(r.times[-1]), 200)
        path_marks = np.array([dens.target(t) for t in ts])
    caption = (
        f"{spec.caption}\nn = {len(env.possible_agents)}, {r.steps} steps of dt = {cfg.dt}; "
        f"H_V: {r.cost[0]:.4g} -> {r.final_cost:.4g}."
    )
    if env.task.knowledge.sensed:
        caption = (
            f"{spec.caption}\nn = {len(env.possible_agents)}, {r.steps} steps of dt = {cfg.dt}; "
            f"normalized cost {r.final_cost / r.cost[0]:.3f}, explored {env.exploration_ratio:.2f}."
        )
        fig = knowledge_figure(env, title=spec.title, caption=caption)
    elif not dens.is_static and hasattr(dens, "target"):
        snaps = np.linspace(0, r.steps, 4).round().astype(int)
        fig = snapshot_figure(
            cfg.domain,
            dens,
            r.positions,
            r.times,
            snaps,
            trail=25,
            title=spec.title,
            caption=caption,
            target=dens.target,
            path_marks=path_marks,
        )
    else:
        fig = _three(spec, cfg, r, caption, path_marks)
    out.mkdir(parents=True, exist_ok=True)
    path = out / spec.filename
    fig.savefig(path, dpi=120)
    import_pyplot().close(fig)
    env.close()
    return path, r


def _three(spec: FigureSpec, cfg: Any, r: Rollout, caption: str, path_marks: Any) -> Any:
    dens = cfg.density
    return three_panel_figure(
        cfg.domain,
        dens,
        r.positions,
        times=r.times,
        alive=r.alive,
        title=spec.title,
        caption=caption,
        marks=_marks(dens, float(r.times[-1])),
        path_marks=path_marks,
        headings=r.headings if dynamics_class(r.dynamics).heading else None,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m baselines.figures",
        description="Regenerate the paper's figures as PNGs.",
    )
    p.add_argument("--out", default="results/figures")
    p.add_argument(
        "--only", default=",".join(FIGURES), help=f"comma-separated: {', '.join(FIGURES)}"
    )
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    keys = [k.strip() for k in a.only.split(",") if k.strip()]
    bad = [k for k in keys if k not in FIGURES]
    if bad:
        print(
            f"error: unknown figure {bad[0]!r}; choose from {', '.join(FIGURES)}", file=sys.stderr
        )
        return 2
    try:
        check_output_dir(a.out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for k in keys:
        t0 = time.perf_counter()
        path, r = make_figure(k, a.out, seed=a.seed)
        print(
            f"{k:9s} {str(path):40s} H_V {r.cost[0]:.4g} -> {r.final_cost:.4g}  "
            f"({time.perf_counter() - t0:.1f} s)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
