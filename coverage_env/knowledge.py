"""Partial knowledge of the density: local sensing, knowledge maps and communication.

In the ``knowledge="sensed"`` setting (the one CoverageControl and the LPAC papers study)
the agents do not know phi. Each agent senses phi inside its footprint (a square of side
``sensor_size`` centred on itself, or a disk of that diameter) every step and keeps what it
has sensed in its own *knowledge map*; with ``share_maps`` it also merges, every step, the
maps of the agents within ``communication_range`` (one hop per step, so knowledge spreads
along the communication graph over time). Maps live on a raster of Q's bounding box with
square pixels (``map_resolution`` pixels along its longer side; where Q is so thin that no
pixel centre would lie in it, the pixel side is halved until one does); a pixel is sensed
when its centre lies in the footprint.

This module is pure: arrays in, arrays out. :class:`KnowledgeConfig` holds the constants,
:class:`Raster` the pixel grid, and the functions update boolean maps of shape
(m, H, W) (m agents) in place. The density is static in this setting (what was sensed stays
true), so a map is a mask: the value an agent knows at a pixel is phi there.

Memory: one bit-sized bool per pixel and agent, ``m * H * W`` bytes per env (reported by
:meth:`KnowledgeConfig.bytes_per_env`); a resolution whose maps would exceed
``MAX_MAP_BYTES`` per env is rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from coverage_env._typing import F64 as _F
from coverage_env._typing import Bool as _B
from coverage_env.domain import ConvexPolygon

__all__ = [
    "KnowledgeConfig",
    "Raster",
    "KNOWLEDGE_MODES",
    "SENSOR_SHAPES",
    "MAX_MAP_BYTES",
    "sense",
    "communication_graph",
    "merge_maps",
    "exploration_ratio",
    "KnowledgeView",
    "raster_integrals",
    "raster_centroids",
    "window_centroids",
    "mask_patch",
]


KNOWLEDGE_MODES = ("full", "sensed")
SENSOR_SHAPES = ("square", "disk")
MAX_MAP_BYTES = 512 * 2**20  # knowledge maps of one env
MAX_RASTER_PIXELS = 2**24  # the finest raster a thin Q gets


@dataclass(frozen=True, eq=False)
class Raster:
    """Square pixels covering Q's bounding box.

    Attributes
    ----------
    origin : (2,) lower-left corner. pixel : side h of a pixel. shape : (H, W).
    centers : (H, W, 2) pixel centres. inside : (H, W) bool, centre in Q.
    """

    origin: _F
    pixel: float
    shape: tuple[int, int]
    centers: _F = field(repr=False)
    inside: _B = field(repr=False)

    @staticmethod
    def shape_of(domain: ConvexPolygon, resolution: int) -> tuple[float, int, int]:
        """(pixel side, H, W) of the raster of ``domain`` (without keeping it): ``resolution``
        pixels along the bounding box's longer side, or, where Q is so thin that no pixel
        centre would lie in it, the side halved until one does (``ValueError`` when even
        ``MAX_RASTER_PIXELS`` pixels leave Q empty)."""
        return Raster._layout(domain, resolution)[:3]

    @staticmethod
    def _layout(domain: ConvexPolygon, resolution: int) -> tuple[float, int, int, _F, _B]:
        xmin, ymin, xmax, ymax = domain.bounds
        h = max(xmax - xmin, ymax - ymin) / resolution
        while True:
            W = max(1, math.ceil((xmax - xmin) / h - 1e-9))
            H = max(1, math.ceil((ymax - ymin) / h - 1e-9))
            xs = xmin + (np.arange(W) + 0.5) * h
            ys = ymin + (np.arange(H) + 0.5) * h
            gx, gy = np.meshgrid(xs, ys)
            centers = np.stack([gx, gy], axis=-1)
            inside = domain.contains(centers.reshape(-1, 2)).reshape(H, W)
            if inside.any():
                return h, H, W, centers, inside
            if 4 * H * W > MAX_RASTER_PIXELS:
                raise ValueError(
                    f"Q (bounds {tuple(float(b) for b in domain.bounds)}) is too thin for a "
                    f"knowledge raster: no pixel centre lies in it even with pixels of side "
                    f"{h:.3g} ({H} x {W}, map_resolution={resolution!r})"
                )
            h *= 0.5

    @classmethod
    def of(cls, domain: ConvexPolygon, resolution: int) -> Raster:
        xmin, ymin, _, _ = domain.bounds
        h, H, W, centers, inside = cls._layout(domain, resolution)
        return cls(np.array([xmin, ymin]), float(h), (H, W), centers, inside)

    def index(self, q: _F) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """(row, col) of the pixels holding points q (..., 2), clipped to the raster."""
        c = np.floor((q[..., 0] - self.origin[0]) / self.pixel).astype(np.intp)
        r = np.floor((q[..., 1] - self.origin[1]) / self.pixel).astype(np.intp)
        H, W = self.shape
        return np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)


@dataclass(frozen=True, eq=False)
class KnowledgeConfig:
    """Constants of the partial-knowledge setting (see the module docstring).

    Attributes
    ----------
    mode : ``"full"`` (phi known everywhere) or ``"sensed"``.
    sensor_size : side of the square footprint (diameter of the disk), > 0.
    sensor_shape : ``"square"`` or ``"disk"``.
    communication_range : agents within this distance are neighbours, > 0 (None: none).
    share_maps : merge the maps of neighbours every step.
    resolution : pixels along the longer side of Q's bounding box.
    """

    mode: str = "full"
    sensor_size: float = 0.1
    sensor_shape: str = "square"
    communication_range: float | None = None
    share_maps: bool = False
    resolution: int = 128

    def __post_init__(self) -> None:
        if self.mode not in KNOWLEDGE_MODES:
            raise ValueError(f"knowledge must be one of {KNOWLEDGE_MODES}, got {self.mode!r}")
        for name in ("sensor_size", "communication_range"):
            v = getattr(self, name)
            if v is None and name == "communication_range":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
            if not (math.isfinite(float(v)) and float(v) > 0):
                raise ValueError(f"{name} must be finite and positive, got {v!r}")
        if self.sensor_shape not in SENSOR_SHAPES:
            raise ValueError(
                f"sensor_shape must be one of {SENSOR_SHAPES}, got {self.sensor_shape!r}"
            )
        if not isinstance(self.share_maps, (bool, np.bool_)):
            raise ValueError(f"share_maps must be a bool, got {self.share_maps!r}")
        r = self.resolution
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or not 2 <= r <= 8192:
            raise ValueError(f"map_resolution must be an integer in [2, 8192], got {r!r}")
        if self.share_maps and self.communication_range is None:
            raise ValueError("share_maps needs a communication_range")

    @property
    def sensed(self) -> bool:
        return self.mode == "sensed"

    def bytes_per_env(self, raster: Raster, n: int) -> int:
        """Memory of the knowledge maps of one env of n agents (one byte per pixel and
        agent, plus the team's map and phi on the raster)."""
        H, W = raster.shape
        return int((n + 1) * H * W + 8 * H * W)

    def check_memory(self, domain: ConvexPolygon, n: int) -> None:
        """``ValueError`` when the maps of one env would exceed ``MAX_MAP_BYTES``."""
        _, H, W = Raster.shape_of(domain, self.resolution)
        b = (n + 9) * H * W
        if b > MAX_MAP_BYTES:
            raise ValueError(
                f"map_resolution={self.resolution} gives knowledge maps of {b / 2**20:.0f} MiB "
                f"per env for {n} agents (more than {MAX_MAP_BYTES / 2**20:.0f} MiB); use a "
                "lower resolution"
            )


_NO_TEAM = np.zeros((0, 0), dtype=bool)
_NO_PHI = np.zeros((0, 0))


def sense(
    known: _B,
    positions: _F,
    raster: Raster,
    cfg: KnowledgeConfig,
    team: _B | None = None,
    phi: _F | None = None,
) -> float:
    """Mark, in each agent's map ``known`` (m, H, W), the pixels whose centres lie in its
    footprint at ``positions`` (m, 2) (in place). Pixels outside Q are never marked.

    With ``team`` (H, W), the union of the team's maps, it is updated too and the return
    value is the sum of ``phi`` (H, W) over the pixels the team had not sensed before (0
    without them): the exploration ratio then costs nothing per step."""
    from coverage_env._compiled import env_kernels

    with_team = team is not None and phi is not None
    return float(
        env_kernels().sense_footprints(
            known,
            np.ascontiguousarray(positions, dtype=np.float64),
            raster.inside,
            raster.centers,
            float(raster.origin[0]),
            float(raster.origin[1]),
            float(raster.pixel),
            0.5 * float(cfg.sensor_size),
            cfg.sensor_shape == "disk",
            team if with_team else _NO_TEAM,
            phi if with_team else _NO_PHI,
        )
    )


def communication_graph(positions: _F, radius: float | None) -> _B:
    """(m, m) bool: agents within ``radius`` of each other (no self loops; all False when
    ``radius`` is None)."""
    m = positions.shape[0]
    if radius is None or m < 2:
        return np.zeros((m, m), dtype=bool)
    if m <= 256:
        d = positions[:, None, :] - positions[None, :, :]
        adj = (d[..., 0] ** 2 + d[..., 1] ** 2) <= radius * radius
    else:
        from scipy.spatial import cKDTree

        pairs = cKDTree(positions).query_pairs(radius, output_type="ndarray")
        adj = np.zeros((m, m), dtype=bool)
        adj[pairs[:, 0], pairs[:, 1]] = True
        adj[pairs[:, 1], pairs[:, 0]] = True
    np.fill_diagonal(adj, False)
    return adj


def merge_maps(known: _B, adjacency: _B) -> _B:
    """Each agent's map OR the maps of its neighbours (one hop; a new array): one compiled
    pass along the edges of ``adjacency`` (m, m)."""
    from coverage_env import _knowledge_kernels as kk

    out = np.empty_like(known)
    rows, cols = np.nonzero(adjacency)
    starts = np.zeros(known.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=known.shape[0]), out=starts[1:])
    kk.merge_along(np.ascontiguousarray(known), out, starts, cols.astype(np.int64))
    return out


