"""Minimum enclosing circles (Welzl) against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env.geometry import minimum_enclosing_circle
from coverage_env.geometry.reference import reference_mec


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 8, 13, 25])
def test_minimum_enclosing_circle__matches_brute_force(k):
    rng = np.random.default_rng(k)
    for _ in range(10):
        pts = rng.standard_normal((k, 2)) * rng.uniform(0.01, 10) + rng.uniform(-5, 5, 2)
        c, r = minimum_enclosing_circle(pts)
        cb, rb = reference_mec(pts)
        assert r == pytest.approx(rb, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(c, cb, atol=1e-9 * max(rb, 1e-12) + 1e-12)
        assert np.all(np.linalg.norm(pts - c, axis=1) <= r * (1 + 1e-12) + 1e-14)


def test_minimum_enclosing_circle__degenerate_sets():
    cases = {
        "single": (np.array([[1.0, 2.0]]), [1.0, 2.0], 0.0),
        "duplicates": (np.array([[1.0, 1.0]] * 4), [1.0, 1.0], 0.0),
        "pair": (np.array([[0.0, 0.0], [2.0, 0.0]]), [1.0, 0.0], 1.0),
        "collinear": (np.c_[np.linspace(-1, 3, 9), np.zeros(9)], [1.0, 0.0], 2.0),
        "square": (np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), [0.5, 0.5], np.sqrt(0.5)),
        "obtuse": (np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 0.1]]), [0.0, 0.0], 1.0),
        "cocircular": (
            np.c_[np.cos(np.arange(12) * np.pi / 6), np.sin(np.arange(12) * np.pi / 6)] * 3.0,
            [0.0, 0.0],
            3.0,
        ),
    }
    for name, (pts, c_true, r_true) in cases.items():
        c, r = minimum_enclosing_circle(pts)
        assert r == pytest.approx(r_true, abs=1e-12), name
        np.testing.assert_allclose(c, c_true, atol=1e-12, err_msg=name)


def test_minimum_enclosing_circle__many_points_is_exact_and_fast_path():
    rng = np.random.default_rng(1)
    pts = rng.standard_normal((2000, 2))
    c, r = minimum_enclosing_circle(pts)
    d = np.linalg.norm(pts - c, axis=1)
    assert d.max() <= r * (1 + 1e-12)
    on = np.sum(d >= r * (1 - 1e-9))
    assert on >= 2  # the circle is supported by boundary points
    # the minimum over the hull vertices (small set) is the same circle
    from scipy.spatial import ConvexHull

    hull = pts[ConvexHull(pts).vertices]
    cb, rb = reference_mec(hull)
    assert r == pytest.approx(rb, rel=1e-9)


@pytest.mark.parametrize("bad", [np.zeros((0, 2)), np.zeros((3, 3)), [[0.0, np.nan]]])
def test_minimum_enclosing_circle__rejects_bad_input(bad):
    with pytest.raises(ValueError):
        minimum_enclosing_circle(bad)


@pytest.mark.parametrize("scale", [1e200, 1e-200, 1e150, 1e-300])
def test_minimum_enclosing_circle__extreme_scales_keep_their_digits(scale):
    """Points near the overflow and underflow limits: the circle of the unit-scale set,
    scaled (the squares of 1e200 overflow, of 1e-200 underflow, unless computed on a
    centred, scaled copy)."""
    pts = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.5], [0.3, -0.2]])
    c1, r1 = minimum_enclosing_circle(pts)
    c, r = minimum_enclosing_circle(pts * scale)
    assert np.isfinite(r) and r > 0
    assert r == pytest.approx(r1 * scale, rel=1e-12)
    np.testing.assert_allclose(c, c1 * scale, atol=1e-12 * scale)
    far = pts * scale + 3.0 * scale  # the same set, off the origin
    cf, rf = minimum_enclosing_circle(far)
    assert rf == pytest.approx(r1 * scale, rel=1e-12)
    np.testing.assert_allclose(cf, (c1 + 3.0) * scale, rtol=1e-12)


def test_minimum_enclosing_circle__single_and_coincident_points():
    c, r = minimum_enclosing_circle([[1e200, -1e200]])
    assert r == 0.0 and np.array_equal(c, [1e200, -1e200])
    c, r = minimum_enclosing_circle(np.zeros((3, 2)))
    assert r == 0.0 and np.array_equal(c, [0.0, 0.0])
