"""The near-optimal reference H*: closed forms, optimality conditions, caching, validation."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.optimal import clear_cache, lloyd_fixed_point, optimal_cost
from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian, Uniform
from coverage_env.geometry import partition

G_HEX = 5.0 / (36.0 * np.sqrt(3.0))  # normalised second moment of the regular hexagon


@pytest.mark.parametrize("n, expected", [(1, 1 / 6), (2, 5 / 48), (4, 1 / 24)])
def test_optimal_cost__unit_square_uniform_closed_forms(n, expected):
    r = optimal_cost(ConvexPolygon.unit_square(), None, n, n_starts=4, use_cache=False)
    assert r.cost == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert r.gradient_norm < 1e-8
    assert r.cost == pytest.approx(r.cost_lower_bound, rel=1e-9)  # centroidal: H_V = H_V,1


def test_optimal_cost__respects_fejes_toth_bound_for_n16():
    # Fejes Toth: H >= 2 G_hex A^2 / n for any n (uniform density, convex Q); near it for n=16
    r = optimal_cost(ConvexPolygon.unit_square(), Uniform(), 16, n_starts=2, use_cache=False)
    bound = 2 * G_HEX / 16
    assert bound <= r.cost <= 1.12 * bound


def test_optimal_cost__is_centroidal_inside_q_and_no_worse_than_lloyd():
    q = ConvexPolygon.paper_fig1()
    phi = Gaussian(mean=(0.35, 0.25), cov=0.1)
    r = optimal_cost(q, phi, 5, n_starts=3, seed=1, use_cache=False)
    assert q.contains(r.positions).all()
    part = partition(r.positions, q, phi)
    assert part.cost == pytest.approx(r.cost, rel=1e-12)
    # ||p - C|| <= 1e-4 diam: the quadrature (~1e-5 relative) limits how centroidal it gets
    assert r.gradient_norm < 1e-4 * float(np.sum(part.mass)) * q.diameter
    rng = np.random.default_rng(7)
    p = lloyd_fixed_point(q.sample_uniform(rng, 5), q, phi, max_iter=100)
    assert r.cost <= partition(p, q, phi).cost + 1e-12
    assert r.cost == min(r.start_costs)


def test_optimal_cost__cache_returns_the_same_result_and_clear_forgets_it():
    clear_cache()
    q = ConvexPolygon.unit_square()
    a = optimal_cost(q, Uniform(), 3, n_starts=2)
    b = optimal_cost(ConvexPolygon.unit_square(), Uniform(), 3, n_starts=2)  # equal values
    assert a is b
    clear_cache()
    c = optimal_cost(q, Uniform(), 3, n_starts=2)
    assert c is not a and c.cost == pytest.approx(a.cost, rel=1e-12)


def test_optimal_cost__is_deterministic_given_seed():
    q = ConvexPolygon.unit_square()
    a = optimal_cost(q, None, 3, n_starts=2, seed=5, use_cache=False)
    b = optimal_cost(q, None, 3, n_starts=2, seed=5, use_cache=False)
    np.testing.assert_array_equal(a.positions, b.positions)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"n": 0}, "n must"),
        ({"n": 2.5}, "n must"),
        ({"n": 2, "n_starts": 0}, "n_starts"),
        ({"n": 2, "seed": -1}, "seed"),
        ({"n": 2, "t": np.nan}, "t must"),
    ],
)
def test_optimal_cost__rejects_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        optimal_cost(ConvexPolygon.unit_square(), None, **kw)


def test_optimal_cost__rejects_a_non_polygon_domain():
    with pytest.raises(ValueError, match="ConvexPolygon"):
        optimal_cost([[0, 0], [1, 0], [0, 1]], None, 2)


def test_lloyd_fixed_point__rejects_points_outside_q():
    with pytest.raises(ValueError, match=r"points\[1\]"):
        lloyd_fixed_point(np.array([[0.5, 0.5], [2.0, 0.5]]), ConvexPolygon.unit_square())


def test_scenario_optimal_cost__matches_optimal_cost_on_the_scenario():
    from baselines import scenario_optimal_cost
    from coverage_env.scenarios import get_scenario

    sc = get_scenario("uniform")
    a = scenario_optimal_cost("uniform", 4, n_starts=2)
    b = optimal_cost(sc.make_domain(), sc.make_density(), 4, n_starts=2)
    assert a is b  # same cache entry
    assert a.cost == pytest.approx(1 / 24, rel=1e-9)
    with pytest.raises(ValueError, match="nowhere"):
        scenario_optimal_cost("nowhere")
