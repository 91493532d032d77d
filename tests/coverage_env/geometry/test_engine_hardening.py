"""Hardening round 3 (issue 27): the geometry under hostile and extreme inputs (power
partitions' Jacobian, far-away domains, argument checks)."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.geometry import centroid_jacobian, partition

ENV_DEFAULTS = {"scenario": "uniform"}

UNIT = ConvexPolygon.box(0.0, 0.0, 1.0, 1.0)


def _fd_jacobian(P, Q, h=1e-6, **kw):
    n = len(P)
    out = np.zeros((n, 2, n, 2))
    for j in range(n):
        for v in range(2):
            Pp, Pm = P.copy(), P.copy()
            Pp[j, v] += h
            Pm[j, v] -= h
            out[:, :, j, v] = (
                partition(Pp, Q, **kw).centroid - partition(Pm, Q, **kw).centroid
            ) / (2 * h)
    return out


# -- 3. centroid_jacobian of a power partition -------------------------------------------
def test_power_partition_jacobian_matches_finite_differences():
    P = np.array([[0.3, 0.5], [0.7, 0.5]])
    w = np.array([0.0, 0.05])
    J = centroid_jacobian(partition(P, UNIT, weights=w), weights=w)
    np.testing.assert_allclose(J[0, :, 0, :], [[0.171875, 0.0], [0.0, 0.476190476]], atol=1e-6)
    np.testing.assert_allclose(J, _fd_jacobian(P, UNIT, weights=w), atol=1e-6)
    rng = np.random.default_rng(3)
    for _ in range(8):
        n = int(rng.integers(3, 9))
        P = rng.uniform(0.05, 0.95, (n, 2))
        w = rng.uniform(-0.01, 0.01, n)
        J = centroid_jacobian(partition(P, UNIT, weights=w), weights=w, sparse=True)
        fd = _fd_jacobian(P, UNIT, weights=w).reshape(2 * n, 2 * n)
        np.testing.assert_allclose(J.toarray(), fd, atol=1e-4)


def test_power_partition_without_its_weights_is_refused():
    P = np.array([[0.3, 0.5], [0.7, 0.5]])
    part = partition(P, UNIT, weights=[0.0, 0.05])
    with pytest.raises(ValueError, match=r"power partition .*weights=w"):
        centroid_jacobian(part)
    with pytest.raises(ValueError, match=r"weights must have shape \(2,\)"):
        centroid_jacobian(part, weights=[0.0])


# -- 13. (second half) a huge Gauss-Legendre order is refused, not allocated --------------
def test_jacobian_order_is_bounded():
    part = partition(np.array([[0.3, 0.5], [0.7, 0.5]]), UNIT)
    with pytest.raises(ValueError, match=r"order must be at most 64.*1000000"):
        centroid_jacobian(part, order=10**6)
    centroid_jacobian(part, order=64)


# -- 13. (first half) cost_of_partition's subdivision limit is the user's --------------------
def test_cost_of_partition_subdivisions_limit_names_the_users_value():
    from coverage_env.geometry import cost_of_partition
    from coverage_env.geometry.quadrature import MAX_SUBDIVISIONS

    P = np.array([[0.3, 0.5], [0.7, 0.5]])
    cells = partition(P, UNIT).cells
    with pytest.raises(ValueError, match=rf"at most {MAX_SUBDIVISIONS} .*got 24"):
        cost_of_partition(P, cells, UNIT, subdivisions=24)
    # the largest accepted value works whatever the geometry (long triangles: 4 s)
    long_q = ConvexPolygon.box(0.0, 0.0, 100.0, 1.0)
    P2 = np.array([[0.5, 0.5], [99.5, 0.5]])
    c = cost_of_partition(P2, partition(P2, long_q).cells, long_q, subdivisions=MAX_SUBDIVISIONS)
    assert np.isfinite(c)


# -- 20. centroid_jacobian on a Raster splits its edges at the grid lines ------------------
def test_raster_jacobian_matches_finite_differences_at_the_defaults():
    from coverage_env.densities import Raster

    rng = np.random.default_rng(5)
    dens = Raster(rng.uniform(0.1, 3.0, (7, 9)), (0.0, 0.0, 1.0, 1.0))
    P = rng.uniform(0.1, 0.9, (6, 2))
    J = centroid_jacobian(partition(P, UNIT, dens), dens)
    fd = _fd_jacobian(P, UNIT, h=1e-6, density=dens)
    np.testing.assert_allclose(J, fd, atol=1e-6)  # measured 2e-8 (uniform split: 1.4e-2)


# -- 22. complex values and a q-only callable declared time-varying -------------------------
def test_a_complex_density_is_refused():
    from coverage_env.densities import DensityFunction

    dens = DensityFunction(lambda q, t=0.0: np.ones(len(q)) + 1j * q[:, 0])
    with pytest.raises(ValueError, match="returned complex values"):
        partition(np.array([[0.3, 0.5], [0.7, 0.5]]), UNIT, dens)


def test_a_q_only_callable_declared_time_varying_is_a_value_error(make_env):
    from coverage_env.densities import DensityFunction

    dens = DensityFunction(lambda q: np.ones(len(q)), static=False)
    with pytest.raises(ValueError, match=r"could not be evaluated at \(q, t\).*static=False"):
        partition(np.array([[0.3, 0.5], [0.7, 0.5]]), UNIT, dens)
    with pytest.raises(ValueError, match="static=False"):
        make_env(n_agents=3, density=dens)


# -- 10. far from the origin, cells are computed about the domain's local origin ------------
def test_far_domain_uniform_masses_sum_to_the_area():
    from coverage_env.geometry.batched import batched_partition

    Q = ConvexPolygon.regular(9, 3e-3, center=(4.5e5, 5.2e6))
    rng = np.random.default_rng(0)
    for _ in range(10):
        P = Q.sample_uniform(rng, int(rng.integers(2, 12)))
        part = partition(P, Q)
        assert abs(part.mass.sum() - Q.area) <= 1e-12 * Q.area  # was 5.8e-8
        assert Q.contains(part.centroid).all() and part.points is not P
        np.testing.assert_array_equal(part.points, P)
        bp = batched_partition(np.stack([P, P[::-1]]), Q, None, np.zeros(2))
        assert np.abs(bp.mass.sum(axis=1) - Q.area).max() <= 1e-12 * Q.area
        np.testing.assert_array_equal(bp.points[0], P)
        np.testing.assert_allclose(bp.centroid[0], part.centroid, rtol=0, atol=1e-12)
    # near the origin nothing moves: the same numbers as before (the local origin is 0)
    assert np.all(UNIT.local_origin == 0.0)
