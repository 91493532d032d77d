"""Error-controlled density integrals: the tolerance is met, the estimate bounds the true
error (against an independent reference), a density that cannot meet it warns, budgets are
bounded."""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest
import shapely

from benchmarks.accuracy import duffy_integrals, measures
from coverage_env import ConvexPolygon
from coverage_env.densities import (
    DensityFunction,
    EllipseRing,
    Gaussian,
    Line,
    MovingTarget,
    Raster,
    Uniform,
)
from coverage_env.geometry import (
    DEFAULT_TOL,
    IntegrationWarning,
    cell_integrals,
    fan_node_table,
    partition,
    sensed_cells,
)
from coverage_env.geometry.batched import batched_partition
from coverage_env.geometry.quadrature import stacked_tables

BOX = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)
PENTAGON = ConvexPolygon.regular(5, 1.0)


def _ring(q):
    e = 1.4 * q[:, 0] ** 2 + 0.6 * q[:, 1] ** 2 - 0.3
    return np.exp(-500.0 * e * e)


def _reference(P, dens, t, k):
    return np.array(
        [
            duffy_integrals(P.cell(i), P.points[i], dens, t, k)
            if P.cell(i).shape[0] >= 3
            else np.zeros(4)
            for i in range(P.n)
        ]
    )


CASES = [
    ("ring callable", PENTAGON, DensityFunction(_ring), 0.0, 12, 40),
    ("gaussian 1e-3 off-centre", BOX, Gaussian((0.55, -0.3), 1e-3), 0.0, 16, 24),
    ("moving target k=500", BOX, MovingTarget.circle(k=500.0), 0.7, 8, 40),
    ("line k=500", BOX, Line(k=500.0), 0.0, 6, 40),
]


@pytest.mark.parametrize("name,dom,dens,t,n,k", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("tol", [1e-6, 1e-4])
def test_tolerance__met_and_the_estimate_bounds_the_true_error(name, dom, dens, t, n, k, tol):
    """Sharp densities that the declared subdivision alone gets wrong by up to 30 %: every
    cell within tol of an independent reference (a collapsed Gauss product rule from
    another fan apex), and within its own estimate."""
    p = dom.sample_uniform(np.random.default_rng(7), n)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IntegrationWarning)
        P = partition(p, dom, dens, t, tol=tol, compute_mec=False)
    ref = _reference(P, dens, t, k)
    _, true = measures(P, ref)
    assert np.all(P.integration_error <= tol)
    assert np.all(true <= tol), (true.max(), tol)
    assert np.all(true <= P.integration_error + 1e-13), np.max(true - P.integration_error)
    # the estimate is no gross overestimate either where it matters
    assert P.integration_error.max() < 1e3 * max(true.max(), 1e-12)


def test_tolerance__fixed_rule_would_have_missed_it():
    """The issue's case: a user's ring through DensityFunction at subdivisions = 1 was off by
    tens of percent without warning; the fixed rule (tol = inf) still is, and says so by an
    infinite estimate."""
    p = PENTAGON.sample_uniform(np.random.default_rng(7), 12)
    dens = DensityFunction(_ring)
    fixed = partition(p, PENTAGON, dens, tol=math.inf)
    good = partition(p, PENTAGON, dens)
    assert np.all(np.isinf(fixed.integration_error))
    big = good.mass > 1e-3 * good.mass.sum()
    assert np.max(np.abs(fixed.mass - good.mass)[big] / good.mass[big]) > 0.05
    assert np.all(good.integration_error <= DEFAULT_TOL)


def test_tolerance__narrow_gaussian_mass_matches_its_closed_form():
    """Gaussian((0.3, 0.2), 1e-4) lies well inside the box: its mass is 2 pi 1e-4 (the fixed
    rule gave 7e-7, -99.9 %)."""
    g = Gaussian((0.3, 0.2), 1e-4)
    for pts in ([[0.0, 0.0]], BOX.sample_uniform(np.random.default_rng(3), 16)):
        P = partition(pts, BOX, g)
        assert P.mass.sum() == pytest.approx(2 * np.pi * 1e-4, rel=2e-6)
        assert np.all(P.integration_error <= 1e-6)


def test_tolerance__uniform_keeps_its_closed_form():
    p = BOX.sample_uniform(np.random.default_rng(1), 9)
    P = partition(p, BOX, Uniform(2.0))
    assert np.all(P.integration_error == 0.0)
    assert P.mass.sum() == pytest.approx(2.0 * 4.0, rel=1e-14)


