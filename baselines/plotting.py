"""Matplotlib drawing of partitions and trajectories in the style of the paper's figures.

Each of the paper's Figures 1-4 has three panels: the initial configuration and its
Voronoi partition, the trajectories of the gradient flow, and the final configuration and
partition. :func:`three_panel_figure` draws exactly that from a :class:`~baselines.Rollout`
(or plain arrays); the density is shaded in light grey behind the cells.

matplotlib is imported lazily and always with the non-interactive Agg backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon

__all__ = [
    "import_pyplot",
    "draw_density",
    "draw_partition",
    "draw_trajectories",
    "three_panel_figure",
    "snapshot_figure",
    "TRACKING_COMPARISON_CAPTION",
    "tracking_comparison_runs",
    "tracking_error_figure",
]

if TYPE_CHECKING:
    from baselines.rollout import Rollout

_F = NDArray[np.float64]


def import_pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (error message names the extra to install)."""
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise ImportError("plotting needs matplotlib: pip install 'coverage-env[render]'") from e
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _outline(ax: Any, verts: _F, **kw: Any) -> None:
    v = np.vstack([verts, verts[:1]])
    ax.plot(v[:, 0], v[:, 1], **kw)


def draw_density(
    ax: Any, domain: ConvexPolygon, density: Density | None, t: float = 0.0, *, res: int = 240
) -> None:
    """Shade phi(., t) over Q in light grey (darker = more density), masked to Q."""
    density = as_density(density)
    xmin, ymin, xmax, ymax = domain.bounds
    xs = np.linspace(xmin, xmax, res)
    ys = np.linspace(ymin, ymax, res)
    gx, gy = np.meshgrid(xs, ys)
    q = np.stack([gx.ravel(), gy.ravel()], axis=1)
    z = np.asarray(density(q, t), dtype=np.float64).reshape(res, res)
    inside = domain.contains(q, tol=0.0).reshape(res, res)
    top = float(z[inside].max()) if inside.any() else 1.0
    z = np.where(inside, z / (top if top > 0 else 1.0), np.nan)
    ax.imshow(
        z,
        origin="lower",
        extent=(xmin, xmax, ymin, ymax),
        cmap="Greys",
        vmin=0.0,
        vmax=2.2,  # keep the darkest shade a light grey so cells stay readable
        interpolation="bilinear",
        zorder=0,
    )


def draw_partition(
    ax: Any,
    domain: ConvexPolygon,
    points: _F,
    density: Density | None = None,
    t: float = 0.0,
    *,
    show_centroids: bool = False,
    marker: str = "o",
    color: str = "black",
) -> None:
    """Draw the bounded Voronoi cells of ``points`` (n, 2) and the generators."""
    from coverage_env.geometry import partition

    part = partition(points, domain, density, t, compute_mec=False, compute_rates=False)
    for cell in part.cells:
        if cell.shape[0] >= 3:
            _outline(ax, cell, color="0.25", lw=0.7, zorder=2)
    _outline(ax, domain.vertices, color="black", lw=1.6, zorder=3)
    ax.plot(points[:, 0], points[:, 1], marker, color=color, ms=4, zorder=5, ls="none")
    if show_centroids:
        ax.plot(part.centroid[:, 0], part.centroid[:, 1], "x", color="tab:red", ms=4, zorder=4)


def draw_trajectories(
    ax: Any,
    positions: _F,
    alive: NDArray[np.bool_] | None = None,
    *,
    color: str = "tab:blue",
) -> None:
    """Draw the paths of ``positions`` (T + 1, n, 2): start as a hollow circle, end as a dot.
    ``alive`` (T + 1, n) limits each path to the steps where the agent was alive."""
    n = positions.shape[1]
    for i in range(n):
        path = positions[:, i]
        if alive is not None:
            path = path[alive[:, i]]
        if path.shape[0] == 0:
            continue
        ax.plot(path[:, 0], path[:, 1], "-", color=color, lw=1.0, zorder=3)
        ax.plot(path[0, 0], path[0, 1], "o", mfc="white", mec="black", ms=4, zorder=5)
        ax.plot(path[-1, 0], path[-1, 1], "o", color="black", ms=4, zorder=6)


