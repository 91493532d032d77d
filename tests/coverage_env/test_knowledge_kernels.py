"""The compiled sensed-knowledge passes (:mod:`coverage_env._knowledge_kernels` through
:mod:`coverage_env.knowledge`) against the array code they replace, value for value."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from coverage_env._knowledge_kernels import clip_squares
from coverage_env.domain import ConvexPolygon
from coverage_env.knowledge import (
    Raster,
    mask_patch,
    merge_maps,
    raster_centroids,
    raster_integrals,
    window_centroids,
)


def _convex(rng: np.random.Generator, center: np.ndarray, radius: float) -> np.ndarray:
    """A random convex CCW polygon about ``center``."""
    ang = np.sort(rng.uniform(0.0, 2 * np.pi, rng.integers(3, 9)))
    r = radius * rng.uniform(0.5, 1.0, ang.size)
    pts = center + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    return pts[ConvexHull(pts).vertices]  # CCW


def _clip_reference(verts: np.ndarray, offsets: np.ndarray, centers: np.ndarray, half: float):
    """Sutherland-Hodgman of every polygon on the four sides of its square, in arrays (the
    clip ``decentralized_cvt`` did before the compiled pass)."""
    v, off = np.asarray(verts, dtype=np.float64), np.asarray(offsets, dtype=np.int64)
    m = off.shape[0] - 1
    for axis, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
        cnt = np.diff(off)
        pid = np.repeat(np.arange(m), cnt)
        d = sign * (v[:, axis] - centers[pid, axis]) - half
        if np.all(d <= 0):
            continue
        nxt = np.arange(v.shape[0]) + 1
        full = cnt > 0
        nxt[off[1:][full] - 1] = off[:-1][full]
        ins = d <= 0
        dn = d[nxt]
        cross = ((d < 0) & (dn > 0)) | ((d > 0) & (dn < 0))
        t = np.divide(d, d - dn, out=np.zeros_like(d), where=cross)
        cut = v + t[:, None] * (v[nxt] - v)
        keep = np.stack([ins, cross], axis=1)
        v = np.stack([v, cut], axis=1)[keep]
        counts = np.bincount(pid, weights=keep.sum(axis=1), minlength=m).astype(np.int64)
        off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return v, off


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(7)
    dom = ConvexPolygon(
        np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 60.0], [30.0, 90.0], [0.0, 70.0]])
    )
    raster = Raster.of(dom, 64)
    H, W = raster.shape
    phi = np.where(raster.inside, rng.uniform(0.0, 2.0, (H, W)), 0.0)
    known = rng.random((5, H, W)) < 0.6
    return rng, dom, raster, phi, known


def _cells(rng, m):
    cells = [_convex(rng, rng.uniform([0, 0], [100, 90]), rng.uniform(3, 40)) for _ in range(m)]
    cells[1] = cells[1][:2]  # a degenerate cell: no area
    offsets = np.concatenate([[0], np.cumsum([c.shape[0] for c in cells])]).astype(np.int64)
    return cells, np.concatenate(cells), offsets


def test_unclipped_moments_are_the_midpoint_rule_of_each_cell(world):
    rng, _, raster, phi, known = world
    cells, verts, offsets = _cells(rng, 12)
    maps = rng.integers(0, known.shape[0], len(cells))
    unknown = rng.uniform(0.0, 1.0, len(cells))
    mass, cen = raster_centroids(verts, offsets, known, maps, phi, raster, unknown)
    for i, c in enumerate(cells):
        m_ref, c_ref = raster_integrals(c, known[maps[i]], phi, raster, float(unknown[i]))
        assert mass[i] == pytest.approx(m_ref, rel=1e-12, abs=1e-12)
        if c_ref is None:
            assert np.all(np.isnan(cen[i]))
        else:
            np.testing.assert_allclose(cen[i], c_ref, rtol=1e-12)


def test_unclipped_moments_match_the_previous_kernel_bit_for_bit(world):
    from coverage_env._env_kernels import raster_moments

    rng, _, raster, phi, known = world
    _, verts, offsets = _cells(rng, 12)
    maps = rng.integers(0, known.shape[0], offsets.size - 1)
    ref = np.zeros((offsets.size - 1, 3))
    raster_moments(verts, offsets, known, phi, raster.inside, *raster.origin, raster.pixel,
                   0.25, maps, ref)  # fmt: skip
    mass, cen, _ = window_centroids(
        verts, offsets, np.zeros((offsets.size - 1, 2)), math.inf, known, maps, phi, raster, 0.25
    )
    np.testing.assert_array_equal(mass, ref[:, 0] * raster.pixel**2)
    ok = ref[:, 0] > 0
    np.testing.assert_array_equal(cen[ok], ref[ok, 1:] / ref[ok, :1])


@pytest.mark.parametrize("half", [2.0, 9.0, 25.0, 1e3])
def test_clipped_moments_and_vertex_means_are_those_of_the_clipped_cells(world, half):
    rng, _, raster, phi, known = world
    cells, verts, offsets = _cells(rng, 16)
    m = len(cells)
    centers = np.array([c.mean(axis=0) for c in cells]) + rng.normal(0, 10, (m, 2))
    centers[3] = [5e3, 5e3]  # a window away from its cell: the clip leaves nothing
    maps = rng.integers(0, known.shape[0], m)
    cv, co = _clip_reference(verts, offsets, centers, half)
    kv, ko = clip_squares(verts, offsets, centers, half)
    np.testing.assert_array_equal(kv, cv)
    np.testing.assert_array_equal(ko, co)
    m_ref, c_ref = raster_centroids(cv, co, known, maps, phi, raster, 0.1)
    mass, cen, vmean = window_centroids(
        verts, offsets, centers, half, known, maps, phi, raster, 0.1
    )
    np.testing.assert_array_equal(mass, m_ref)
    np.testing.assert_array_equal(cen, c_ref)
    for i in range(m):
        c = cv[co[i] : co[i + 1]]
        if c.shape[0]:
            np.testing.assert_array_equal(vmean[i], c.mean(axis=0))
        else:
            assert np.all(np.isnan(vmean[i]))
    assert np.all(np.isnan(vmean[3])) and mass[3] == 0.0


def test_a_pixel_aligned_square_of_known_unit_density_has_its_area_and_centre():
    dom = ConvexPolygon(np.array([[0.0, 0.0], [64.0, 0.0], [64.0, 64.0], [0.0, 64.0]]))
    raster = Raster.of(dom, 64)  # unit pixels
    phi = np.ones(raster.shape)
    known = np.ones((1, *raster.shape), dtype=bool)
    sq = np.array([[10.0, 20.0], [30.0, 20.0], [30.0, 36.0], [10.0, 36.0]])
    mass, cen, vmean = window_centroids(
        sq, np.array([0, 4]), np.array([[20.0, 28.0]]), 6.0, known, np.zeros(1, dtype=np.intp),
        phi, raster,
    )  # fmt: skip
    assert mass[0] == 12.0 * 12.0  # the 12 x 12 window inside the 20 x 16 square
    np.testing.assert_allclose(cen[0], [20.0, 28.0], rtol=1e-14)
    np.testing.assert_allclose(vmean[0], [20.0, 28.0], rtol=1e-14)


def _mask_reference(obs, patch, seen, known, p, headings, grid, raster):
    if headings is not None:
        c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]
        wx = c * grid[None, :, 0] - s * grid[None, :, 1]
        wy = s * grid[None, :, 0] + c * grid[None, :, 1]
        q = np.stack([p[:, None, 0] + wx, p[:, None, 1] + wy], axis=-1)
    else:
        q = p[:, None, :] + grid[None, :, :]
    r, col = raster.index(q)
    s_ = known[np.arange(p.shape[0])[:, None], r, col]
    vals = obs[:, patch]
    outside = vals < 0
    obs[:, patch] = np.where(s_ | outside, vals, 0.0)
    obs[:, seen] = s_ & ~outside


@pytest.mark.parametrize("rotates", [False, True])
def test_mask_patch_hides_what_the_agent_has_not_sensed(world, rotates):
    rng, dom, raster, _, known = world
    m, k = known.shape[0], 7
    g = np.linspace(-30.0, 30.0, k)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    pos = dom.sample_uniform(rng, m)
    head = rng.uniform(-np.pi, np.pi, m) if rotates else None
    obs = rng.uniform(-1.0, 1.0, (m, 3 + 2 * k * k)).astype(np.float32)
    patch, seen = slice(3, 3 + k * k), slice(3 + k * k, 3 + 2 * k * k)
    ref = obs.copy()
    _mask_reference(ref, patch, seen, known, pos, head, grid, raster)
    mask_patch(obs, patch, seen, known, pos, head, grid, raster)
    np.testing.assert_array_equal(obs, ref)
    assert 0 < obs[:, seen].sum() < m * k * k  # some points seen, some not


def test_merge_maps_ors_each_map_with_its_neighbours_one_hop(world):
    rng, _, _, _, known = world
    m = known.shape[0]
    adj = rng.random((m, m)) < 0.4
    adj |= adj.T
    np.fill_diagonal(adj, False)
    adj[0, :] = adj[:, 0] = False  # an agent alone keeps its map
    out = merge_maps(known, adj)
    for i in range(m):
        nb = np.flatnonzero(adj[i])
        ref = known[i] | known[nb].any(axis=0) if nb.size else known[i]
        np.testing.assert_array_equal(out[i], ref)
    assert out is not known and not np.shares_memory(out, known)
