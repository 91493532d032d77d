"""Plain numpy twin of :func:`coverage_env.observations.build_observations` (same arguments
and result; slower), kept here as the test oracle of the compiled observation pass."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from coverage_env.domain import ConvexPolygon
from coverage_env.observations import (
    ObservationConfig,
    ObservationInputs,
    fill_blocks,
    observation_layout,
    observation_size,
    patch_offsets,
)

_F = NDArray[np.float64]
_I = NDArray[np.int64]


def _gather_segments(offsets: _I, width: int, subsample: bool) -> tuple[_I, NDArray[np.bool_]]:
    """Index (m, width) into a flat array split by ``offsets``, and its validity mask.
    Segments longer than ``width`` are evenly subsampled (``subsample``) or truncated."""
    start = offsets[:-1, None]
    count = (offsets[1:] - offsets[:-1])[:, None]
    j = np.arange(width)[None, :]
    if subsample:
        local = np.where(count > width, (j * count) // width, j)
    else:
        local = j
    valid = j < count
    idx = np.where(valid, start + local, 0)
    return idx, valid


def _to_frame(vec: _F, cos: _F | None, sin: _F | None) -> _F:
    """Rotate (m, w, 2) vectors by -theta_i (no-op when cos is None)."""
    if cos is None or sin is None:
        return vec
    c, s = cos[:, None], sin[:, None]
    x, y = vec[..., 0], vec[..., 1]
    return np.stack([c * x + s * y, c * y - s * x], axis=-1)


def build_observations_numpy(
    inp: ObservationInputs,
    cfg: ObservationConfig,
    domain: ConvexPolygon,
    density,
    *,
    max_speed: float = 1.0,
    phi_scale: float = 1.0,
    offsets_grid: _F | None = None,
) -> NDArray[np.float32]:
    """Plain numpy twin of :func:`build_observations` (same arguments and result)."""
    p = inp.positions
    m = p.shape[0]
    inv_pos = 1.0 / domain.diameter
    inv_d = 1.0 / cfg.scale(domain.diameter)
    lay = observation_layout(cfg)
    out = np.empty((m, observation_size(cfg)), dtype=np.float32)
    cos: _F | None = None
    sin: _F | None = None
    if cfg.rotates:
        cos, sin = np.cos(inp.headings), np.sin(inp.headings)

    out[:, lay["position"]] = (p - domain.centroid) * inv_pos
    if cfg.has_velocity:
        if cos is not None and sin is not None:
            out[:, lay["velocity"]] = np.stack([cos, sin], axis=1)
        else:
            out[:, lay["velocity"]] = inp.velocities * (1.0 / max_speed)

    # own cell
    vmax = cfg.max_vertices
    idx, valid = _gather_segments(inp.cell_offsets, vmax, subsample=True)
    rel = (inp.cell_vertices[idx] - p[:, None, :]) * inv_d  # (m, Vmax, 2)
    rel = _to_frame(rel, cos, sin)
    rel[~valid] = 0.0
    out[:, lay["cell"]] = rel.reshape(m, 2 * vmax)
    out[:, lay["cell_mask"]] = valid

    # neighbours
    nmax = cfg.max_neighbors
    if nmax > 0:
        idx, valid = _gather_segments(inp.neighbor_offsets, nmax, subsample=False)
        if inp.neighbor_index.size:
            rel = p[inp.neighbor_index[idx]] - p[:, None, :]  # (m, Nmax, 2)
        else:
            rel = np.zeros((m, nmax, 2))
        if inp.sensing_radii is not None:
            d2 = rel[..., 0] ** 2 + rel[..., 1] ** 2
            valid = valid & (d2 <= (inp.sensing_radii * inp.sensing_radii)[:, None])
        rel = _to_frame(rel * inv_d, cos, sin)
        rel[~valid] = 0.0
        out[:, lay["neighbors"]] = rel.reshape(m, 2 * nmax)
        out[:, lay["neighbor_mask"]] = valid

    # density patch
    if cfg.patch_size > 0:
        g = patch_offsets(cfg, domain.diameter) if offsets_grid is None else offsets_grid
        if cos is not None and sin is not None:  # agent-frame grid -> world: rotate by +theta
            c, s = cos[:, None], sin[:, None]
            wx = c * g[None, :, 0] - s * g[None, :, 1]
            wy = s * g[None, :, 0] + c * g[None, :, 1]
            q = np.stack([p[:, None, 0] + wx, p[:, None, 1] + wy], axis=-1).reshape(-1, 2)
        else:
            q = (p[:, None, :] + g[None, :, :]).reshape(-1, 2)
        inside = domain.contains(q)
        vals = np.minimum(np.asarray(density(q, inp.t), dtype=np.float64) / phi_scale, 1.0)
        vals = np.where(inside, np.maximum(vals, 0.0), -1.0)
        out[:, lay["density_patch"]] = vals.reshape(m, -1)

    if cfg.include_mass_centroid:
        if inp.mass is None or inp.centroid is None:
            raise ValueError("include_mass_centroid needs mass and centroid inputs")
        tm = inp.total_mass if inp.total_mass > 0 else 1.0
        out[:, lay["mass"]] = np.clip(inp.mass / tm, 0.0, 1.0)[:, None]
        off = _to_frame(((inp.centroid - p) * inv_d)[:, None, :], cos, sin)[:, 0, :]
        out[:, lay["centroid"]] = off
    # the blocks the compiled pass does not write (their own numpy fill)
    fill_blocks(out, inp, cfg, domain, density, max_speed=max_speed, phi_scale=phi_scale)
    np.clip(out, -1.0, 1.0, out=out)  # float32 rounding can leave |x| a hair above 1
    return out
