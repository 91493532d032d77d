"""The 16-point degree-8 triangle rule and its fan node tables."""

from __future__ import annotations

from math import factorial

import numpy as np
import pytest

from coverage_env.geometry import fan_node_table, triangle_rule


def _exact(i: int, j: int) -> float:
    """Integral of x^i y^j over the triangle (0,0), (1,0), (0,1)."""
    return factorial(i) * factorial(j) / factorial(i + j + 2)


def test_triangle_rule__is_symmetric_positive_and_inside():
    bary, w = triangle_rule()
    assert bary.shape == (16, 3) and w.shape == (16,)
    assert np.all(w > 0) and w.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.all(bary > 0) and np.allclose(bary.sum(axis=1), 1.0, atol=1e-15)
    # invariant under every permutation of the barycentric coordinates
    key = {tuple(np.round(np.r_[b, wk], 12)) for b, wk in zip(bary, w)}
    for perm in ([1, 0, 2], [2, 1, 0], [0, 2, 1], [1, 2, 0]):
        assert {tuple(np.round(np.r_[b[perm], wk], 12)) for b, wk in zip(bary, w)} == key


@pytest.mark.parametrize("s", [1, 2, 3, 5])
def test_fan_node_table__integrates_every_monomial_of_degree_8_exactly(s):
    t = fan_node_table(s)
    assert t.shape == (16 * s * s, 3)
    la, lb, w = t[:, 0], t[:, 1], t[:, 2]
    for i in range(9):
        for j in range(9 - i):
            got = 0.5 * np.sum(w * la**i * lb**j)
            assert got == pytest.approx(_exact(i, j), rel=1e-13, abs=1e-17), (i, j)


def test_triangle_rule__is_not_exact_at_degree_10():
    t = fan_node_table(1)
    errs = [
        abs(0.5 * np.sum(t[:, 2] * t[:, 0] ** i * t[:, 1] ** (10 - i)) - _exact(i, 10 - i))
        for i in range(11)
    ]
    assert max(errs) > 1e-9  # a degree-8 rule, not accidentally more


def test_triangle_rule__exact_on_an_arbitrary_triangle():
    rng = np.random.default_rng(0)
    a, b, c = rng.standard_normal((3, 2))
    bary, w = triangle_rule()
    q = bary @ np.stack([a, b, c])  # (16, 2)
    area = 0.5 * abs((b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0])
    # a degree-8 polynomial integrated by mapping to the reference triangle with s = 4
    f = lambda x: (x[:, 0] ** 3 * x[:, 1] ** 5) + 2.0 * x[:, 0] ** 8 - x[:, 1] ** 2  # noqa: E731
    t = fan_node_table(4)
    fine = a + t[:, :1] * (b - a) + t[:, 1:2] * (c - a)
    assert area * np.sum(w * f(q)) == pytest.approx(area * np.sum(t[:, 2] * f(fine)), rel=1e-12)


@pytest.mark.parametrize("s", [0, -1, 1.5, "2"])
def test_fan_node_table__rejects_bad_subdivisions(s):
    with pytest.raises(ValueError):
        fan_node_table(s)


def test_degree4_rule__integrates_every_monomial_of_degree_4_exactly():
    from coverage_env.geometry.quadrature import degree4_rule

    t = degree4_rule()
    assert t.shape == (6, 3) and np.all(t[:, 2] > 0) and np.all(t[:, :2] > 0)
    la, lb, w = t[:, 0], t[:, 1], t[:, 2]
    for i in range(5):
        for j in range(5 - i):
            got = 0.5 * np.sum(w * la**i * lb**j)
            assert got == pytest.approx(_exact(i, j), rel=1e-13, abs=1e-17), (i, j)
    assert abs(0.5 * np.sum(w * la**6) - _exact(6, 0)) > 1e-6  # degree 4, not more
