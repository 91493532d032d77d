"""NormalFeatures (CoverageControl's truncated, mass-scaled features) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env.densities import KIND_GAUSSIANS, GaussianMixture, NormalFeatures
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry import density_values, partition
from coverage_env.scenarios import GaussianFeatures, NormalFeatureDraw, get_scenario


def _pdf(q, m, cov):
    d = q - m
    p = np.linalg.inv(cov)
    e = np.einsum("ni,ij,nj->n", d, p, d)
    return np.exp(-0.5 * e) / (2 * np.pi * np.sqrt(np.linalg.det(cov))), e


def test_values_are_scaled_pdfs_cut_at_the_ellipse():
    rng = np.random.default_rng(1)
    means = [[10.0, 20.0], [40.0, 5.0]]
    sig = [[5.0, 8.0, 0.3], [6.0, 6.0, 0.0]]
    phi = NormalFeatures(means, sig, [3.0, 7.0], truncation=2.0)
    q = rng.uniform(-10, 60, (4000, 2))
    want = np.zeros(len(q))
    for m, (sx, sy, r), s in zip(means, sig, [3.0, 7.0], strict=True):
        cov = np.array([[sx * sx, r * sx * sy], [r * sx * sy, sy * sy]])
        v, e = _pdf(q, np.array(m), cov)
        want += s * v * (e <= 4.0)
    np.testing.assert_allclose(phi(q), want, rtol=1e-13, atol=0)
    # the compiled form (evaluated in the kernels) agrees with the numpy call
    np.testing.assert_allclose(density_values(phi, q), want, rtol=1e-13, atol=1e-300)
    assert phi.peaks[1] == pytest.approx(7.0 / (2 * np.pi * 36.0))


def test_untruncated_is_the_mixture_of_its_peaks():
    means = np.array([[0.0, 0.0], [3.0, 1.0]])
    phi = NormalFeatures(means, [1.0, 2.0], [5.0, 2.0], truncation=None)
    kind, rows = phi.compiled_form()
    assert kind == KIND_GAUSSIANS
    mix = GaussianMixture(means, covs=[1.0, 4.0], weights=phi.peaks)
    q = np.random.default_rng(0).normal(size=(100, 2)) * 3
    np.testing.assert_allclose(phi(q), mix(q), rtol=1e-14)
    np.testing.assert_allclose(rows, mix.compiled_form()[1], rtol=1e-14)


@pytest.mark.parametrize("c", [2.0, 3.0])
def test_cell_masses_sum_to_the_retained_mass(c):
    # one feature well inside the square: the partition's total mass is scale (1 - exp(-c^2/2))
    phi = NormalFeatures([[500.0, 480.0]], [50.0], [8.0], truncation=c)
    pts = np.random.default_rng(2).uniform(0, 1024, (16, 2))
    P = partition(pts, ConvexPolygon.box(0, 0, 1024, 1024), phi, 0.0, tol=1e-4)
    exact = 8.0 * -np.expm1(-0.5 * c * c)
    assert phi.feature_masses()[0] == pytest.approx(exact)
    assert P.mass.sum() == pytest.approx(exact, rel=2e-4)


def test_fixed_rule_of_the_lpac_scenario_is_within_its_stated_error():
    # the scenario docstring states H_V within 4.8e-4 and masses within 4.2e-4 of the total
    rng = np.random.default_rng(3)
    Q = ConvexPolygon.box(0, 0, 1024, 1024)
    phi = NormalFeatureDraw()(rng)
    pts = rng.uniform(0, 1024, (32, 2))
    ref = partition(pts, Q, phi, 0.0, tol=1e-4)
    fixed = partition(pts, Q, phi, 0.0, tol=float("inf"), subdivisions=2)
    assert abs(fixed.cost / ref.cost - 1) < 1e-3
    assert np.abs(fixed.mass - ref.mass).max() < 1e-3 * ref.mass.sum()


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"means": [[0, 0]], "sigmas": [-1.0]}, "sigmas"),
        ({"means": [[0, 0]], "sigmas": [[1.0, 1.0, 1.0]]}, "rho"),
        ({"means": [[0, 0]], "sigmas": [1.0, 2.0]}, "sigmas"),
        ({"means": [[0, 0]], "sigmas": [1.0], "scales": [0.0]}, "scales"),
        ({"means": [[0, np.nan]], "sigmas": [1.0]}, "means"),
        ({"means": [[0, 0]], "sigmas": [1.0], "truncation": -2.0}, "truncation"),
        ({"means": [[0, 0]], "sigmas": [1.0], "truncation": True}, "truncation"),
    ],
)
def test_bad_values_are_named(kwargs, word):
    with pytest.raises(ValueError, match=word):
        NormalFeatures(**kwargs)


def test_lpac_scenarios_draw_coveragecontrol_features():
    rng = np.random.default_rng(0)
    for name, n, side in [("lpac", 32, 1024), ("lpac-large", 64, 1448), ("lpac-small", 8, 512)]:
        phi = get_scenario(name).sample_density(rng)
        assert isinstance(phi, NormalFeatures) and phi.n_features == n
        assert phi.truncation == 2.0
        assert np.all((phi.scales >= 6) & (phi.scales <= 10))
        sig = np.sqrt(phi.covariances[:, 0, 0])
        assert np.all((sig >= 40) & (sig <= 60))
        assert np.all((phi.means >= 0) & (phi.means <= side))
    old = get_scenario("lpac-peaks").sample_density
    assert isinstance(old, GaussianFeatures)
    assert isinstance(old(rng), GaussianMixture)