def _frame(ax: Any, domain: ConvexPolygon) -> None:
    xmin, ymin, xmax, ymax = domain.bounds
    pad = 0.04 * domain.diameter
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)


def three_panel_figure(
    domain: ConvexPolygon,
    density: Density | None,
    positions: _F,
    *,
    times: Sequence[float] | _F | None = None,
    alive: NDArray[np.bool_] | None = None,
    title: str = "",
    caption: str = "",
    marks: _F | None = None,
    path_marks: _F | None = None,
    shade_time: float | None = None,
    headings: _F | None = None,
) -> Any:
    """The paper's three-panel figure: initial partition, trajectories, final partition.

    Parameters
    ----------
    positions : (T + 1, n, 2) agent positions over time.
    times : (T + 1,) times (densities are drawn at the first / last time in the outer
        panels, at ``shade_time`` or the last time in the middle one).
    alive : (T + 1, n) mask of live agents.
    marks : (m, 2) points drawn as grey dots (e.g. the centre of a Gaussian).
    path_marks : (k, 2) a curve drawn dashed in the middle panel (e.g. a target path).
    headings : (T + 1, n) unicycle headings, drawn as arrows in the outer panels.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = import_pyplot()
    t0 = 0.0 if times is None else float(times[0])
    t1 = 0.0 if times is None else float(times[-1])
    fig, axes = plt.subplots(1, 3, figsize=(11.5, 4.0))
    first_alive = slice(None) if alive is None else alive[0]
    last_alive = slice(None) if alive is None else alive[-1]
    panels = [
        ("initial configuration", t0, positions[0][first_alive], 0),
        ("gradient flow", t1 if shade_time is None else shade_time, None, None),
        ("final configuration", t1, positions[-1][last_alive], -1),
    ]
    for ax, (name, t, pts, k) in zip(axes, panels):
        draw_density(ax, domain, density, t)
        if pts is not None:
            draw_partition(ax, domain, pts, density, t)
            if headings is not None and k is not None:
                th = headings[k][first_alive if k == 0 else last_alive]
                ln = 0.04 * domain.diameter
                ax.quiver(
                    pts[:, 0],
                    pts[:, 1],
                    ln * np.cos(th),
                    ln * np.sin(th),
                    angles="xy",
                    scale_units="xy",
                    scale=1.0,
                    width=0.006,
                    color="tab:red",
                    zorder=6,
                )
        else:
            _outline(ax, domain.vertices, color="black", lw=1.6, zorder=3)
            draw_trajectories(ax, positions, alive)
            if path_marks is not None:
                ax.plot(path_marks[:, 0], path_marks[:, 1], "--", color="0.45", lw=1.0, zorder=2)
        if marks is not None:
            ax.plot(marks[:, 0], marks[:, 1], "o", color="0.55", ms=7, zorder=4)
        _frame(ax, domain)
        ax.set_title(name, fontsize=10)
    if title:
        fig.suptitle(title, fontsize=12)
    if caption:
        fig.text(0.5, 0.02, caption, ha="center", va="bottom", fontsize=8.5, wrap=True)
    fig.tight_layout(rect=(0, 0.07 if caption else 0, 1, 0.94 if title else 1))
    return fig


def snapshot_figure(
    domain: ConvexPolygon,
    density: Density | None,
    positions: _F,
    times: _F,
    snapshots: Sequence[int] | NDArray[np.integer],
    *,
    trail: int = 20,
    title: str = "",
    caption: str = "",
    target: Any = None,
    path_marks: _F | None = None,
) -> Any:
    """Partitions at several steps of a time-varying run, each with the density at that
    time, the agents' last ``trail`` steps and (``target(t) -> (2,)``) the target.

    Parameters
    ----------
    positions : (T + 1, n, 2); times : (T + 1,); snapshots : step indices to draw.
    path_marks : (k, 2) a curve drawn dashed in every panel (e.g. the target's path).
    """
    plt = import_pyplot()
    fig, axes = plt.subplots(1, len(snapshots), figsize=(3.9 * len(snapshots), 4.0))
    axes = np.atleast_1d(axes)
    for ax, k in zip(axes, snapshots):
        t = float(times[k])
        draw_density(ax, domain, density, t)
        if path_marks is not None:
            ax.plot(path_marks[:, 0], path_marks[:, 1], "--", color="0.45", lw=1.0, zorder=2)
        lo = max(0, k - trail)
        for i in range(positions.shape[1]):
            seg = positions[lo : k + 1, i]
            ax.plot(seg[:, 0], seg[:, 1], "-", color="tab:blue", lw=1.2, zorder=4)
        draw_partition(ax, domain, positions[k], density, t)
        if target is not None:
            q = np.asarray(target(t), dtype=np.float64)
            ax.plot(q[0], q[1], "o", color="0.45", ms=8, zorder=4)
        _frame(ax, domain)
        ax.set_title(f"t = {t:.1f}", fontsize=10)
    if title:
        fig.suptitle(title, fontsize=12)
    if caption:
        fig.text(0.5, 0.02, caption, ha="center", va="bottom", fontsize=8.5, wrap=True)
    fig.tight_layout(rect=(0, 0.07 if caption else 0, 1, 0.94 if title else 1))
    return fig


TRACKING_LAWS = ("tracking", "distributed_tracking", "exact_tracking")
TRACKING_COMPARISON_CAPTION = (
    "H_V,2 of law (6), the distributed law p_dot = (I + dC/dP)(C_dot - k (p - C)) and exact "
    "tracking (I - dC/dP) p_dot = C_dot - k (p - C); k = 1, dt = 0.02, no saturation, "
    "centroidal start. On the circle the tracked centroidal configuration nearly loses "
    "stability near t = 1.8 (I - dC/dP close to singular), and exact tracking falls off it."
)


def tracking_comparison_runs(
    *, k: float = 1.0, dt: float = 0.02, t_end: float = 5.0, seed: int = 0
) -> list[tuple[str, dict[str, Rollout]]]:
    """Law (6), the distributed law and exact tracking from a centroidal start, no
    saturation, on two ``moving-target`` set-ups: a target translating at 0.1 on
    [-2, 2] x [-1.5, 1.5] (6 agents) and the scenario's target on a circle (8 agents).

    Parameters
    ----------
    k : feedback gain of every law; dt : step; t_end : duration.
    seed : seed of the uniform start that Lloyd's algorithm makes centroidal.

    Returns
    -------
    [(panel title, {controller name: Rollout})] for :func:`tracking_error_figure`.
    """
    from baselines.controllers import make_controller
    from baselines.optimal import lloyd_fixed_point
    from baselines.rollout import rollout
    from coverage_env import voronoi_coverage_v0
    from coverage_env.densities import MovingTarget
    from coverage_env.scenarios import get_scenario

    sc = get_scenario("moving-target")
    setups = [
        (
            "target translating at 0.1 (6 agents)",
            ConvexPolygon.box(-2.0, -1.5, 2.0, 1.5),
            lambda: MovingTarget.linear((-0.5, 0.0), (0.1, 0.0), k=5.0),
            6,
        ),
        ("the scenario's target on a circle (8 agents)", sc.make_domain(), sc.make_density, 8),
    ]
    steps = int(round(t_end / dt))
    panels = []
    for title, domain, density, n in setups:
        start = domain.sample_uniform(np.random.default_rng(seed), n)
        p0 = lloyd_fixed_point(start, domain, density(), tol=1e-12, max_iter=5000)
        runs = {}
        for name in TRACKING_LAWS:
            env = voronoi_coverage_v0.parallel_env(
                scenario="moving-target", n_agents=n, domain=domain, density=density(),
                initial_positions=p0, dt=dt, max_speed=1e4, max_cycles=steps,
            )  # fmt: skip
            runs[name] = rollout(env, make_controller(name, k=k), seed=seed)
            env.close()
        panels.append((title, runs))
    return panels


def tracking_error_figure(
    panels: Sequence[tuple[str, Mapping[str, Rollout]]],
    *,
    title: str = "Tracking a moving density from a centroidal start",
    caption: str = "",
) -> Any:
    """H_V,2(t) = sum_i M_i ||p_i - C_i||^2 (log scale) of several controllers, one panel per
    set-up (e.g. from :func:`tracking_comparison_runs`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = import_pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 4.2), squeeze=False)
    styles = {
        "tracking": "tab:red",
        "distributed_tracking": "tab:orange",
        "exact_tracking": "tab:blue",
    }
    labels = {
        "tracking": "law (6)",
        "distributed_tracking": "distributed, I + dC/dP",
        "exact_tracking": "exact, (I - dC/dP)^-1",
    }
    for ax, (name, runs) in zip(axes[0], panels):
        for ctrl, r in runs.items():
            h2 = np.maximum(r.cost - r.cost_lower_bound, 1e-16)
            ax.semilogy(r.times, h2, color=styles.get(ctrl), label=labels.get(ctrl, ctrl), lw=1.4)
        ax.set_xlabel("t")
        ax.set_ylabel("H_V,2 = sum M_i ||p_i - C_i||^2")
        ax.set_ylim(1e-16, None)
        ax.set_title(name, fontsize=10)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(title, fontsize=12)
    if caption:
        fig.text(0.5, 0.02, caption, ha="center", va="bottom", fontsize=8.5, wrap=True)
    fig.tight_layout(rect=(0, 0.08 if caption else 0, 1, 0.93 if title else 1))
    return fig