def exploration_ratio(known: _B, phi: _F, raster: Raster) -> float:
    """Share of the total mass (phi at the pixel centres inside Q) that some agent of the
    team has sensed; ``known`` (m, H, W)."""
    w = np.where(raster.inside, phi, 0.0)
    total = float(w.sum())
    if total <= 0:
        return 0.0
    return float(w[known.any(axis=0)].sum() / total)


@dataclass(frozen=True, eq=False)
class KnowledgeView:
    """What the team knows of the density, for controllers (read-only arrays).

    Attributes
    ----------
    raster : the pixels. maps : (m, H, W) bool, each live agent's own map (agents in
    ``env.agents`` order). team : (H, W) bool, the union over the team (all agents that ever
    sensed, failed ones included). phi : (H, W) phi at the pixel centres: a controller may
    read it only where a map it is entitled to says True.
    """

    raster: Raster
    maps: _B
    team: _B
    phi: _F


def raster_integrals(
    cell: _F, known: _B, phi: _F, raster: Raster, unknown: float = 0.0
) -> tuple[float, _F | None]:
    """Mass and centroid over a convex ``cell`` (k, 2) (CCW) of the density an agent
    believes in: phi on the pixels it knows, ``unknown`` on the others (inside Q), by the
    midpoint rule on the raster (error O(h^2) for smooth phi, h the pixel side; pixels whose
    centres lie in the cell). Returns ``(mass, centroid)``, centroid None when the mass is 0."""
    if cell.shape[0] < 3:
        return 0.0, None
    h = raster.pixel
    H, W = raster.shape
    ox, oy = raster.origin
    lo, hi = cell.min(axis=0), cell.max(axis=0)
    c0 = max(0, math.ceil((lo[0] - ox) / h - 0.5))
    c1 = min(W - 1, math.floor((hi[0] - ox) / h - 0.5))
    r0 = max(0, math.ceil((lo[1] - oy) / h - 0.5))
    r1 = min(H - 1, math.floor((hi[1] - oy) / h - 0.5))
    if c0 > c1 or r0 > r1:
        return 0.0, None
    cen = raster.centers[r0 : r1 + 1, c0 : c1 + 1]
    inside = raster.inside[r0 : r1 + 1, c0 : c1 + 1].copy()
    a = cell
    b = np.roll(cell, -1, axis=0)
    for k in range(cell.shape[0]):  # left of every CCW edge
        ex, ey = b[k] - a[k]
        inside &= ex * (cen[..., 1] - a[k, 1]) - ey * (cen[..., 0] - a[k, 0]) >= 0.0
    kn = known[r0 : r1 + 1, c0 : c1 + 1]
    w = np.where(kn, phi[r0 : r1 + 1, c0 : c1 + 1], unknown) * inside
    mass = float(w.sum()) * h * h
    if mass <= 0:
        return 0.0, None
    centroid = (w[..., None] * cen).sum(axis=(0, 1)) / w.sum()
    return mass, centroid


