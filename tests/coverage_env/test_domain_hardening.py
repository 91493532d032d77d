"""ConvexPolygon far from the origin, at extreme scales, with many vertices, and on bad input."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from coverage_env import ConvexPolygon

FIG1 = ConvexPolygon.paper_fig1()
LONLAT = np.array([-122.4194, 37.7749])  # a field given in degrees


def _moved(base: ConvexPolygon, scale: float, offset) -> ConvexPolygon:
    return ConvexPolygon(base.vertices * scale + np.asarray(offset, dtype=float))


# ------------------------------------------------------------ moments far from the origin


def test_lonlat_field__centroid_inside_and_polar_moment_exact():
    # a 20 m field in lon/lat (a 1e-4 extent far from the origin): moments taken about
    # the global origin would put the centroid 1.26 diameters away and the moment below 0
    Q = _moved(FIG1, 1e-4, LONLAT)
    assert Q.contains(Q.centroid[None]).tolist() == [True]
    np.testing.assert_allclose(Q.centroid, FIG1.centroid * 1e-4 + LONLAT, rtol=0, atol=1e-12)
    assert Q.polar_moment == pytest.approx(FIG1.polar_moment * 1e-16, rel=1e-8)
    assert Q.area == pytest.approx(FIG1.area * 1e-8, rel=1e-10)


def test_tiny_lonlat_field__is_a_polygon_not_zero_area():
    Q = _moved(FIG1, 1e-5, LONLAT)  # about 2 m: was "zero area"
    assert Q.area == pytest.approx(FIG1.area * 1e-10, rel=1e-8)
    assert Q.contains(Q.centroid[None])[0]


def test_unit_box_far_from_origin__closed_forms():
    Q = ConvexPolygon.box(1e6, 1e6, 1e6 + 1, 1e6 + 1)  # was rejected as zero area
    assert Q.area == 1.0
    np.testing.assert_array_equal(Q.centroid, [1e6 + 0.5, 1e6 + 0.5])
    assert Q.polar_moment == pytest.approx(1.0 / 6.0, rel=1e-12)
    assert Q.diameter == pytest.approx(np.sqrt(2.0), rel=1e-15)


def test_heptagon_far_from_origin__centroid_at_its_centre():
    Q = ConvexPolygon.regular(7, center=(1e6, 1e6))  # the centroid was 4.87 away
    np.testing.assert_allclose(Q.centroid, [1e6, 1e6], rtol=0, atol=1e-9)
    # k isosceles triangles (apex at the centre, base s, height h): J = k s h (h^2/4 + s^2/48)
    k, r = 7, 1.0
    side = 2 * r * np.sin(np.pi / k)
    inr = r * np.cos(np.pi / k)
    exact = k * side * inr * (inr**2 / 4 + side**2 / 48)
    assert Q.polar_moment == pytest.approx(exact, rel=1e-9)


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1.0, 1e3, 1e6])
@pytest.mark.parametrize("offset", [(0.0, 0.0), (1e6, -2e6), (-3.7e3, 4.1e3)])
def test_moved_and_scaled_polygon__every_quantity_follows(scale, offset):
    off = np.asarray(offset) * scale  # offsets up to 2e6 diameters
    Q = _moved(FIG1, scale, off)
    assert Q.n_vertices == FIG1.n_vertices
    assert Q.area == pytest.approx(FIG1.area * scale**2, rel=1e-8)
    np.testing.assert_allclose((Q.centroid - off) / scale, FIG1.centroid, rtol=0, atol=1e-8)
    assert Q.polar_moment == pytest.approx(FIG1.polar_moment * scale**4, rel=1e-7)
    assert Q.diameter == pytest.approx(FIG1.diameter * scale, rel=1e-9)
    np.testing.assert_allclose(Q.edge_normals, FIG1.edge_normals, rtol=0, atol=1e-8)
    # sampling: the same points, moved
    a = FIG1.sample_uniform(np.random.default_rng(5), 400)
    b = Q.sample_uniform(np.random.default_rng(5), 400)
    np.testing.assert_allclose((b - off) / scale, a, rtol=0, atol=1e-8)
    assert Q.contains(b).all()
    Q.validate_points(b)
    # containment and projection of points around Q, moved
    rng = np.random.default_rng(1)
    p0 = rng.uniform(-2.5, 2.5, (300, 2))
    far = np.abs(FIG1.signed_distance(p0)) > 1e-6  # away from the boundary
    p = p0 * scale + off
    np.testing.assert_array_equal(Q.contains(p)[far], FIG1.contains(p0)[far])
    np.testing.assert_allclose(
        Q.signed_distance(p) / scale, FIG1.signed_distance(p0), rtol=0, atol=1e-8
    )
    proj = Q.project(p)
    np.testing.assert_allclose((proj - off) / scale, FIG1.project(p0), rtol=0, atol=1e-8)
    assert Q.contains(proj, tol=0.0).all()
    assert Q.contains(Q.centroid[None])[0]


def test_contains__tolerance_is_relative_to_the_diameter():
    small = ConvexPolygon.box(0.0, 0.0, 1e-9, 1e-9)
    # 1e-13 outside is 1e-4 diameters: outside (the old absolute floor of 1e-12 said inside)
    assert not small.contains([[1e-9 + 1e-13, 5e-10]])[0]
    assert small.contains([[1e-9, 5e-10]])[0]


def test_sliver__is_valid_and_sampled_inside():
    Q = ConvexPolygon([(0, 0), (1, 0), (1, 1e-8), (0, 1e-8)])
    assert Q.area == pytest.approx(1e-8, rel=1e-12)
    p = Q.sample_uniform(np.random.default_rng(0), 1000)
    assert Q.contains(p, tol=0.0).all()


# ------------------------------------------------------------ diameter: rotating calipers


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.integers(3, 300), st.floats(1e-3, 1.0))
def test_diameter__equals_the_all_pairs_maximum(seed, k, aspect):
    rng = np.random.default_rng(seed)
    pts = rng.standard_normal((k, 2)) * np.array([1.0, aspect])
    hull = shapely.MultiPoint(pts).convex_hull
    if hull.geom_type != "Polygon":
        return
    try:
        Q = ConvexPolygon(np.asarray(hull.exterior.coords)[:-1])
    except ValueError:
        return
    d = Q.vertices[:, None, :] - Q.vertices[None, :, :]
    assert Q.diameter == pytest.approx(float(np.sqrt(np.max(np.sum(d * d, -1)))), rel=1e-14)


@pytest.mark.parametrize("k", [9, 10, 101, 20000])
def test_regular__many_vertices_in_linear_memory(k):
    tracemalloc.start()
    try:
        Q = ConvexPolygon.regular(k, radius=3.0, center=(1e5, 1e5))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # the old all-pairs diameter needed k^2 * 16 bytes (6.4 GB at k = 20000)
    assert peak < 4096 * k + 2e6
    exact = 6.0 if k % 2 == 0 else 6.0 * np.cos(np.pi / (2 * k))
    # vertices at 1e5 carry 1.5e-11 of rounding: that is the precision there
    assert Q.diameter == pytest.approx(exact, rel=1e-10)
    assert Q.area == pytest.approx(0.5 * k * 9.0 * np.sin(2 * np.pi / k), rel=1e-9)


# ------------------------------------------------------------ clear errors


def test_sample_uniform__swapped_arguments_name_the_problem():
    Q = ConvexPolygon.unit_square()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="numpy.random.Generator as its first argument, got 16"):
        Q.sample_uniform(16, rng)  # type: ignore[arg-type]
    for bad in (-1, 2.5, True, "3", None):
        with pytest.raises(ValueError, match="n must be a non-negative integer"):
            Q.sample_uniform(rng, bad)  # type: ignore[arg-type]
    assert Q.sample_uniform(rng, np.int64(3)).shape == (3, 2)  # numpy integers are numbers


@pytest.mark.parametrize(
    "vertices, message",
    [
        ([[0, 0], [np.nan, 0], [0, 1]], r"vertex 1 is not finite: \[nan, 0.0\]"),
        ([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], r"not convex: the turn at vertex 2"),
        ([[0, 0], [1, 0], [0, 0], [0, 1]], r"vertex 2 \[0.0, 0.0\] repeats vertex 0"),
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "zero area"),
        ([[0, 0], [1j, 0], [0, 1]], "real numbers, got an array of dtype complex128"),
        ([["a", "b"], [1, 0], [0, 1]], "real numbers"),
        ([[0, 0], [1], [0, 1]], r"\(k, 2\) array of real numbers"),
        ([[1e6, 1e6]] * 4, "at least 3 distinct vertices"),
        ([[0, 0], [1, 0], [1, 1e-14], [0, 1e-14]], "at least 3 distinct|zero area"),
        (None, "real numbers"),
        ([[0, 0], [1e200, 0], [0, 1e200]], "outside the supported sizes"),
        ([[0, 0], [1e-200, 0], [0, 1e-200]], "outside the supported sizes"),
    ],
)
def test_init__bad_vertices_give_a_clear_value_error(vertices, message):
    with pytest.raises(ValueError, match=message):
        ConvexPolygon(vertices)


def test_init__clockwise_and_repeated_closing_vertex_are_normalised():
    Q = ConvexPolygon([[0, 0], [0, 1], [1, 1], [1, 0], [1, 0], [0, 0]])
    assert Q.n_vertices == 4 and Q.area == 1.0
    R = ConvexPolygon.box(0, 0, 1, 1)
    assert set(map(tuple, Q.vertices.tolist())) == set(map(tuple, R.vertices.tolist()))


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: ConvexPolygon.regular(5, center=(0.0,)), "center must be two finite numbers"),
        (lambda: ConvexPolygon.regular(5, center=(np.nan, 0)), "center must be two finite"),
        (lambda: ConvexPolygon.regular(5.5), "integer k >= 3"),
        (lambda: ConvexPolygon.regular(True), "integer k >= 3"),
        (lambda: ConvexPolygon.regular(5, radius=np.inf), "radius must be finite"),
        (lambda: ConvexPolygon.regular(5, phase=np.nan), "phase must be finite"),
        (lambda: ConvexPolygon.box(0, 0, np.nan, 1), "xmax must be finite"),
        (lambda: ConvexPolygon.box(0, 0, "1", 1), "xmax must be a real number"),
        (lambda: ConvexPolygon.box(1, 0, 0, 1), "xmax > xmin"),
    ],
)
def test_constructors__bad_arguments_give_a_clear_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_constructors__accept_numpy_scalars():
    Q = ConvexPolygon.regular(np.int64(6), np.float32(2.0), np.array([1.0, 2.0]), np.float64(0.1))
    np.testing.assert_allclose(Q.centroid, [1.0, 2.0], atol=1e-15)
    assert ConvexPolygon.box(np.float32(0), np.int32(0), np.int64(2), np.float64(1)).area == 2.0


def test_project__non_finite_point_is_named_and_huge_points_land_in_q():
    Q = ConvexPolygon.unit_square()
    with pytest.raises(ValueError, match=r"points\[1\] is not finite"):
        Q.project([[0.5, 0.5], [np.inf, 0.0]])
    p = Q.project([[1e308, 1e308], [-1e300, 0.5], [0.5, -1e200]])
    assert np.isfinite(p).all() and Q.contains(p, tol=0.0).all()
    np.testing.assert_array_equal(p[0], [1.0, 1.0])
    np.testing.assert_allclose(p[2], [0.5, 0.0], atol=1e-12)


def test_project__many_points_many_vertices_in_bounded_memory():
    Q = ConvexPolygon.regular(2000)
    pts = np.random.default_rng(0).uniform(-3, 3, (5000, 2))
    tracemalloc.start()
    try:
        proj = Q.project(pts)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 200e6  # the unblocked (m, k, 2) temporaries needed 5 x 160 MB
    r = np.linalg.norm(proj, axis=1)
    outside = np.linalg.norm(pts, axis=1) > 1.0
    assert np.all(r[outside] <= 1.0 + 1e-12) and np.all(r[outside] >= np.cos(np.pi / 2000) - 1e-12)


def test_init__turns_below_the_rounding_are_thinned_not_all_dropped():
    # at 1e7 the 20000 turns of a unit circle are below the rounding of the coordinates:
    # every other vertex goes (the shape stays), instead of all of them ("zero area")
    Q = ConvexPolygon.regular(20000, center=(1e7, 1e7))
    assert 3 < Q.n_vertices < 20000
    assert Q.area == pytest.approx(np.pi, rel=1e-6)
    assert Q.diameter == pytest.approx(2.0, rel=1e-8)
    # exactly collinear runs go in O(log) rounds
    e = np.linspace(0.0, 1.0, 1001)[:-1]
    zero, one = np.zeros_like(e), np.ones_like(e)
    edges = [np.c_[e, zero], np.c_[one, e], np.c_[1 - e, one], np.c_[zero, 1 - e]]
    B = ConvexPolygon(np.concatenate(edges))
    assert B.vertices.tolist() == [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


def test_local_edge_offsets__describe_q_about_its_local_origin():
    Q = _moved(FIG1, 1e-4, LONLAT)
    o, off = Q.local_origin, Q.local_edge_offsets
    assert np.linalg.norm(o - Q.centroid) < Q.diameter  # near Q, not (0, 0)
    s = (Q.vertices - o) @ Q.edge_normals.T - off  # every vertex on or inside every edge
    assert np.all(s <= 1e-15 * Q.diameter)
    np.testing.assert_allclose(np.diag(s), 0.0, atol=1e-15 * Q.diameter)
    # (0, 0) itself for Q near the origin: then they are edge_offsets exactly
    np.testing.assert_array_equal(FIG1.local_origin, [0.0, 0.0])
    np.testing.assert_array_equal(FIG1.local_edge_offsets, FIG1.edge_offsets)
    with pytest.raises(ValueError):
        Q.local_origin[0] = 1.0  # read-only
