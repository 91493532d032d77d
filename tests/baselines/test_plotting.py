"""The paper-style figures (:mod:`baselines.plotting`): each panel draws what its data holds
(one outline per cell, one path per agent, one curve per controller), with the data it was
given, and the figure is written as an image of the size asked."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from baselines.plotting import (
    draw_partition,
    draw_trajectories,
    import_pyplot,
    knowledge_figure,
    snapshot_figure,
    three_panel_figure,
    tracking_error_figure,
)
from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian
from coverage_env.geometry import partition
from coverage_env.knowledge import communication_graph

SQ = ConvexPolygon.unit_square()
ENV_DEFAULTS = {"scenario": "lpac-small", "n_agents": 5, "max_cycles": 5}


@pytest.fixture
def plt():
    p = import_pyplot()
    yield p
    p.close("all")


def _path(n=4, steps=6, seed=0):
    rng = np.random.default_rng(seed)
    start = rng.uniform(0.1, 0.9, (n, 2))
    end = rng.uniform(0.1, 0.9, (n, 2))
    s = np.linspace(0.0, 1.0, steps + 1)[:, None, None]
    return (1 - s) * start + s * end  # (T + 1, n, 2)


def test_draw_partition_outlines_every_cell_q_and_the_generators(plt):
    p = np.array([[0.2, 0.3], [0.7, 0.2], [0.5, 0.8], [0.85, 0.85]])
    fig, ax = plt.subplots()
    draw_partition(ax, SQ, p, show_centroids=True)
    lines = ax.get_lines()
    part = partition(p, SQ)
    assert len(lines) == len(part.cells) + 3  # cells, Q, generators, centroids
    for line, cell in zip(lines, part.cells):  # each cell closed on its first vertex
        xy = np.c_[line.get_xdata(), line.get_ydata()]
        np.testing.assert_allclose(xy, np.vstack([cell, cell[:1]]))
    np.testing.assert_array_equal(lines[-2].get_xdata(), p[:, 0])
    np.testing.assert_allclose(lines[-1].get_ydata(), part.centroid[:, 1])


def test_draw_trajectories_draws_each_live_path_with_its_ends(plt):
    pos = _path(n=3)
    alive = np.ones(pos.shape[:2], dtype=bool)
    alive[4:, 1] = False  # agent 1 fails after step 3
    fig, ax = plt.subplots()
    draw_trajectories(ax, pos, alive)
    lines = ax.get_lines()
    assert len(lines) == 3 * 3  # path, start, end per agent
    np.testing.assert_array_equal(lines[0].get_xdata(), pos[:, 0, 0])
    np.testing.assert_array_equal(lines[3].get_xdata(), pos[:4, 1, 0])  # the live part
    assert lines[5].get_xdata()[0] == pos[3, 1, 0]  # its end: where it failed


def test_three_panel_figure_is_written_with_its_panels(plt, tmp_path):
    pos = _path(n=4)
    g = Gaussian((0.4, 0.6), 0.2)
    fig = three_panel_figure(
        SQ, g, pos, times=np.arange(7) * 0.1, title="T", caption="C", marks=np.array([[0.4, 0.6]])
    )
    a0, a1, a2 = fig.axes
    assert [a.get_title() for a in fig.axes] == [
        "initial configuration",
        "gradient flow",
        "final configuration",
    ]
    assert all(len(a.images) == 1 for a in fig.axes)  # the density, shaded
    n_cells = len(partition(pos[0], SQ, g).cells)
    assert len(a0.get_lines()) == n_cells + 2 + 1  # cells, Q, generators, the mark
    assert len(a1.get_lines()) == 1 + 3 * 4 + 1  # Q, three per path, the mark
    np.testing.assert_array_equal(a2.get_lines()[-2].get_xdata(), pos[-1, :, 0])
    out = tmp_path / "fig.png"
    fig.savefig(out, dpi=50)
    head = out.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    assert (width, height) == (round(11.5 * 50), round(4.0 * 50))


def test_snapshot_figure_has_one_panel_per_snapshot_at_its_time(plt):
    pos = _path(n=3, steps=10)
    times = np.arange(11) * 0.5
    fig = snapshot_figure(SQ, None, pos, times, [0, 4, 10], trail=3, target=lambda t: (0.5, 0.5))
    assert [a.get_title() for a in fig.axes] == ["t = 0.0", "t = 2.0", "t = 5.0"]
    trail = fig.axes[1].get_lines()[0]  # agent 0's last 3 steps up to step 4
    np.testing.assert_array_equal(trail.get_xdata(), pos[1:5, 0, 0])


def test_tracking_error_figure_draws_h_v2_of_each_controller(plt):
    t = np.linspace(0.0, 1.0, 11)
    runs = {
        name: SimpleNamespace(times=t, cost=1.0 + np.exp(-k * t), cost_lower_bound=np.ones(11))
        for name, k in (("tracking", 1.0), ("exact_tracking", 40.0))
    }
    fig = tracking_error_figure([("a", runs), ("b", runs)], caption="c")
    assert len(fig.axes) == 2
    for ax in fig.axes:
        lines = ax.get_lines()
        assert [ln.get_label() for ln in lines] == ["law (6)", "exact, (I - dC/dP)^-1"]
        np.testing.assert_allclose(lines[0].get_ydata(), np.exp(-t))
        assert ax.get_yscale() == "log"
        y = lines[1].get_ydata()
        assert y.min() >= 1e-16  # clipped: never 0 on a log axis


def test_knowledge_figure_draws_the_sensed_part_and_the_communication_links(plt, make_env):
    env = make_env()
    env.reset(seed=0)
    fig = knowledge_figure(env, title="t", caption="c")
    (ax,) = fig.axes
    assert len(ax.images) == 2  # the density, the team's map
    team = ax.images[1].get_array()
    np.testing.assert_array_equal(
        ~np.ma.getmaskarray(team) & np.isfinite(team), env.knowledge().team
    )
    links = [ln for ln in ax.get_lines() if ln.get_color() == "tab:orange"]
    adj = communication_graph(env.positions, env.config.sensing_radius)
    assert len(links) == int(np.triu(adj).sum())
    with pytest.raises(ValueError, match="knowledge='sensed'"):
        full = make_env(scenario="uniform")
        full.reset(seed=0)
        knowledge_figure(full)
