"""Partition engine: closed forms, the paper's identities, degenerate inputs, fast vs reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from coverage_env import ConvexPolygon
from coverage_env.densities import EllipseRing, Gaussian, GaussianMixture, MovingTarget, Uniform
from coverage_env.geometry import (
    Partition,
    Performance,
    adaptive_range_cell,
    cell_integrals,
    limited_range_cell,
    partition,
    sensed_cells,
)
from coverage_env.geometry.reference import reference_cells

SQ = ConvexPolygon.unit_square()
FIG1 = ConvexPolygon.paper_fig1()


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def _same_polygon(a: np.ndarray, b: np.ndarray, tol: float = 1e-10) -> bool:
    if a.shape[0] == 0 or b.shape[0] == 0:
        return a.shape[0] == b.shape[0]
    # Hausdorff distance of the outlines (GEOS overlays of near-identical polygons can fail)
    pa, pb = shapely.Polygon(a), shapely.Polygon(b)
    return (
        shapely.hausdorff_distance(pa.exterior, pb.exterior) <= tol
        and abs(pa.area - pb.area) <= tol
    )


def _assert_close(A: Partition, B: Partition, tol: float = 1e-10) -> None:
    scale = max(1.0, float(np.max(np.abs(B.mass))))
    np.testing.assert_allclose(A.mass, B.mass, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(A.centroid, B.centroid, atol=tol, rtol=0)
    np.testing.assert_allclose(A.cost_per_agent, B.cost_per_agent, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(A.polar_moment, B.polar_moment, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(A.gradient, B.gradient, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(A.mass_rate, B.mass_rate, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(A.centroid_rate, B.centroid_rate, atol=1e-8, rtol=0)
    np.testing.assert_allclose(A.mec_radius, B.mec_radius, atol=1e-9, rtol=0)
    np.testing.assert_allclose(A.mec_center, B.mec_center, atol=1e-8, rtol=0)
    assert A.covering_radius == pytest.approx(B.covering_radius, abs=1e-10)
    assert A.cost == pytest.approx(B.cost, abs=tol * scale)
    for i in range(A.n):
        assert _same_polygon(A.cell(i), B.cell(i)), i
        np.testing.assert_array_equal(A.neighbors[i], B.neighbors[i])


# ---------------------------------------------------------------- closed forms


def test_partition__unit_square_one_agent_at_centre():
    P = partition([[0.5, 0.5]], SQ)
    assert P.cost == pytest.approx(1 / 6, abs=1e-15)
    assert P.mass[0] == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(P.centroid, [[0.5, 0.5]], atol=1e-15)
    np.testing.assert_allclose(P.gradient, 0.0, atol=1e-15)
    assert P.covering_radius == pytest.approx(np.sqrt(0.5), abs=1e-15)
    np.testing.assert_allclose(P.mec_center[0], [0.5, 0.5], atol=1e-15)
    assert P.mec_radius[0] == pytest.approx(np.sqrt(0.5), abs=1e-15)
    assert P.neighbors[0].size == 0


def test_partition__unit_square_halves():
    P = partition([[0.25, 0.5], [0.75, 0.5]], SQ)
    assert P.cost == pytest.approx(5 / 48, abs=1e-14)
    np.testing.assert_allclose(P.mass, [0.5, 0.5], atol=1e-15)
    np.testing.assert_allclose(P.centroid, [[0.25, 0.5], [0.75, 0.5]], atol=1e-15)
    assert [list(x) for x in P.neighbors] == [[1], [0]]


def test_partition__unit_square_2x2_grid():
    pts = [[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]]
    P = partition(pts, SQ)
    assert P.cost == pytest.approx(1 / 24, abs=1e-14)
    assert P.cost_lower_bound == pytest.approx(1 / 24, abs=1e-14)
    np.testing.assert_allclose(P.centroid, pts, atol=1e-15)
    # cells meet at the centre only diagonally: no edge, not neighbours
    assert [sorted(x) for x in P.neighbors] == [[1, 2], [0, 3], [0, 3], [1, 2]]


def test_partition__uniform_off_centre_centroids_closed_form():
    # two agents split [0, 1]^2 at x = 0.4: cells [0, 0.4] x [0, 1] and [0.4, 1] x [0, 1]
    P = partition([[0.3, 0.2], [0.5, 0.9]], SQ, Uniform(2.0))
    # bisector of (0.3,0.2)-(0.5,0.9) is slanted; check against polygon moments of the halves
    np.testing.assert_allclose(P.mass.sum(), 2.0, atol=1e-14)
    P = partition([[0.3, 0.5], [0.5, 0.5]], SQ, Uniform(2.0))
    np.testing.assert_allclose(P.mass, [0.8, 1.2], atol=1e-14)
    np.testing.assert_allclose(P.centroid, [[0.2, 0.5], [0.7, 0.5]], atol=1e-14)
    # H_i = 2 * (integral of (x - p_x)^2 + (y - 0.5)^2 over the rectangle)
    h0 = 2 * ((0.3**3 + 0.1**3) / 3 * 1 + 0.4 * (1 / 12))
    h1 = 2 * ((0.1**3 + 0.5**3) / 3 * 1 + 0.6 * (1 / 12))
    np.testing.assert_allclose(P.cost_per_agent, [h0, h1], atol=1e-14)


def test_partition__uniform_is_exact_against_reference_at_1e12():
    p = FIG1.sample_uniform(_rng(3), 40)
    A = partition(p, FIG1, Uniform(0.7))
    B = partition(p, FIG1, Uniform(0.7), method="reference")
    _assert_close(A, B, tol=1e-12)


# ---------------------------------------------------------------- identities


@pytest.mark.parametrize(
    "density", [None, Gaussian((0.35, 0.25), 0.1), EllipseRing(), MovingTarget.circle()]
)
def test_partition__parallel_axis_identity(density):
    p = FIG1.sample_uniform(_rng(4), 25)
    P = partition(p, FIG1, density)
    h2 = np.sum(P.mass * np.sum((p - P.centroid) ** 2, axis=1))
    assert P.cost == pytest.approx(P.cost_lower_bound + h2, rel=1e-12, abs=1e-14)
    np.testing.assert_allclose(P.gradient, 2 * P.mass[:, None] * (p - P.centroid), atol=1e-13)


def test_partition__cell_areas_sum_to_domain_area_and_contain_generators():
    for seed, n in [(0, 1), (1, 7), (2, 60), (3, 300)]:
        p = FIG1.sample_uniform(_rng(seed), n)
        P = partition(p, FIG1)
        assert P.mass.sum() == pytest.approx(FIG1.area, rel=1e-13)
        for i, c in enumerate(P.cells):
            poly = shapely.Polygon(c)
            assert poly.is_valid and poly.area > 0
            assert poly.buffer(1e-12).contains(shapely.Point(p[i]))
            # convex and counter-clockwise: every turn is a left turn
            e = np.roll(c, -1, axis=0) - c
            turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
            assert np.all(turn > -1e-14)


def test_partition__cells_are_voronoi_regions():
    """Every cell point is at least as close to its generator as to any other."""
    p = SQ.sample_uniform(_rng(5), 30)
    P = partition(p, SQ)
    for i, c in enumerate(P.cells):
        d = np.linalg.norm(c[:, None, :] - p[None, :, :], axis=2)  # (k, n)
        assert np.all(d[:, i] <= d.min(axis=1) + 1e-12)


@pytest.mark.parametrize(
    ("density", "perf", "s", "tol"),
    [
        (None, "d2", None, 1e-7),
        (None, ("power", 4.0), 1, 1e-7),  # polynomial integrand: the quadrature is exact
        (Gaussian((0.35, 0.25), 0.1), "d2", 8, 1e-5),
        (Gaussian((0.35, 0.25), 0.1), ("power", 3.0), 8, 1e-4),
    ],
)
def test_partition__gradient_matches_central_differences(density, perf, s, tol):
    """Eq. (2): the gradient of H_V is the integral of the gradient of f (the boundary terms
    cancel); checked against central differences of the computed cost."""
    rng = _rng(6)
    for _ in range(3):
        p = FIG1.sample_uniform(rng, 8)
        P = partition(p, FIG1, density, performance=perf, subdivisions=s)
        h = 1e-6
        fd = np.zeros_like(p)
        for i in range(p.shape[0]):
            for k in range(2):
                e = np.zeros_like(p)
                e[i, k] = h
                fp = partition(p + e, FIG1, density, performance=perf, subdivisions=s).cost
                fm = partition(p - e, FIG1, density, performance=perf, subdivisions=s).cost
                fd[i, k] = (fp - fm) / (2 * h)
        scale = np.max(np.abs(fd))
        np.testing.assert_allclose(P.gradient, fd, atol=tol * scale, rtol=0)


def test_partition__power_two_equals_d2():
    p = FIG1.sample_uniform(_rng(7), 12)
    g = Gaussian((0.35, 0.25), 0.1)
    A = partition(p, FIG1, g)
    B = partition(p, FIG1, g, performance=("power", 2.0))
    C = partition(p, FIG1, g, performance=Performance(2.0))
    np.testing.assert_allclose(A.cost_per_agent, B.cost_per_agent, rtol=1e-14)
    np.testing.assert_allclose(A.gradient, C.gradient, atol=1e-15)


def test_partition__power_four_uniform_closed_form():
    # one agent at the centre of the unit square: integral of r^4 = 7/180
    P = partition([[0.5, 0.5]], SQ, performance=("power", 4.0))
    assert P.cost == pytest.approx(7 / 180, rel=1e-13)


def test_partition__permutation_equivariance():
    rng = _rng(8)
    p = FIG1.sample_uniform(rng, 40)
    perm = rng.permutation(40)
    g = Gaussian((0.35, 0.25), 0.1)
    A = partition(p, FIG1, g)
    B = partition(p[perm], FIG1, g)
    np.testing.assert_allclose(B.mass, A.mass[perm], atol=1e-15)
    np.testing.assert_allclose(B.centroid, A.centroid[perm], atol=1e-15)
    np.testing.assert_allclose(B.gradient, A.gradient[perm], atol=1e-15)
    np.testing.assert_allclose(B.mec_radius, A.mec_radius[perm], atol=1e-15)
    assert B.cost == pytest.approx(A.cost, rel=1e-13)
    for i in range(40):
        assert _same_polygon(B.cell(i), A.cell(perm[i]))
        np.testing.assert_array_equal(perm[B.neighbors[i]], A.neighbors[perm[i]])


def test_partition__neighbors_are_symmetric_and_nearest_first():
    p = FIG1.sample_uniform(_rng(9), 200)
    P = partition(p, FIG1)
    for i, nb in enumerate(P.neighbors):
        d = np.linalg.norm(p[nb] - p[i], axis=1)
        assert np.all(np.diff(d) >= 0)
        for j in nb:
            assert i in P.neighbors[j]


def test_partition__rates_match_time_differences():
    dens = MovingTarget.circle(center=(0.1, 0.1), radius=0.5, omega=1.0, k=3.0)
    p = FIG1.sample_uniform(_rng(10), 10)
    t, h = 0.3, 1e-5
    P = partition(p, FIG1, dens, t)
    Pp = partition(p, FIG1, dens, t + h)
    Pm = partition(p, FIG1, dens, t - h)
    np.testing.assert_allclose(P.mass_rate, (Pp.mass - Pm.mass) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(P.centroid_rate, (Pp.centroid - Pm.centroid) / (2 * h), atol=1e-6)
    assert np.abs(P.mass_rate).max() > 1e-3  # the test is not vacuous
    Q = partition(p, FIG1, dens, t, compute_rates=False)
    assert np.all(Q.mass_rate == 0) and np.all(Q.centroid_rate == 0)
    S = partition(p, FIG1, Gaussian())
    assert np.all(S.mass_rate == 0) and np.all(S.centroid_rate == 0)


def test_partition__covering_radius_is_max_distance_to_nearest_agent():
    rng = _rng(11)
    p = FIG1.sample_uniform(rng, 15)
    P = partition(p, FIG1)
    q = np.concatenate([FIG1.sample_uniform(rng, 20000), P.vertices])
    d = np.min(np.linalg.norm(q[:, None] - p[None], axis=2), axis=1)
    assert P.covering_radius == pytest.approx(d.max(), rel=1e-12)


# ---------------------------------------------------------------- fast vs reference


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(
    "density",
    [
        None,
        Gaussian((0.35, 0.25), 0.1),
        GaussianMixture([(0, 0), (0.5, 0.5)], [0.05, 0.1]),
        MovingTarget.circle(k=4.0),
        EllipseRing(),
    ],
)
def test_partition__fast_matches_reference_random(seed, density):
    rng = _rng(100 + seed)
    dom = [FIG1, SQ, ConvexPolygon.regular(5, 1.0), ConvexPolygon.box(-1, -1, 1, 1)][seed]
    n = [3, 17, 50, 90][seed]
    p = dom.sample_uniform(rng, n)
    # the reference integrates with the fixed rule at the starting subdivision: the fast
    # engine with error control off is the same computation
    A = partition(p, dom, density, 0.4, tol=math.inf)
    B = partition(p, dom, density, 0.4, method="reference")
    _assert_close(A, B)
    # with error control the fast engine refines where that rule misses 1e-6; it is the
    # accurate one there, and agrees with the reference to the reference's own error
    C = partition(p, dom, density, 0.4)
    assert np.all(C.integration_error <= 1e-6)
    scale = max(1e-300, float(B.mass.max()))
    np.testing.assert_allclose(C.mass, B.mass, atol=1e-4 * scale, rtol=0)


def test_partition__fast_matches_reference_power():
    p = FIG1.sample_uniform(_rng(12), 20)
    g = Gaussian((0.35, 0.25), 0.1)
    for perf in [("power", 1.0), ("power", 3.0), Performance(2.5)]:
        A = partition(p, FIG1, g, performance=perf, subdivisions=2, tol=math.inf)
        B = partition(p, FIG1, g, performance=perf, subdivisions=2, method="reference")
        _assert_close(A, B)
        # d^alpha is not smooth at the generator: the fixed rule misses 1e-6 in the cost
        # (2e-4 at alpha = 1), the error-controlled one refines the triangles at p_i
        C = partition(p, FIG1, g, performance=perf, subdivisions=2)
        assert np.all(C.integration_error <= 1e-6)
        fine = partition(p, FIG1, g, performance=perf, subdivisions=2, tol=1e-9)
        np.testing.assert_allclose(C.cost_per_agent, fine.cost_per_agent, rtol=2e-6)


def _degenerate_cases():
    r = _rng(13)
    v = FIG1.vertices
    return {
        "coincident": np.array([[0.1, 0.1], [0.1, 0.1], [0.5, 0.2], [0.1, 0.1], [-0.3, 0.4]]),
        "vertices": np.array(v[:5]),
        "boundary": np.array([0.5 * (v[0] + v[1]), 0.3 * v[2] + 0.7 * v[3], [0.0, 0.0]]),
        "collinear": np.c_[np.linspace(-0.8, 0.8, 9), 0.1 * np.ones(9)],
        "diagonal": np.c_[np.linspace(-0.5, 0.5, 7), np.linspace(-0.5, 0.5, 7)],
        "single": np.array([[0.2, -0.3]]),
        "cocircular": 0.5
        * np.c_[np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)],
        "cocircular_centre": np.r_[
            [[0.0, 0.0]],
            0.5 * np.c_[np.cos(np.arange(12) * np.pi / 6), np.sin(np.arange(12) * np.pi / 6)],
        ],
        "cluster": 1e-6 * r.standard_normal((6, 2)) + [0.2, 0.2],
        "grid": np.stack(
            np.meshgrid(np.linspace(-0.6, 0.6, 5), np.linspace(-0.6, 0.6, 5)), -1
        ).reshape(-1, 2),
    }


@pytest.mark.parametrize("case", list(_degenerate_cases()))
@pytest.mark.parametrize("density", [None, Gaussian((0.35, 0.25), 0.1)])
def test_partition__fast_matches_reference_degenerate(case, density):
    p = _degenerate_cases()[case]
    A = partition(p, FIG1, density, tol=math.inf)  # the reference's fixed rule
    B = partition(p, FIG1, density, method="reference")
    _assert_close(A, B)
    for P in (A, B):
        assert all(
            np.all(np.isfinite(getattr(P, f)))
            for f in ("mass", "centroid", "gradient", "mec_center")
        )
        if density is None:
            assert P.mass.sum() == pytest.approx(FIG1.area, rel=1e-13)


def test_partition__coincident_rule_lowest_index_owns():
    p = np.array([[0.3, 0.3], [0.7, 0.7], [0.3, 0.3], [0.7, 0.7]])
    P = partition(p, SQ)
    assert P.cell(0).shape[0] >= 3 and P.cell(1).shape[0] >= 3
    assert P.cell(2).shape == (0, 2) and P.cell(3).shape == (0, 2)
    np.testing.assert_allclose(P.mass, [0.5, 0.5, 0, 0], atol=1e-15)
    np.testing.assert_array_equal(P.centroid[2:], p[2:])
    np.testing.assert_array_equal(P.mec_center[2:], p[2:])
    np.testing.assert_array_equal(P.mec_radius[2:], 0.0)
    np.testing.assert_array_equal(P.gradient[2:], 0.0)
    assert P.neighbors[2].size == 0 and list(P.neighbors[0]) == [1]


def test_partition__zero_mass_cells_have_centroid_at_generator():
    # a narrow Gaussian far from most agents underflows to exactly zero in their cells
    dens = Gaussian((-0.8, -0.8), 1e-4)
    p = np.array([[-0.8, -0.8], [1.0, 0.5], [0.2, 0.9], [0.0, 0.0]])
    for method in ("fast", "reference"):
        P = partition(p, FIG1, dens, method=method)
        assert P.mass[0] > 0
        assert np.all(P.mass[1:3] == 0.0)
        np.testing.assert_array_equal(P.centroid[1:3], p[1:3])
        for f in ("mass", "centroid", "gradient", "polar_moment", "centroid_rate"):
            assert np.all(np.isfinite(getattr(P, f)))


def test_partition__ten_thousand_agents():
    p = FIG1.sample_uniform(_rng(14), 10_000)
    P = partition(p, FIG1)
    assert P.mass.sum() == pytest.approx(FIG1.area, rel=1e-12)
    assert np.all(P.mass > 0)
    # Gersho: a random configuration costs more than the hexagonal optimum
    assert P.cost * 10_000 / FIG1.area**2 > 0.16
    assert P.offsets[-1] == P.vertices.shape[0]
    G = partition(p, FIG1, Gaussian((0.35, 0.25), 0.1), compute_mec=False)
    assert np.all(np.isfinite(G.centroid))
    # spot-check cells against the definition, clipping by every agent within 2 rho
    for i in (0, 5000, 9999):
        rho = np.max(np.linalg.norm(P.cell(i) - p[i], axis=1))
        near = np.flatnonzero(np.linalg.norm(p - p[i], axis=1) <= 2 * rho + 1e-12)
        c = reference_cells(p[near], FIG1)[int(np.flatnonzero(near == i)[0])]
        assert _same_polygon(P.cell(i), c)


def test_partition__large_n_with_clusters_and_duplicates():
    rng = _rng(15)
    p = np.concatenate(
        [
            FIG1.sample_uniform(rng, 300),
            np.repeat([[0.1, 0.1]], 20, axis=0),
            0.001 * rng.standard_normal((50, 2)) + [0.4, 0.3],
            np.c_[np.linspace(-0.5, 0.5, 30), np.full(30, -0.5)],
        ]
    )
    A = partition(p, FIG1)
    B = partition(p, FIG1, method="reference")
    _assert_close(A, B)


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("bad", "index"),
    [
        ([[0.1, 0.1], [np.nan, 0.0]], 1),
        ([[0.1, 0.1], [0.2, 0.2], [np.inf, 0.0]], 2),
        ([[5.0, 0.0], [0.2, 0.2]], 0),
        ([[0.1, 0.1], [0.2, 0.2], [0.3, 0.3], [0.0, -3.0]], 3),
    ],
)
@pytest.mark.parametrize("method", ["fast", "reference"])
def test_partition__invalid_points_raise_naming_the_index(bad, index, method):
    with pytest.raises(ValueError, match=rf"points\[{index}\]"):
        partition(bad, FIG1, method=method)


def test_partition__invalid_points_large_n_name_the_index():
    p = FIG1.sample_uniform(_rng(16), 500)
    p[321] = [10.0, 10.0]
    with pytest.raises(ValueError, match=r"points\[321\]"):
        partition(p, FIG1)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"method": "exact"},
        {"performance": "d3"},
        {"performance": ("power", 0.5)},
        {"performance": ("power", float("nan"))},
        {"subdivisions": 0},
        {"subdivisions": 1.5},
        {"subdivisions": 17},
        {"subdivisions": 10**6},
        {"tol": 0.0},
        {"tol": -1e-6},
        {"tol": float("nan")},
        {"tol": 1e-15},
        {"tol": "1e-6"},
    ],
)
def test_partition__invalid_arguments_raise(kwargs):
    with pytest.raises(ValueError):
        partition([[0.1, 0.1], [0.2, 0.3]], FIG1, Gaussian(), **kwargs)


def test_partition__bad_shapes_raise():
    for bad in ([1.0, 2.0, 3.0], np.zeros((3, 3)), np.zeros((0, 2))):
        with pytest.raises(ValueError):
            partition(bad, FIG1)


def test_partition__density_returning_nan_raises():
    from coverage_env.densities import Density

    class Bad(Density):
        def __call__(self, q, t=0.0):
            out = np.ones(q.shape[0])
            out[3] = np.nan
            return out

    with pytest.raises(ValueError, match="invalid value"):
        partition([[0.1, 0.1], [0.2, 0.3]], FIG1, Bad())


def test_partition__accepts_plain_callable_density():
    P = partition([[0.1, 0.1], [0.5, 0.3]], FIG1, lambda q: 1.0 + q[:, 0] ** 2)
    B = partition([[0.1, 0.1], [0.5, 0.3]], FIG1, lambda q: 1.0 + q[:, 0] ** 2, method="reference")
    _assert_close(P, B)  # a degree-2 polynomial: both rules are exact
    assert np.all(P.integration_error < 1e-12)


# ---------------------------------------------------------------- limited range (eq. (5))


def test_limited_range_cell__superset_then_equal_to_voronoi_cell():
    rng = _rng(17)
    p = FIG1.sample_uniform(rng, 40)
    P = partition(p, FIG1)
    for i in (0, 7, 23):
        true = shapely.Polygon(P.cell(i))
        prev_area = np.inf
        for R in (0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 5.0):
            W = limited_range_cell(i, p, FIG1, R)
            w = shapely.Polygon(W)
            assert w.buffer(1e-12).contains(true)
            assert w.area <= prev_area + 1e-14  # shrinks as R grows
            prev_area = w.area
            ref = reference_cells(p, FIG1, radius=R, algorithm="halfplanes")[i]
            assert _same_polygon(W, ref)
            rho = np.max(np.linalg.norm(W - p[i], axis=1))
            if R >= 2 * rho:
                assert _same_polygon(W, P.cell(i))
        assert _same_polygon(limited_range_cell(i, p, FIG1, np.inf), P.cell(i))


def test_adaptive_range_cell__gives_true_cell_and_doubling_radius():
    rng = _rng(18)
    p = FIG1.sample_uniform(rng, 30)
    P = partition(p, FIG1)
    for i in range(0, 30, 5):
        for r0 in (None, 0.01, 0.3, 10.0):
            cell, R = adaptive_range_cell(i, p, FIG1, r0)
            assert _same_polygon(cell, P.cell(i))
            rho = np.max(np.linalg.norm(cell - p[i], axis=1))
            assert R >= 2 * rho
            start = 2 * np.sqrt(FIG1.area / 30) if r0 is None else r0
            k = np.log2(R / start)
            assert abs(k - round(k)) < 1e-12 and round(k) >= 0
            assert round(k) == 0 or R / 2 < 2 * rho  # the first radius of the doubling that works


def test_sensed_cells__batched_forms_agree_with_single_cells():
    rng = _rng(19)
    p = FIG1.sample_uniform(rng, 70)
    v, o, r = sensed_cells(p, FIG1, 0.3)
    assert np.all(r == 0.3) and o.shape == (71,)
    for i in (0, 33, 69):
        assert _same_polygon(v[o[i] : o[i + 1]], limited_range_cell(i, p, FIG1, 0.3))
    va, oa, ra, nb, nbo = sensed_cells(p, FIG1, "adaptive", return_neighbors=True)
    P = partition(p, FIG1)
    for i in range(70):
        assert _same_polygon(va[oa[i] : oa[i + 1]], P.cell(i))
        np.testing.assert_array_equal(nb[nbo[i] : nbo[i + 1]], P.neighbors[i])
        assert ra[i] == adaptive_range_cell(i, p, FIG1)[1]


def test_limited_range__invalid_arguments_raise():
    p = [[0.1, 0.1], [0.2, 0.3]]
    for bad in (0.0, -1.0, float("nan"), "big"):
        with pytest.raises(ValueError):
            limited_range_cell(0, p, FIG1, bad)
        with pytest.raises(ValueError):
            sensed_cells(p, FIG1, bad)
    with pytest.raises(ValueError):
        limited_range_cell(2, p, FIG1, 1.0)
    with pytest.raises(ValueError, match=r"points\[1\]"):
        sensed_cells([[0.1, 0.1], [9.0, 9.0]], FIG1, 1.0)


# ---------------------------------------------------------------- cell integrals


@pytest.mark.parametrize("density", [None, Gaussian((0.35, 0.25), 0.1), MovingTarget.circle()])
def test_cell_integrals__match_partition_on_voronoi_cells(density):
    p = FIG1.sample_uniform(_rng(20), 25)
    P = partition(p, FIG1, density, 0.7)
    m, c, h, md, cd = cell_integrals(P.vertices, P.offsets, p, density, 0.7)
    np.testing.assert_allclose(m, P.mass, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(c, P.centroid, atol=1e-13)
    np.testing.assert_allclose(h, P.cost_per_agent, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(md, P.mass_rate, atol=1e-13)
    np.testing.assert_allclose(cd, P.centroid_rate, atol=1e-12)


def test_cell_integrals__limited_cells_are_larger():
    p = FIG1.sample_uniform(_rng(21), 25)
    v, o, _ = sensed_cells(p, FIG1, 0.15)
    m, c, h, _, _ = cell_integrals(v, o, p)
    P = partition(p, FIG1)
    assert np.all(m >= P.mass - 1e-14)
    assert m.sum() > FIG1.area


def test_cell_integrals__invalid_offsets_raise():
    with pytest.raises(ValueError):
        cell_integrals(np.zeros((3, 2)), [0, 2], np.zeros((1, 2)))
    with pytest.raises(ValueError):
        cell_integrals(np.zeros((3, 2)), [0, 3], np.zeros((2, 2)))


# ---------------------------------------------------------------- packaging


def test_geometry__import_compiles_nothing():
    import subprocess
    import sys

    code = (
        "import sys, coverage_env.geometry; "
        "assert 'numba' not in sys.modules, 'numba imported at import time'; "
        "assert 'coverage_env.geometry._kernels' not in sys.modules; "
        "kernels = [m for m in sys.modules if m.startswith('coverage_env.geometry._k')]; "
        "assert kernels == ['coverage_env.geometry._k_layout'], kernels"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_geometry__warmup_runs():
    from coverage_env.geometry import warmup

    warmup()
    assert partition([[0.1, 0.1]], FIG1).mass[0] == pytest.approx(FIG1.area, rel=1e-13)


def test_geometry__benchmark_script_runs(capsys):
    from benchmarks.geometry import timing_table

    timing_table(repeats=1, sizes=(4,), reference_max=4)
    out = capsys.readouterr().out
    assert out.count("\n") >= 5 and "ring" in out