def raster_centroids(
    verts: _F,
    offsets: NDArray[np.int64],
    known: _B,
    maps: NDArray[np.intp],
    phi: _F,
    raster: Raster,
    unknown: float | _F = 0.0,
) -> tuple[_F, _F]:
    """:func:`raster_integrals` for m cells at once, in one compiled pass: cell i is
    ``verts[offsets[i]:offsets[i + 1]]`` and reads the map ``known[maps[i]]`` (``known``
    (k, H, W)); ``unknown`` is the value assumed where that map is False (one number, or
    (m,) per cell). Returns masses (m,) and centroids (m, 2) (NaN where the mass is 0)."""
    mass, cen, _ = window_centroids(
        verts, offsets, np.zeros((offsets.shape[0] - 1, 2)), math.inf, known, maps, phi,
        raster, unknown,
    )  # fmt: skip
    return mass, cen


def window_centroids(
    verts: _F,
    offsets: NDArray[np.int64],
    centers: _F,
    half: float,
    known: _B,
    maps: NDArray[np.intp],
    phi: _F,
    raster: Raster,
    unknown: float | _F = 0.0,
) -> tuple[_F, _F, _F]:
    """:func:`raster_centroids` of the cells each clipped to the square of half-side
    ``half`` about ``centers[i]`` (``centers`` (m, 2); ``half = math.inf``: unclipped), the
    clip and the integrals in one compiled pass. Returns masses (m,), centroids (m, 2) (NaN
    where the mass is 0) and the mean of each clipped cell's vertices (m, 2) (NaN for a cell
    the clip leaves empty)."""
    from coverage_env import _knowledge_kernels as kk

    m = offsets.shape[0] - 1
    u = np.ascontiguousarray(np.broadcast_to(np.asarray(unknown, dtype=np.float64), (m,)))
    out = np.empty((m, 3))
    vmean = np.empty((m, 2))
    kk.window_moments(
        np.ascontiguousarray(verts, dtype=np.float64), np.asarray(offsets, dtype=np.int64),
        np.ascontiguousarray(centers, dtype=np.float64), float(half), known,
        np.asarray(maps, dtype=np.int64), phi, raster.inside, float(raster.origin[0]),
        float(raster.origin[1]), float(raster.pixel), u, out, vmean,
    )  # fmt: skip
    mass = out[:, 0] * (raster.pixel * raster.pixel)
    cen = np.full((m, 2), np.nan)
    ok = out[:, 0] > 0
    np.divide(out[:, 1:], out[:, :1], out=cen, where=ok[:, None])
    return mass, cen, vmean


