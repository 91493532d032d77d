"""Performance functions f(d) = d^alpha (:mod:`coverage_env.geometry.performance`): parsing,
validation, and the locational cost H = integral of f(||q - p||) phi(q) dq they give through
the engine, against closed forms and numeric integrals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian
from coverage_env.geometry import partition
from coverage_env.geometry.performance import Performance, as_performance

SQ = ConvexPolygon.unit_square()


def _centre_of_square(alpha: float) -> float:
    """integral over the unit square of ||q - c||^alpha, c its centre: eight triangles in polar
    coordinates, 8 / (alpha + 2) * integral_0^(pi/4) (1 / (2 cos t))^(alpha + 2) dt."""
    val, _ = integrate.quad(
        lambda t: (0.5 / math.cos(t)) ** (alpha + 2), 0.0, math.pi / 4, epsabs=0, epsrel=1e-13
    )
    return 8.0 / (alpha + 2) * val


def test_d2_at_the_centre_of_the_unit_square_is_one_sixth():
    P = partition([[0.5, 0.5]], SQ)
    assert P.cost == pytest.approx(1 / 6, rel=1e-13)
    assert _centre_of_square(2.0) == pytest.approx(1 / 6, rel=1e-12)  # the reference itself


def test_power_one_at_the_centre_is_the_mean_distance_to_the_centre():
    # the mean distance from the centre of the unit square: (sqrt 2 + ln(1 + sqrt 2)) / 6
    P = partition([[0.5, 0.5]], SQ, performance=("power", 1.0), tol=1e-10)
    exact = (math.sqrt(2) + math.log(1 + math.sqrt(2))) / 6
    assert P.cost == pytest.approx(exact, rel=1e-8)


@pytest.mark.parametrize("alpha", [1.5, 2.5, 3.0, 4.0, 7.0])
def test_power_alpha_at_the_centre_against_the_polar_integral(alpha):
    P = partition([[0.5, 0.5]], SQ, performance=("power", alpha), tol=1e-10)
    assert P.cost == pytest.approx(_centre_of_square(alpha), rel=1e-8)
    np.testing.assert_allclose(P.gradient, 0.0, atol=1e-10)  # the centre is stationary


@pytest.mark.parametrize("alpha", [1.0, 2.0, 3.0])
def test_cost_with_a_density_and_two_agents_against_a_double_integral(alpha):
    # two agents at (0.25, 0.5) and (0.75, 0.5): the cells are the halves x < 1/2, x > 1/2
    g = Gaussian((0.3, 0.6), 0.2)
    p = np.array([[0.25, 0.5], [0.75, 0.5]])
    P = partition(p, SQ, g, performance=("power", alpha), tol=1e-11)

    def cell(i, x0, x1):
        f = lambda y, x: math.hypot(x - p[i, 0], y - p[i, 1]) ** alpha * g([[x, y]])[0]  # noqa: E731
        return integrate.dblquad(f, x0, x1, 0.0, 1.0, epsabs=1e-12, epsrel=1e-9)[0]

    want = [cell(0, 0.0, 0.5), cell(1, 0.5, 1.0)]
    np.testing.assert_allclose(P.cost_per_agent, want, rtol=1e-7)  # both to ~1e-9


def test_the_cost_falls_as_alpha_grows_where_every_distance_is_below_one():
    # on the unit square all distances to the centre are below 1: H falls as alpha grows
    costs = [partition([[0.5, 0.5]], SQ, performance=("power", a)).cost for a in (1, 2, 3, 4)]
    assert all(b < a for a, b in zip(costs, costs[1:]))


def test_performance_evaluates_d_to_the_alpha():
    d = np.array([0.0, 0.5, 2.0, 3.0])
    np.testing.assert_allclose(Performance(2.5)(d), d**2.5, rtol=0)
    assert Performance().is_d2 and not Performance(3.0).is_d2
    assert Performance(3) == Performance(3.0) and isinstance(Performance(3).alpha, float)


def test_as_performance_parses_the_names():
    assert as_performance("d2") == Performance(2.0)
    assert as_performance(("power", 4)) == Performance(4.0)
    p = Performance(1.5)
    assert as_performance(p) is p
    assert as_performance(("power", 2.0)).is_d2


@pytest.mark.parametrize(
    "bad, match",
    [
        ("d3", r"unknown performance 'd3'"),
        (("power",), r"unknown performance \('power',\)"),
        (("exp", 2.0), r"unknown performance \('exp', 2.0\)"),
        (2.0, r"unknown performance 2.0"),
        (("power", 0.5), r"alpha must be finite and >= 1, got 0.5"),
        (("power", float("inf")), r"alpha must be finite and >= 1, got inf"),
        (("power", True), r"alpha must be a number, got True"),
        (("power", "2"), r"alpha must be a number, got '2'"),
    ],
)
def test_bad_performances_are_refused_quoting_the_value(bad, match):
    with pytest.raises(ValueError, match=match):
        as_performance(bad)
