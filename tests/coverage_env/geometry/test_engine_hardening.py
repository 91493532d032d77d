"""Hardening round 3 (issue 27): the geometry under hostile and extreme inputs (far-away
domains, argument checks; the Jacobian's: tests/coverage_env/geometry/test_jacobian.py)."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.geometry import partition

ENV_DEFAULTS = {"scenario": "uniform"}

UNIT = ConvexPolygon.box(0.0, 0.0, 1.0, 1.0)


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
