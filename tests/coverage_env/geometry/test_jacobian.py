"""The centroid Jacobian dC/dP (:mod:`coverage_env.geometry.jacobian`) against central finite
differences of the engine's centroids (the engine integrates the cells, the Jacobian
integrates along their edges: two independent computations), closed forms, its sparsity
pattern, power partitions and rasters, and its argument checks."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian, GaussianMixture, MovingTarget, Uniform
from coverage_env.geometry import partition
from coverage_env.geometry.jacobian import bisector_edges, centroid_jacobian
from coverage_env.scenarios import get_scenario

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


def _fig1():
    sc = get_scenario("paper-fig1")
    return sc.make_domain(), sc.make_density()


# (name, domain, density, n, time, subdivisions of the engine's cell quadrature)
JACOBIAN_CASES = [
    ("uniform-square", ConvexPolygon.unit_square(), Uniform(), 10, 0.0, None),
    ("fig1-heptagon", *_fig1(), 8, 0.0, 4),
    ("moving-target", ConvexPolygon.box(-1, -1, 1, 1), MovingTarget.circle((0, 0), 0.5), 8, 0.7, 4),
    (
        "bimodal",
        ConvexPolygon.box(-1, -1, 1, 1),
        GaussianMixture([[-0.5, -0.4], [0.45, 0.5]], 0.08, [1.0, 0.6]),
        7,
        0.0,
        4,
    ),
]


@pytest.mark.parametrize(
    "name, domain, density, n, t, s", JACOBIAN_CASES, ids=[c[0] for c in JACOBIAN_CASES]
)
@pytest.mark.parametrize("seed", [0, 1])
def test_centroid_jacobian__matches_central_finite_differences(
    name, domain, density, n, t, s, seed
):
    p = domain.sample_uniform(np.random.default_rng(seed), n)
    part = partition(p, domain, density, t, subdivisions=s)
    J = centroid_jacobian(part, density)
    # h = 1e-6 D: truncation ~h^2 and rounding ~1e-16 / h are both below 1e-9 relative; the
    # engine's quadrature at s = 4 is accurate to ~1e-10 (at its default s the finite
    # differences of its own quadrature error reach ~4e-6, measured)
    J_fd = _fd_jacobian(p, domain, h=1e-6 * domain.diameter, density=density, t=t, subdivisions=s)
    rel = np.abs(J - J_fd).max() / np.abs(J).max()
    assert rel < 1e-5, rel  # measured over 6 seeds: at most 2e-8 (uniform), 9e-10 .. 2.5e-8


def test_centroid_jacobian__closed_form_for_two_agents_on_the_unit_square():
    # p = (x1, 1/2), (x2, 1/2): V_1 = [0, m] x [0, 1], m = (x1 + x2) / 2, d = x2 - x1, and
    # the edge integrals give dC_1/dp_1 = diag(1/4, 1/(12 m d)), dC_1/dp_2 = diag(1/4, -1/(12 m d))
    x1, x2 = 0.3, 0.7
    m, d = 0.5 * (x1 + x2), x2 - x1
    part = partition([[x1, 0.5], [x2, 0.5]], ConvexPolygon.unit_square())
    J = centroid_jacobian(part)
    np.testing.assert_allclose(J[0, :, 0, :], np.diag([0.25, 1 / (12 * m * d)]), atol=1e-14)
    np.testing.assert_allclose(J[0, :, 1, :], np.diag([0.25, -1 / (12 * m * d)]), atol=1e-14)
    # by symmetry about x = 1/2 the right cell mirrors it (1 - m = m here)
    np.testing.assert_allclose(J[1, :, 1, :], np.diag([0.25, 1 / (12 * m * d)]), atol=1e-14)


def test_centroid_jacobian__blocks_vanish_outside_the_voronoi_neighbours():
    dom = ConvexPolygon.unit_square()
    p = dom.sample_uniform(np.random.default_rng(3), 30)
    part = partition(p, dom, Gaussian((0.4, 0.6), 0.05))
    J = centroid_jacobian(part, Gaussian((0.4, 0.6), 0.05))
    nz = np.abs(J).max(axis=(1, 3)) > 0
    pattern = np.eye(30, dtype=bool)
    for i, nb in enumerate(part.neighbors):
        pattern[i, nb] = True
    np.testing.assert_array_equal(nz, pattern)


def test_bisector_edges__pair_every_shared_edge_once_from_each_side():
    dom = ConvexPolygon.paper_fig1()
    part = partition(dom.sample_uniform(np.random.default_rng(4), 20), dom)
    owner, other, a, b = bisector_edges(part)
    pairs = set(zip(owner.tolist(), other.tolist()))
    expected = {(i, int(j)) for i, nb in enumerate(part.neighbors) for j in nb}
    assert pairs == expected and len(pairs) == owner.size
    # the same segment from both sides, traversed in opposite directions (both cells CCW)
    for k in range(owner.size):
        back = np.flatnonzero((owner == other[k]) & (other == owner[k]))[0]
        np.testing.assert_allclose(a[k], b[back], atol=1e-12)
        np.testing.assert_allclose(b[k], a[back], atol=1e-12)


def test_centroid_jacobian__zero_mass_cell_follows_the_c_equals_p_convention():
    # the coincident generator gets an empty cell, M = 0, C := p
    part = partition([[0.2, 0.2], [0.2, 0.2], [0.8, 0.7]], ConvexPolygon.unit_square())
    J = centroid_jacobian(part)
    np.testing.assert_array_equal(J[1, :, 1, :], np.eye(2))
    assert np.all(J[1, :, [0, 2], :] == 0)


def test_centroid_jacobian__rejects_bad_arguments():
    part = partition([[0.2, 0.2], [0.8, 0.7]], ConvexPolygon.unit_square())
    with pytest.raises(ValueError, match="Partition"):
        centroid_jacobian(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="order"):
        centroid_jacobian(part, order=0)
    with pytest.raises(ValueError, match="subdivisions"):
        centroid_jacobian(part, subdivisions=1.5)
    with pytest.raises(ValueError, match="t must be finite"):
        centroid_jacobian(part, t=float("nan"))


def test_centroid_jacobian__sparse_form_is_the_dense_matrix():
    dom = ConvexPolygon.paper_fig1()
    dens = Gaussian((0.35, 0.25), 0.1)
    part = partition(dom.sample_uniform(np.random.default_rng(6), 40), dom, dens)
    dense = centroid_jacobian(part, dens).reshape(80, 80)
    sparse = centroid_jacobian(part, dens, sparse=True)
    assert sparse.shape == (80, 80) and sparse.nnz <= 4 * (40 + sum(map(len, part.neighbors)))
    np.testing.assert_allclose(sparse.toarray(), dense, rtol=0, atol=1e-13 * np.abs(dense).max())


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


# -- 20. centroid_jacobian on a Raster splits its edges at the grid lines ------------------
def test_raster_jacobian_matches_finite_differences_at_the_defaults():
    from coverage_env.densities import Raster

    rng = np.random.default_rng(5)
    dens = Raster(rng.uniform(0.1, 3.0, (7, 9)), (0.0, 0.0, 1.0, 1.0))
    P = rng.uniform(0.1, 0.9, (6, 2))
    J = centroid_jacobian(partition(P, UNIT, dens), dens)
    fd = _fd_jacobian(P, UNIT, h=1e-6, density=dens)
    np.testing.assert_allclose(J, fd, atol=1e-6)  # measured 2e-8 (uniform split: 1.4e-2)


def test_power_partition_jacobian_with_a_gaussian_matches_finite_differences():
    dens = Gaussian((0.4, 0.55), 0.15)
    rng = np.random.default_rng(11)
    for _ in range(3):
        n = int(rng.integers(4, 8))
        P = rng.uniform(0.1, 0.9, (n, 2))
        w = rng.uniform(-0.01, 0.01, n)
        part = partition(P, UNIT, dens, weights=w, subdivisions=4)
        J = centroid_jacobian(part, dens, weights=w)
        fd = _fd_jacobian(P, UNIT, density=dens, weights=w, subdivisions=4)
        rel = np.abs(J - fd).max() / np.abs(J).max()
        assert rel < 1e-5, rel