def test_tolerance__polynomial_density_is_exact_without_refinement():
    """A degree-2 density times |q - p|^2 is degree 4: the rule is exact, the estimate ~0."""
    p = BOX.sample_uniform(np.random.default_rng(2), 5)
    P = partition(p, BOX, lambda q: 1.0 + q[:, 0] ** 2)
    assert np.all(P.integration_error < 1e-13)
    assert P.mass.sum() == pytest.approx(4.0 + 4.0 / 3.0, rel=1e-13)


def _step(q):
    return np.where(q[:, 0] > 0.1234, 1.0, 0.1)


def test_tolerance__discontinuous_callable_warns_naming_density_cell_and_error():
    p = np.array([[-0.5, -0.5], [0.5, 0.5], [-0.5, 0.5], [0.5, -0.5]])
    dens = DensityFunction(_step)
    t0 = time.process_time()
    with pytest.warns(IntegrationWarning, match=r"DensityFunction.*cell \d.*error of") as rec:
        P = partition(p, BOX, dens, tol=1e-9)
    assert time.process_time() - t0 < 60.0  # the budget is bounded
    assert "above tol = 1e-09" in str(rec[0].message)
    over = P.integration_error > 1e-9
    assert over.any()
    # the exact mass: 0.1 area + 0.9 area(cell and {x > 0.1234}); cells the jump does not
    # cross meet the tolerance, the others do not and are right to warn (at a jump the
    # estimate is only indicative: no sampling sees a sliver between the nodes)
    right = shapely.box(0.1234, -2.0, 2.0, 2.0)
    cells = [shapely.Polygon(P.cell(i)) for i in range(4)]
    exact = np.array([0.1 * c.area + 0.9 * c.intersection(right).area for c in cells])
    crossed = np.array([c.intersects(right) and not right.contains(c) for c in cells])
    assert np.array_equal(over, crossed)
    err = np.abs(P.mass - exact) / exact
    assert np.all(err[~crossed] < 1e-14) and np.all(err[crossed] > 1e-9)
    with pytest.raises(ValueError, match="estimated relative integration error"):
        partition(p, BOX, dens, tol=1e-9, strict=True)


@pytest.mark.parametrize("s", [17, 32, 10**6])
def test_tolerance__subdivisions_are_bounded(s):
    t0 = time.process_time()
    with pytest.raises(ValueError, match="at most 16"):
        partition([[0.0, 0.0]], BOX, Gaussian(), subdivisions=s)
    with pytest.raises(ValueError, match="1 .. 16"):
        DensityFunction(_ring, subdivisions=s)
    assert time.process_time() - t0 < 1.0


def test_tolerance__largest_node_tables_are_fast():
    t0 = time.process_time()
    stacked_tables.cache_clear()
    table, off = stacked_tables(16)  # tables 1 .. 64: 1.4e6 rows
    assert time.process_time() - t0 < 5.0
    assert off[-1] == table.shape[0] == sum(16 * k * k for k in range(1, 65))
    assert fan_node_table(64)[:, 2].sum() == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), 1e-14, 2.0, "1e-6", True])
def test_tolerance__invalid_tol_raises(bad):
    with pytest.raises(ValueError, match="tol"):
        partition([[0.0, 0.0]], BOX, Gaussian(), tol=bad)


def test_tolerance__batched_partition_passes_tol_and_reports_the_estimate():
    rng = np.random.default_rng(4)
    pts = np.stack([BOX.sample_uniform(rng, 8) for _ in range(3)])
    ring = EllipseRing()
    for dens in (ring, DensityFunction(ring)):
        for tol in (1e-6, 1e-3):
            bp = batched_partition(pts, BOX, dens, tol=tol)
            for b in range(3):
                P = partition(pts[b], BOX, dens, tol=tol, compute_mec=False, compute_rates=False)
                np.testing.assert_allclose(bp.mass[b], P.mass, rtol=1e-12, atol=1e-300)
                np.testing.assert_allclose(bp.integration_error[b], P.integration_error, rtol=1e-9)
                assert np.array_equal(bp.env(b).integration_error, bp.integration_error[b])
    with pytest.warns(IntegrationWarning, match="env 0"):
        sharp = EllipseRing(k=1e6)
        batched_partition(np.stack([pts[0], pts[1]]), BOX, sharp, tol=1e-12, subdivisions=1)


