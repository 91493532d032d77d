"""Rendering: PettingZoo render test, frames, lazy construction, video files."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from pettingzoo.test import render_test  # noqa: E402

from coverage_env import ConvexPolygon, densities, voronoi_coverage_v0  # noqa: E402

ENV_DEFAULTS = {"scenario": "uniform"}

pytest.importorskip("pygame", reason="rendering needs the optional render extra (pygame-ce)")


def test_rendering__pettingzoo_render_test():
    render_test(
        lambda render_mode=None: voronoi_coverage_v0.env(
            scenario="uniform", n_agents=4, render_mode=render_mode, render_size=128
        )
    )


@pytest.mark.parametrize("scenario", ["paper-fig1", "moving-target"])
@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_rendering__rgb_array_frames(scenario, dynamics, make_env):
    env = make_env(
        scenario=scenario, n_agents=6, render_mode="rgb_array", render_size=200, dynamics=dynamics
    )
    env.reset(seed=0)
    f0 = env.render()
    assert f0.shape == (200, 200, 3) and f0.dtype == np.uint8
    for _ in range(3):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    f1 = env.render()
    assert f1.shape == f0.shape and not np.array_equal(f0, f1)  # agents moved
    # agents are drawn red: some strongly red pixels exist
    red = (f1[..., 0] > 180) & (f1[..., 1] < 80) & (f1[..., 2] < 80)
    assert red.sum() > 6


def test_rendering__agent_pixel_lands_where_the_agent_is(make_env):
    env = make_env(
        n_agents=1,
        initial_positions=[[0.25, 0.75]],
        render_mode="rgb_array",
        render_size=256,
    )
    env.reset()
    f = env.render()
    red = (f[..., 0] > 180) & (f[..., 1] < 80) & (f[..., 2] < 80)
    ys, xs = np.nonzero(red)
    px = env._renderer.to_pixels(np.array([0.25, 0.75]))
    assert abs(xs.mean() - px[0]) < 2 and abs(ys.mean() - px[1]) < 2
    assert ys.mean() < 128  # y axis points up: the upper half of the square is on top


def test_rendering__nothing_is_built_without_render_mode(make_env):
    env = make_env(n_agents=3)
    env.reset(seed=0)
    assert env._renderer is None
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    assert env._renderer is None


def test_rendering__after_failures_and_episode_end(make_env):
    env = make_env(
        n_agents=3,
        render_mode="rgb_array",
        render_size=96,
        failure_schedule={1: [0, 1, 2]},
    )
    env.reset(seed=0)
    env.step({a: [0.0, 0.0] for a in env.agents})
    assert env.render().shape == (96, 96, 3)


def test_rendering__write_gif_and_mp4(tmp_path, make_env):
    import imageio.v2 as imageio

    from coverage_env.rendering import record_episode, write_video

    env = make_env(
        scenario="paper-fig1", n_agents=5, render_mode="rgb_array", render_size=128, max_cycles=6
    )
    gif = record_episode(env, None, tmp_path / "ep.gif", seed=0)
    frames = imageio.mimread(gif)
    assert len(frames) == 7 and frames[0].shape[:2] == (128, 128)
    pytest.importorskip(
        "imageio_ffmpeg", reason="MP4 writing needs imageio-ffmpeg (the render extra)"
    )
    mp4 = write_video([np.zeros((64, 64, 3), np.uint8)] * 4, tmp_path / "ep.mp4", fps=5)
    assert os.path.getsize(mp4) > 0
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        write_video(frames, tmp_path / "ep.avi")
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="rgb_array"):
        record_episode(voronoi_coverage_v0.parallel_env(), None, tmp_path / "y.gif")


def test_rendering__renderer_validates_arguments():
    from coverage_env.rendering import Renderer

    with pytest.raises(ValueError, match="mode"):
        Renderer(ConvexPolygon.unit_square(), densities.Uniform(), mode="ascii")
    with pytest.raises(ValueError, match="size"):
        Renderer(ConvexPolygon.unit_square(), densities.Uniform(), size=10)


def test_rendering__missing_pygame_names_the_extra(monkeypatch, make_env):
    import sys

    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame now raises ImportError
    env = make_env(n_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(ImportError, match=r"coverage-env\[render\]"):
        env.render()
