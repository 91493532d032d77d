"""Drawing the coverage env with pygame-ce, and writing episodes to GIF or MP4.

:class:`Renderer` draws the domain Q, the density as a heatmap (cached for a static density,
recomputed at a lower resolution and scaled up for a time-varying one), the Voronoi cells,
the agents (with their heading for the unicycle), the cell centroids and the agents' recent
trajectories. ``mode="rgb_array"`` returns (H, W, 3) uint8 frames and never opens a window;
``mode="human"`` opens a window (with ``SDL_VIDEODRIVER=dummy`` when no display is
available, so headless runs do not fail).

:func:`write_video` writes frames to ``.gif`` (imageio) or ``.mp4`` (imageio with the
ffmpeg plugin, ``imageio-ffmpeg``); :func:`record_episode` runs a policy in an env and writes
the video. All rendering dependencies are imported lazily: without them, an ``ImportError``
names the ``coverage-env[render]`` extra.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env.domain import ConvexPolygon

__all__ = ["Renderer", "write_video", "record_episode", "density_colormap"]

_F = NDArray[np.float64]
_EXTRA = "install the rendering extra: pip install 'coverage-env[render]'"

# light-to-dark blue colour ramp (low density -> white)
_RAMP = np.array(
    [
        [255, 255, 255],
        [222, 235, 247],
        [158, 202, 225],
        [66, 146, 198],
        [8, 81, 156],
    ],
    dtype=np.float64,
)


def _pygame():
    if os.environ.get("SDL_VIDEODRIVER") is None and not os.environ.get("DISPLAY"):
        os.environ["SDL_VIDEODRIVER"] = "dummy"
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise ImportError(f"rendering needs pygame-ce; {_EXTRA}") from e
    return pygame


class RendererFreeCopies:
    """Mixin of the env front-ends: copies and pickles hold the whole env (mid-episode
    state and generators included) but no window (``_renderer`` None: a copy draws its own
    on its first ``render()``)."""

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


def density_colormap(values: _F) -> NDArray[np.uint8]:
    """Map values in [0, 1] (any shape) to RGB uint8 (shape + (3,)) on a white-to-blue ramp."""
    v = np.clip(np.nan_to_num(values, nan=0.0), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(v.astype(np.intp), len(_RAMP) - 2)
    f = (v - i)[..., None]
    return (_RAMP[i] * (1 - f) + _RAMP[i + 1] * f).astype(np.uint8)


class Renderer:
    """pygame-ce renderer of a coverage env.

    Parameters
    ----------
    domain : Q.
    density : the density (its ``is_static`` flag decides whether the heatmap is cached).
    size : frame width and height in pixels.
    mode : ``"rgb_array"`` or ``"human"``.
    fps : frame rate of the human window.
    heatmap_resolution : grid of the time-varying heatmap (scaled up to ``size``).
    """

    def __init__(
        self,
        domain: ConvexPolygon,
        density: Any,
        *,
        size: int = 512,
        mode: str = "rgb_array",
        fps: int = 10,
        heatmap_resolution: int = 96,
    ) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"mode must be 'rgb_array' or 'human', got {mode!r}")
        if int(size) != size or size < 64:
            raise ValueError(f"size must be an integer >= 64, got {size!r}")
        self.pygame = _pygame()
        self.domain, self.density = domain, density
        self.size, self.mode, self.fps = int(size), mode, int(fps)
        self.heatmap_resolution = int(heatmap_resolution)
        xmin, ymin, xmax, ymax = domain.bounds
        margin = 0.04 * max(xmax - xmin, ymax - ymin)
        span = max(xmax - xmin, ymax - ymin) + 2 * margin
        self._scale = self.size / span
        self._x0 = 0.5 * (xmin + xmax) - 0.5 * span
        self._y0 = 0.5 * (ymin + ymax) - 0.5 * span
        self._window: Any = None
        self._clock: Any = None
        self._heat_cache = None  # pygame Surface of the static heatmap
        self._canvas = self.pygame.Surface((self.size, self.size))
        self._phi_scale: float | None = None
        self._grid_cache: tuple[int, _F, NDArray[np.bool_]] | None = None

    # -------------------------------------------------------------- transforms
    def to_pixels(self, xy: _F) -> _F:
        """World (..., 2) -> pixel coordinates (..., 2) (y axis up)."""
        xy = np.asarray(xy, dtype=np.float64)
        px = (xy[..., 0] - self._x0) * self._scale
        py = self.size - (xy[..., 1] - self._y0) * self._scale
        return np.stack([px, py], axis=-1)

    def _grid(self, res: int) -> tuple[_F, NDArray[np.bool_]]:
        # world coordinates of the res x res pixel centres and their inside-Q mask (cached)
        if self._grid_cache is None or self._grid_cache[0] != res:
            c = (np.arange(res) + 0.5) * (self.size / res)
            gx, gy = np.meshgrid(c, c, indexing="ij")  # (res, res): [pixel x, pixel y]
            wx = gx / self._scale + self._x0
            wy = (self.size - gy) / self._scale + self._y0
            q = np.stack([wx.ravel(), wy.ravel()], axis=1)
            self._grid_cache = (res, q, self.domain.contains(q))
        return self._grid_cache[1], self._grid_cache[2]

    def _heatmap(self, t: float):
        pg = self.pygame
        static = getattr(self.density, "is_static", True)
        if static and self._heat_cache is not None:
            return self._heat_cache
        res = self.size if static else self.heatmap_resolution
        q, inside = self._grid(res)
        vals = np.zeros(q.shape[0])
        if inside.any():
            vals[inside] = self.density(q[inside], t)
        if self._phi_scale is None or not static:
            m = float(vals.max()) if vals.size else 0.0
            if self._phi_scale is None:
                self._phi_scale = m if m > 0 else 1.0
        rgb = density_colormap(vals / self._phi_scale)
        rgb[~inside] = (245, 245, 245)
        surf = pg.surfarray.make_surface(rgb.reshape(res, res, 3))  # surfarray is (x, y)
        if res != self.size:
            surf = pg.transform.smoothscale(surf, (self.size, self.size))
        if static:
            self._heat_cache = surf
        return surf

    # -------------------------------------------------------------- drawing
    def draw(
        self,
        positions: _F,
        partition: Any = None,
        t: float = 0.0,
        trails: _F | None = None,
        headings: _F | None = None,
    ) -> NDArray[np.uint8] | None:
        """Draw one frame.

        Parameters
        ----------
        positions : (m, 2) agents.
        partition : a :class:`~coverage_env.geometry.Partition` of those agents (cells and
            centroids are drawn when given).
        t : time (for a time-varying density).
        trails : (T, m, 2) recent positions, oldest first (NaN = absent).
        headings : (m,) unicycle headings, drawn as short ticks.

        Returns
        -------
        (size, size, 3) uint8 in ``rgb_array`` mode, None in ``human`` mode.
        """
        pg = self.pygame
        canvas = self._canvas
        canvas.fill((255, 255, 255))
        canvas.blit(self._heatmap(t), (0, 0))
        dom = self.to_pixels(self.domain.vertices).tolist()
        if partition is not None:
            verts = self.to_pixels(partition.vertices)
            offs = partition.offsets
            for i in range(partition.n):
                cell = verts[offs[i] : offs[i + 1]]
                if cell.shape[0] >= 3:
                    pg.draw.polygon(canvas, (90, 90, 90), cell.tolist(), 1)
        pg.draw.polygon(canvas, (0, 0, 0), dom, 2)
        if trails is not None and trails.shape[0] > 1:
            tp = self.to_pixels(trails)  # (T, m, 2)
            for j in range(tp.shape[1]):
                pts = tp[:, j]
                pts = pts[np.isfinite(pts).all(axis=1)]
                if pts.shape[0] > 1:
                    pg.draw.lines(canvas, (230, 120, 40), False, pts.tolist(), 1)
        if partition is not None:
            for c in self.to_pixels(partition.centroid).tolist():
                x, y = c
                pg.draw.line(canvas, (0, 0, 0), (x - 3, y - 3), (x + 3, y + 3), 1)
                pg.draw.line(canvas, (0, 0, 0), (x - 3, y + 3), (x + 3, y - 3), 1)
        pp = self.to_pixels(positions)
        rad = max(3, self.size // 110)
        for k, (x, y) in enumerate(pp.tolist()):
            pg.draw.circle(canvas, (200, 30, 30), (x, y), rad)
            if headings is not None:
                h = float(headings[k])
                pg.draw.line(
                    canvas,
                    (0, 0, 0),
                    (x, y),
                    (x + 2.5 * rad * np.cos(h), y - 2.5 * rad * np.sin(h)),
                    2,
                )
        if self.mode == "rgb_array":
            buf = pg.image.tobytes(canvas, "RGB")
            return np.frombuffer(buf, dtype=np.uint8).reshape(self.size, self.size, 3).copy()
        if self._window is None:
            pg.display.init()
            pg.display.set_caption("voronoi_coverage_v0")
            self._window = pg.display.set_mode((self.size, self.size))
            self._clock = pg.time.Clock()
        self._window.blit(canvas, (0, 0))
        pg.event.pump()
        pg.display.flip()
        self._clock.tick(self.fps)
        return None

    def close(self) -> None:
        """Close the window (if any)."""
        if self._window is not None:
            self.pygame.display.quit()
            self._window = None


def write_video(frames: Sequence[NDArray[np.uint8]], path: str | os.PathLike, fps: int = 10) -> str:
    """Write (H, W, 3) uint8 frames to ``path`` (``.gif`` or ``.mp4``); returns the path.

    MP4 needs the ``imageio-ffmpeg`` package (part of the render extra)."""
    if len(frames) == 0:
        raise ValueError("no frames to write")
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".gif", ".mp4"):
        raise ValueError(f"video path must end in .gif or .mp4, got {path!r}")
    try:
        import imageio.v2 as imageio
    except ImportError as e:  # pragma: no cover
        raise ImportError(f"writing videos needs imageio; {_EXTRA}") from e
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    write: Any = imageio.mimsave
    if ext == ".gif":
        write(path, frames, duration=1000.0 / fps, loop=0)
    else:
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError as e:  # pragma: no cover
            raise ImportError(f"MP4 output needs imageio-ffmpeg; {_EXTRA}") from e
        write(path, frames, fps=fps, macro_block_size=1)
    return path


def record_episode(
    env: Any,
    policy: Callable[[Any], dict[str, Any]] | None,
    path: str | os.PathLike,
    *,
    seed: int | None = None,
    max_steps: int | None = None,
    fps: int | None = None,
) -> str:
    """Run one episode of a parallel env made with ``render_mode="rgb_array"`` and write it.

    Parameters
    ----------
    env : the parallel env.
    policy : ``policy(env) -> {agent: action}`` called each step (for instance a controller
        reading ``env.agent_views()``); None samples random actions.
    path : ``.gif`` or ``.mp4``.
    seed : passed to ``env.reset``.
    max_steps : stop earlier than the episode's end.
    fps : frame rate (default: the env's ``render_fps``).
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode needs an env made with render_mode='rgb_array'")
    env.reset(seed=seed)
    frames = [env.render()]
    steps = 0
    while env.agents and (max_steps is None or steps < max_steps):
        if policy is None:
            actions = {a: env.action_space(a).sample() for a in env.agents}
        else:
            actions = policy(env)
        env.step(actions)
        frames.append(env.render())
        steps += 1
    rate = fps if fps is not None else env.metadata.get("render_fps", 10)
    return write_video(frames, path, fps=rate)
