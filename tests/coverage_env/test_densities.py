import pickle

import numpy as np
import pytest

from coverage_env import densities as D

Q_PTS = np.random.default_rng(0).uniform(-1, 1, (64, 2))


def test_uniform__constant_and_flags():
    phi = D.Uniform(2.0)
    np.testing.assert_array_equal(phi(Q_PTS), 2.0)
    assert phi.is_uniform and phi.is_static
    np.testing.assert_array_equal(phi.time_derivative(Q_PTS, 1.0), 0.0)
    with pytest.raises(ValueError, match="-1"):
        D.Uniform(-1.0)


def test_gaussian__matches_formula_with_full_covariance():
    cov = np.array([[0.2, 0.05], [0.05, 0.1]])
    phi = D.Gaussian((0.1, -0.2), cov, amplitude=3.0)
    d = Q_PTS - [0.1, -0.2]
    expected = 3.0 * np.exp(-0.5 * np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d))
    np.testing.assert_allclose(phi(Q_PTS), expected, rtol=1e-14)
    with pytest.raises(ValueError, match="positive definite"):
        D.Gaussian((0, 0), [[1, 2], [2, 1]])


def test_gaussian_mixture__is_sum_of_components():
    mix = D.GaussianMixture([[0, 0], [0.5, 0.5]], [0.1, 0.2], weights=[1.0, 2.0])
    expected = D.Gaussian((0, 0), 0.1)(Q_PTS) + D.Gaussian((0.5, 0.5), 0.2, 2.0)(Q_PTS)
    np.testing.assert_allclose(mix(Q_PTS), expected)


def test_paper_formation_densities__peak_on_their_shapes():
    ring = D.EllipseRing()  # k=500, a=1.4, b=0.6, r^2=0.3
    x = np.sqrt(0.3 / 1.4)
    np.testing.assert_allclose(ring(np.array([[x, 0.0], [0.0, np.sqrt(0.3 / 0.6)]])), 1.0)
    assert ring(np.array([[0.0, 0.0]]))[0] < 1e-15
    disk = D.EllipseDisk()
    inside, outside = disk(np.array([[0.0, 0.0]]))[0], disk(np.array([[0.9, 0.9]]))[0]
    # SR_k(x) -> -1/(pi k) for k x << 0, so phi_3 -> exp(1/pi) (flat) inside; it underflows outside
    assert inside == pytest.approx(np.exp(1 / np.pi), rel=1e-4) and outside < 1e-50
    near_edge = disk(np.array([[np.sqrt(0.25 / 1.4), 0.0]]))[0]
    assert near_edge == pytest.approx(inside, rel=1e-3)
    line = D.Line(a=1.0, b=-1.0, c=0.0, k=50.0)
    np.testing.assert_allclose(line(np.array([[0.3, 0.3]])), 1.0)


def test_smooth_ramp__limits():
    assert D.smooth_ramp(10.0, 500.0) == pytest.approx(10.0, rel=1e-4)
    assert abs(D.smooth_ramp(-10.0, 500.0)) < 1e-3
    assert D.smooth_ramp(0.0, 500.0) == 0.0


@pytest.mark.parametrize(
    "target",
    [
        D.MovingTarget.circle((0.1, 0.0), 0.5, 0.7, k=4.0),
        D.MovingTarget.linear((0, 0), (0.3, -0.1)),
    ],
)
def test_moving_target__derivative_matches_finite_difference(target):
    t, h = 0.8, 1e-5
    fd = (target(Q_PTS, t + h) - target(Q_PTS, t - h)) / (2 * h)
    np.testing.assert_allclose(target.time_derivative(Q_PTS, t), fd, atol=1e-8)
    assert not target.is_static
    pickle.loads(pickle.dumps(target))


def test_raster__bilinear_reproduces_linear_function():
    xs, ys = np.linspace(-1, 1, 11), np.linspace(-1, 1, 21)
    X, Y = np.meshgrid(xs, ys)
    r = D.Raster(2.0 + X + 0.5 * Y, (-1, -1, 1, 1))
    np.testing.assert_allclose(r(Q_PTS), 2.0 + Q_PTS[:, 0] + 0.5 * Q_PTS[:, 1], atol=1e-12)
    with pytest.raises(ValueError, match="non-negative"):
        D.Raster(-np.ones((3, 3)), (0, 0, 1, 1))


def test_density_function__validates_output():
    ok = D.DensityFunction(lambda q: 1.0 + q[:, 0] ** 2)
    np.testing.assert_allclose(ok(Q_PTS), 1.0 + Q_PTS[:, 0] ** 2)
    with pytest.raises(ValueError, match="invalid value -1.0 at q"):
        D.DensityFunction(lambda q: -np.ones(len(q)))(Q_PTS)
    with pytest.raises(ValueError, match="invalid value nan"):
        D.DensityFunction(lambda q: np.full(len(q), np.nan))(Q_PTS)
    with pytest.raises(ValueError, match="invalid value inf"):
        D.DensityFunction(lambda q: np.full(len(q), np.inf))(Q_PTS)
    with pytest.raises(ValueError, match="shape"):
        D.DensityFunction(lambda q: np.ones(3))(Q_PTS)


def test_density_function__finite_difference_derivative():
    f = D.DensityFunction(lambda q, t: np.exp(-((q[:, 0] - t) ** 2)), static=False)
    exact = 2 * (Q_PTS[:, 0] - 0.3) * np.exp(-((Q_PTS[:, 0] - 0.3) ** 2))
    np.testing.assert_allclose(f.time_derivative(Q_PTS, 0.3), exact, atol=1e-8)


def test_as_density__wraps_callables():
    assert isinstance(D.as_density(None), D.Uniform)
    assert isinstance(D.as_density(lambda q: np.ones(len(q))), D.DensityFunction)
    with pytest.raises(ValueError, match="not a density"):
        D.as_density(3)


@pytest.mark.parametrize(
    "bounds",
    [
        (-np.inf, -np.inf, np.inf, np.inf),
        (0.0, 0.0, np.nan, 1.0),
        (-1e308, 0.0, 1e308, 1.0),  # finite, but the width overflows
        (0.0, 0.0, 1.0),
    ],
)
def test_raster__non_finite_bounds_raise_at_construction(bounds):
    with pytest.raises(ValueError, match="bounds"):
        D.Raster(np.ones((3, 3)), bounds)


def test_density_function__subdivisions_are_bounded():
    assert D.DensityFunction(lambda q: q[:, 0] * 0 + 1, subdivisions=16).subdivisions == 16
    for bad in (0, 17, 10**6, 2.5, True):
        with pytest.raises(ValueError, match="subdivisions"):
            D.DensityFunction(lambda q: q[:, 0] * 0 + 1, subdivisions=bad)
