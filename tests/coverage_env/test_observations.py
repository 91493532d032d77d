"""Observations: layout, bounds, agent frame, masks, density patch; kernel vs numpy twin."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon, densities, geometry
from coverage_env.observations import (
    ObservationConfig,
    ObservationInputs,
    build_observations,
    dict_observation_space,
    flat_observation_space,
    observation_layout,
    observation_size,
    split_observations,
)
from tests.twins.observations import build_observations_numpy

SQ = ConvexPolygon.unit_square()


def _inputs(points, domain=SQ, density=None, headings=None, radii=None, velocities=None):
    part = geometry.partition(points, domain, density)
    n = part.n
    return ObservationInputs(
        positions=part.points,
        velocities=np.zeros((n, 2)) if velocities is None else velocities,
        headings=np.zeros(n) if headings is None else headings,
        cell_vertices=part.vertices,
        cell_offsets=part.offsets,
        neighbor_index=part.neighbor_index,
        neighbor_offsets=part.neighbor_offsets,
        sensing_radii=radii,
        mass=part.mass,
        centroid=part.centroid,
        total_mass=float(part.mass.sum()),
    ), part


def test_observation_layout__blocks_are_contiguous_and_cover_the_vector():
    for dyn in ("single_integrator", "double_integrator", "unicycle"):
        for inc in (False, True):
            cfg = ObservationConfig(dynamics=dyn, include_mass_centroid=inc, patch_size=3)
            lay = observation_layout(cfg)
            start = 0
            for sl in lay.values():
                assert sl.start == start
                start = sl.stop
            assert start == observation_size(cfg)
            assert ("velocity" in lay) == (dyn != "single_integrator")
            assert ("mass" in lay) == inc


def test_observation_layout__default_size_is_87():
    # 2 position + 24 cell + 12 mask + 16 neighbours + 8 mask + 25 patch
    assert observation_size(ObservationConfig()) == 87


def test_observation_spaces__bounds_and_dict_shapes():
    cfg = ObservationConfig(include_mass_centroid=True, dynamics="double_integrator")
    box = flat_observation_space(cfg)
    lay = observation_layout(cfg)
    assert box.dtype == np.float32
    assert (box.high == 1).all()
    assert (box.low[lay["cell_mask"]] == 0).all() and (box.low[lay["cell"]] == -1).all()
    d = dict_observation_space(cfg)
    assert d["cell"].shape == (cfg.max_vertices, 2)
    assert d["density_patch"].shape == (cfg.patch_size, cfg.patch_size)
    assert sum(int(np.prod(s.shape)) for s in d.values()) == box.shape[0]


def test_build_observations__square_cell_of_a_single_agent():
    cfg = ObservationConfig(max_vertices=6, max_neighbors=2, patch_size=0)
    inp, _ = _inputs([[0.25, 0.5]])
    obs = build_observations(inp, cfg, SQ, densities.Uniform())
    lay = observation_layout(cfg)
    d = np.sqrt(2.0)
    np.testing.assert_allclose(obs[0, lay["position"]], [-0.25 / d, 0.0], atol=1e-7)
    cell = obs[0, lay["cell"]].reshape(6, 2)
    mask = obs[0, lay["cell_mask"]]
    np.testing.assert_array_equal(mask, [1, 1, 1, 1, 0, 0])
    expected = (SQ.vertices - [0.25, 0.5]) / d
    # same vertex set (start vertex is the engine's choice), padding zero
    got = cell[:4][np.lexsort(cell[:4].T)]
    np.testing.assert_allclose(got, expected[np.lexsort(expected.T)], atol=1e-6)
    np.testing.assert_array_equal(cell[4:], 0.0)
    np.testing.assert_array_equal(obs[0, lay["neighbor_mask"]], [0, 0])


def test_build_observations__neighbours_nearest_first_and_masked():
    pts = np.array([[0.5, 0.5], [0.6, 0.5], [0.5, 0.8], [0.1, 0.1]])
    cfg = ObservationConfig(max_neighbors=5, patch_size=0)
    inp, part = _inputs(pts)
    obs = build_observations(inp, cfg, SQ, densities.Uniform())
    lay = observation_layout(cfg)
    nb = obs[0, lay["neighbors"]].reshape(5, 2)
    mask = obs[0, lay["neighbor_mask"]].astype(bool)
    k = part.neighbors[0].size
    assert mask.sum() == k and mask[:k].all()
    dist = np.linalg.norm(nb[:k], axis=1)
    assert (np.diff(dist) >= -1e-7).all()
    np.testing.assert_allclose(nb[0], (pts[1] - pts[0]) / np.sqrt(2), atol=1e-7)


def test_build_observations__sensing_radius_drops_far_neighbours():
    pts = np.array([[0.5, 0.5], [0.6, 0.5], [0.5, 0.9]])
    cfg = ObservationConfig(max_neighbors=4, patch_size=0)
    inp, _ = _inputs(pts, radii=np.array([0.2, 0.2, 0.2]))
    obs = build_observations(inp, cfg, SQ, densities.Uniform())
    lay = observation_layout(cfg)
    np.testing.assert_array_equal(obs[0, lay["neighbor_mask"]], [1, 0, 0, 0])


def test_build_observations__long_cells_are_evenly_subsampled():
    # a regular 20-gon domain: the single agent's cell is the whole polygon
    dom = ConvexPolygon.regular(20, 1.0)
    cfg = ObservationConfig(max_vertices=5, patch_size=0, max_neighbors=0)
    inp, _ = _inputs([[0.0, 0.0]], domain=dom)
    obs = build_observations(inp, cfg, dom, densities.Uniform())
    lay = observation_layout(cfg)
    cell = obs[0, lay["cell"]].reshape(5, 2) * dom.diameter
    np.testing.assert_array_equal(obs[0, lay["cell_mask"]], 1.0)
    np.testing.assert_allclose(np.linalg.norm(cell, axis=1), 1.0, atol=1e-6)
    ang = np.sort(np.mod(np.arctan2(cell[:, 1], cell[:, 0]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi / 5, atol=1e-6)


def test_build_observations__uniform_patch_is_one_inside_minus_one_outside():
    cfg = ObservationConfig(patch_size=3, patch_extent=0.3 / np.sqrt(2))  # half-width 0.3
    inp, _ = _inputs([[0.0 + 1e-3, 0.5]])  # near the left edge
    obs = build_observations(inp, cfg, SQ, densities.Uniform(2.0), phi_scale=2.0)
    patch = obs[0, observation_layout(cfg)["density_patch"]].reshape(3, 3)
    np.testing.assert_array_equal(patch[:, 0], -1.0)  # x offset -0.3 is outside
    np.testing.assert_array_equal(patch[:, 1:], 1.0)


@pytest.mark.parametrize("dyn", ["single_integrator", "unicycle"])
def test_build_observations__patch_inside_mask_equals_every_edge_test(dyn):
    # the kernel tests only the edges near each agent; the numpy twin tests all of them:
    # agents deep inside, near edges, on edges and at vertices, rotated frames too
    rng = np.random.default_rng(5)
    dom = ConvexPolygon.paper_fig1()
    v = dom.vertices
    on_edges = v + rng.uniform(0, 1, (len(v), 1)) * (np.roll(v, -1, axis=0) - v)
    pts = np.concatenate([dom.sample_uniform(rng, 60), v, on_edges])
    inp, _ = _inputs(pts, domain=dom, headings=rng.uniform(-3, 3, len(pts)))
    cfg = ObservationConfig(dynamics=dyn, patch_size=9, patch_extent=0.2)
    a = build_observations(inp, cfg, dom, densities.Uniform())
    b = build_observations_numpy(inp, cfg, dom, densities.Uniform())
    sl = observation_layout(cfg)["density_patch"]
    np.testing.assert_array_equal(a[:, sl] < 0, b[:, sl] < 0)
    outside = (a[:, sl] < 0).mean(axis=1)
    assert outside[:60].min() == 0.0 and outside[60:].min() > 0.0  # both kinds present


def test_build_observations__unicycle_frame_rotates_with_heading():
    pts = np.array([[0.5, 0.5], [0.7, 0.5]])
    cfg = ObservationConfig(dynamics="unicycle", max_neighbors=1, patch_size=0)
    inp, _ = _inputs(pts, headings=np.array([np.pi / 2, 0.0]))
    obs = build_observations(inp, cfg, SQ, densities.Uniform())
    lay = observation_layout(cfg)
    # neighbour is straight east in the world, i.e. to the right (-y) of a north-facing agent
    np.testing.assert_allclose(obs[0, lay["neighbors"]], [0.0, -0.2 / np.sqrt(2)], atol=1e-7)
    np.testing.assert_allclose(obs[0, lay["velocity"]], [0.0, 1.0], atol=1e-7)


@pytest.mark.parametrize("dyn", ["single_integrator", "double_integrator", "unicycle"])
@pytest.mark.parametrize("inc", [False, True])
def test_build_observations__kernel_equals_numpy_twin(dyn, inc):
    rng = np.random.default_rng(11)
    dom = ConvexPolygon.paper_fig1()
    pts = dom.sample_uniform(rng, 12)
    dens = densities.Gaussian((0.35, 0.25), 0.1)
    inp, _ = _inputs(
        pts,
        domain=dom,
        density=dens,
        headings=rng.uniform(-3, 3, 12),
        velocities=rng.uniform(-0.7, 0.7, (12, 2)),
        radii=rng.uniform(0.3, 1.0, 12),
    )
    cfg = ObservationConfig(
        dynamics=dyn, include_mass_centroid=inc, max_vertices=5, max_neighbors=3, patch_size=4
    )
    a = build_observations(inp, cfg, dom, dens, max_speed=0.7)
    b = build_observations_numpy(inp, cfg, dom, dens, max_speed=0.7)
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert flat_observation_space(cfg).contains(a[0])


def test_split_observations__round_trips_the_flat_vector():
    cfg = ObservationConfig(include_mass_centroid=True)
    flat = np.arange(2 * observation_size(cfg), dtype=np.float32).reshape(2, -1)
    blocks = split_observations(flat, cfg)
    assert blocks["cell"].shape == (2, cfg.max_vertices, 2)
    rebuilt = np.concatenate([b.reshape(2, -1) for b in blocks.values()], axis=1)
    np.testing.assert_array_equal(rebuilt, flat)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_vertices": 2},
        {"max_neighbors": -1},
        {"patch_size": 1.5},
        {"patch_extent": 0.0},
        {"patch_extent": float("nan")},
        {"include_mass_centroid": "yes"},
        {"dynamics": "boat"},
    ],
)
def test_observation_config__bad_values_raise(kwargs):
    with pytest.raises(ValueError):
        ObservationConfig(**kwargs)


def test_observation_layout__documented_default_ranges():
    lay = observation_layout(ObservationConfig(dynamics="unicycle", include_mass_centroid=True))
    got = {k: (v.start, v.stop) for k, v in lay.items()}
    assert got == {
        "position": (0, 2),
        "velocity": (2, 4),
        "cell": (4, 28),
        "cell_mask": (28, 40),
        "neighbors": (40, 56),
        "neighbor_mask": (56, 64),
        "density_patch": (64, 89),
        "mass": (89, 90),
        "centroid": (90, 92),
    }
