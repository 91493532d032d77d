import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coverage_env import ConvexPolygon


def test_box__closed_form_moments():
    Q = ConvexPolygon.box(0, 0, 2, 1)
    assert Q.area == pytest.approx(2.0, abs=1e-15)
    np.testing.assert_allclose(Q.centroid, [1.0, 0.5], atol=1e-15)
    # polar moment of a w x h rectangle about its centroid: A (w^2 + h^2) / 12
    assert Q.polar_moment == pytest.approx(2.0 * (4 + 1) / 12, abs=1e-14)
    assert Q.diameter == pytest.approx(np.sqrt(5))
    assert Q.bounds == (0.0, 0.0, 2.0, 1.0)


def test_init__normalises_to_ccw_and_drops_redundant_vertices():
    Q = ConvexPolygon([[0, 0], [0, 1], [1, 1], [1, 0], [0.5, 0], [0, 0]])
    assert Q.n_vertices == 4
    x, y = Q.vertices[:, 0], Q.vertices[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0


@pytest.mark.parametrize(
    "vertices, message",
    [
        ([[0, 0], [1, 0]], "at least 3"),
        ([[0, 0], [1, 0], [2, 0]], "zero area"),
        ([[0, 0], [np.nan, 0], [0, 1]], "vertex 1 is not finite"),
        ([[0, 0], [1, 0], [np.inf, 1]], "vertex 2 is not finite"),
        ([[0, 0], [1, 0], [0.2, 0.2], [0, 1]], "not convex"),
        (
            [[1, 0], [-0.809, 0.588], [0.309, -0.951], [0.309, 0.951], [-0.809, -0.588]],
            "self-intersecting",
        ),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "shape"),
    ],
)
def test_init__rejects_bad_polygons(vertices, message):
    with pytest.raises(ValueError, match=message):
        ConvexPolygon(vertices)


def test_regular__area_matches_closed_form():
    Q = ConvexPolygon.regular(6, radius=2.0)
    assert Q.area == pytest.approx(3 * np.sqrt(3) / 2 * 4)
    with pytest.raises(ValueError, match="k >= 3"):
        ConvexPolygon.regular(2)


def test_contains__boundary_inside_outside():
    Q = ConvexPolygon.unit_square()
    mask = Q.contains([[0.5, 0.5], [0, 0], [1, 0.5], [1.0001, 0.5], [-1e-3, 0.2]])
    assert mask.tolist() == [True, True, True, False, False]


def test_project__returns_nearest_boundary_point():
    Q = ConvexPolygon.unit_square()
    p = Q.project([[2.0, 0.5], [-1.0, -1.0], [0.3, 0.4], [0.5, 3.0]])
    np.testing.assert_allclose(p, [[1.0, 0.5], [0.0, 0.0], [0.3, 0.4], [0.5, 1.0]])


def test_sample_uniform__inside_and_deterministic():
    Q = ConvexPolygon.paper_fig1()
    a = Q.sample_uniform(np.random.default_rng(3), 2000)
    b = Q.sample_uniform(np.random.default_rng(3), 2000)
    np.testing.assert_array_equal(a, b)
    assert Q.contains(a).all()
    # the sample mean approaches the centroid (standard error ~ 0.6 / sqrt(2000))
    np.testing.assert_allclose(a.mean(axis=0), Q.centroid, atol=0.05)


def test_validate_points__names_bad_index():
    Q = ConvexPolygon.unit_square()
    with pytest.raises(ValueError, match=r"points\[1\] is not finite"):
        Q.validate_points([[0.5, 0.5], [np.nan, 0.1]])
    with pytest.raises(ValueError, match=r"points\[2\] = \[2.0, 0.5\] lies outside"):
        Q.validate_points([[0.5, 0.5], [0.1, 0.1], [2.0, 0.5]])


def test_pickle__round_trip():
    Q = ConvexPolygon.paper_fig1()
    R = pickle.loads(pickle.dumps(Q))
    assert R == Q and R.area == Q.area


@settings(max_examples=40, deadline=None)
@given(
    st.integers(3, 12),
    st.floats(0.1, 10.0),
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.integers(0, 2**31 - 1),
)
def test_random_convex_polygon__properties(k, r, cx, cy, seed):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    pts = np.c_[cx + r * np.cos(ang), cy + r * np.sin(ang)]
    if np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 1e-3:
        return
    Q = ConvexPolygon(pts)
    assert 0 < Q.area <= np.pi * r * r + 1e-9
    assert Q.contains(Q.centroid[None])[0]
    q = rng.uniform(-20, 20, (50, 2))
    proj = Q.project(q)
    assert Q.contains(proj, tol=1e-9).all()
    inside = Q.contains(q)
    np.testing.assert_array_equal(proj[inside], q[inside])