def mask_patch(
    obs: NDArray[np.float32],
    patch: slice,
    seen: slice,
    known: _B,
    positions: _F,
    headings: _F | None,
    grid: _F,
    raster: Raster,
) -> None:
    """Hide, in the density patch ``obs[:, patch]`` (m agents, (m, D) float32, in place),
    the sample points the agent has not sensed: point g of agent i lies at ``positions[i]``
    plus ``grid[g]`` (rotated by ``headings[i]`` unless ``headings`` is None) and is seen
    when its pixel (:meth:`Raster.index`) is True in ``known[i]``. A point not seen gets 0,
    unless its value is negative (outside Q); ``obs[:, seen]`` gets 1 where seen and inside
    Q, else 0 (one compiled pass)."""
    from coverage_env import _knowledge_kernels as kk

    k2 = grid.shape[0]
    for name, sl in (("patch", patch), ("seen", seen)):
        if sl.step not in (None, 1) or sl.stop - sl.start != k2 or sl.stop > obs.shape[1]:
            raise ValueError(f"{name} must be a slice of {k2} columns of obs, got {sl!r}")
    rotates = headings is not None
    kk.mask_patch(
        obs, int(patch.start), int(seen.start), np.ascontiguousarray(positions, dtype=np.float64),
        np.ascontiguousarray(headings if rotates else np.zeros(0), dtype=np.float64), rotates,
        np.ascontiguousarray(grid, dtype=np.float64), known, float(raster.origin[0]),
        float(raster.origin[1]), float(raster.pixel),
    )  # fmt: skip