def knowledge_figure(
    env: Any,
    *,
    title: str | None = None,
    caption: str | None = None,
) -> Any:
    """The partial-knowledge task at the env's current step: the true density (grey), the
    part of Q the team has sensed (shaded blue), the agents' observed cells W(p_i, R), the
    communication links (agents within range) and the agents."""
    from coverage_env.knowledge import communication_graph

    plt = import_pyplot()
    cfg = env.config
    kv = env.knowledge()
    if kv is None:
        raise ValueError("knowledge_figure needs an env with knowledge='sensed'")
    fig, ax = plt.subplots(figsize=(6.2, 6.6))
    draw_density(ax, cfg.domain, cfg.density)
    xmin, ymin, xmax, ymax = cfg.domain.bounds
    h = kv.raster.pixel
    H, W = kv.raster.shape
    extent = (
        kv.raster.origin[0],
        kv.raster.origin[0] + W * h,
        kv.raster.origin[1],
        kv.raster.origin[1] + H * h,
    )
    ax.imshow(
        np.where(kv.team, 1.0, np.nan),
        origin="lower",
        extent=extent,
        cmap="Blues",
        vmin=0.0,
        vmax=2.5,
        alpha=0.55,
        interpolation="nearest",
        zorder=1,
    )
    from coverage_env.geometry import sensed_cells

    p = env.positions
    radius = cfg.sensing_radius if isinstance(cfg.sensing_radius, float) else None
    if radius is not None and p.shape[0]:
        verts, offs = sensed_cells(p, cfg.domain, radius)[:2]
        for i in range(p.shape[0]):
            cell = verts[offs[i] : offs[i + 1]]
            if cell.shape[0] >= 3:
                _outline(ax, cell, color="0.3", lw=0.6, zorder=2)
    adj = communication_graph(p, radius)
    for i, j in zip(*np.nonzero(np.triu(adj))):
        ax.plot(p[[i, j], 0], p[[i, j], 1], "-", color="tab:orange", lw=0.8, zorder=4)
    _outline(ax, cfg.domain.vertices, color="black", lw=1.6, zorder=3)
    ax.plot(p[:, 0], p[:, 1], "o", color="black", ms=4, zorder=5, ls="none")
    _frame(ax, cfg.domain)
    if title:
        ax.set_title(title, fontsize=10)
    if caption:
        fig.text(0.5, 0.01, caption, ha="center", va="bottom", fontsize=7, wrap=True)
    fig.tight_layout(rect=(0, 0.08 if caption else 0, 1, 1))
    return fig