def test_tolerance__cell_integrals_tol_and_estimate():
    p = BOX.sample_uniform(np.random.default_rng(5), 10)
    v, o, _ = sensed_cells(p, BOX, math.inf)
    ring = EllipseRing()
    m, c, h, _, _, err = cell_integrals(v, o, p, ring, domain=BOX, return_error=True)
    P = partition(p, BOX, ring)
    np.testing.assert_allclose(m, P.mass, rtol=1e-12)
    np.testing.assert_array_equal(err, P.integration_error)
    m3, *_ = cell_integrals(v, o, p, ring, domain=BOX, tol=1e-3)
    assert np.max(np.abs(m3 - m) / m.max()) < 1e-3
    assert len(cell_integrals(v, o, p, ring)) == 5  # the signature of before


def test_cell_integrals__clockwise_cell_raises():
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    ok = cell_integrals(sq, [0, 4], [[0.5, 0.5]])
    assert ok[0][0] == pytest.approx(1.0, rel=1e-14)
    with pytest.raises(ValueError, match="cell 1 is clockwise"):
        cell_integrals(np.r_[sq, sq[::-1]], [0, 4, 8], [[0.5, 0.5], [0.5, 0.5]])
    with pytest.raises(ValueError, match="clockwise"):
        cell_integrals(sq[::-1], [0, 4], [[0.5, 0.5]], Gaussian())


@pytest.mark.parametrize("shape", [(2, 2), (9, 5), (64, 64)])
def test_raster__integrated_exactly(shape):
    """A raster is bilinear on each grid square: the engine splits the cells along the grid
    lines and integrates exactly; the reference clips each cell to every square (shapely)."""
    from benchmarks.accuracy import raster_integrals

    rng = np.random.default_rng(shape[0])
    values = rng.uniform(0.0, 1.0, shape)
    if shape == (64, 64):
        values = (np.indices(shape).sum(axis=0) % 2).astype(float)  # checkerboard
    ras = Raster(values, BOX.bounds)
    p = BOX.sample_uniform(rng, 16)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IntegrationWarning)
        P = partition(p, BOX, ras)
    ref = np.array([raster_integrals(P.cell(i), p[i], ras) for i in range(16)])
    np.testing.assert_allclose(P.mass, ref[:, 0], rtol=1e-12)
    np.testing.assert_allclose(P.cost_per_agent, ref[:, 3], rtol=1e-12)
    np.testing.assert_allclose(P.centroid, p + ref[:, 1:3] / ref[:, :1], rtol=0, atol=1e-12)
    assert np.all(P.integration_error == 0.0)
    m, *_ = cell_integrals(P.vertices, P.offsets, p, ras, domain=BOX)
    np.testing.assert_allclose(m, P.mass, rtol=1e-13)


def test_raster__clamped_outside_its_bounds_integrated_exactly():
    """Outside its bounds a raster is clamped to its edge values (polynomial in the bands
    beyond the grid): against a fine collapsed Gauss rule of the same function."""
    ras = Raster(np.random.default_rng(1).uniform(0.0, 1.0, (5, 7)), (-0.5, -0.5, 0.5, 0.6))
    p = BOX.sample_uniform(np.random.default_rng(2), 6)
    P = partition(p, BOX, ras)
    ref = _reference(P, DensityFunction(ras.__call__), 0.0, 96)  # error ~1e-6 (kinks)
    np.testing.assert_allclose(P.mass, ref[:, 0], rtol=3e-6)


@pytest.mark.parametrize("cov", [1e-6, 1e-8])
def test_tolerance__gaussian_far_narrower_than_the_cells_is_not_missed(cov):
    """A peak narrower than the spacing of the nodes is invisible to a sampled estimate
    (this gave mass 0 with an estimate of 0 at cov = 1e-6); the compiled form splits the
    leaves near each Gaussian term to its width first."""
    rng = np.random.default_rng(11)
    for _ in range(3):
        mean = rng.uniform(-0.8, 0.8, 2)
        p = BOX.sample_uniform(rng, 16)
        P = partition(p, BOX, Gaussian(mean, cov))
        assert P.mass.sum() == pytest.approx(2 * np.pi * cov, rel=1e-6)
        assert np.all(P.integration_error <= 1e-6)
        bp = batched_partition(np.stack([p, p]), BOX, Gaussian(mean, cov))
        assert bp.total_mass[1] == pytest.approx(2 * np.pi * cov, rel=1e-6)
        cubic = partition(p, BOX, Gaussian(mean, cov), performance=("power", 3.0))
        assert cubic.mass.sum() == pytest.approx(2 * np.pi * cov, rel=1e-6)
