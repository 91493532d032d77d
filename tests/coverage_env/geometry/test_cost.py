"""H(P, W) of an arbitrary partition W: closed forms, the engine's H_V, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian
from coverage_env.geometry import partition
from coverage_env.geometry.cost import cost_of_partition, triangulate_polygon

SQ = ConvexPolygon.unit_square()
LEFT = [[0, 0], [0.5, 0], [0.5, 1], [0, 1]]
RIGHT = [[0.5, 0], [1, 0], [1, 1], [0.5, 1]]


def _strip(x0, x1, px):
    """integral over [x0, x1] x [0, 1] of ||q - (px, 1/2)||^2 dq"""
    return ((x1 - px) ** 3 - (x0 - px) ** 3) / 3 + (x1 - x0) / 12


def test_cost_of_partition__closed_forms_on_the_unit_square():
    h = cost_of_partition([[0.25, 0.5], [0.75, 0.5]], [LEFT, RIGHT], SQ)
    assert h == pytest.approx(5 / 48, rel=1e-14)
    # the agents swapped: each serves the half it does not sit in
    swapped = cost_of_partition([[0.75, 0.5], [0.25, 0.5]], [LEFT, RIGHT], SQ, per_agent=True)
    np.testing.assert_allclose(swapped, [_strip(0, 0.5, 0.75), _strip(0.5, 1, 0.25)], rtol=1e-14)
    # f = d^4 for one agent at the centre: integral of (x^2 + y^2)^2 over [-1/2, 1/2]^2 = 7/180
    h4 = cost_of_partition([[0.5, 0.5]], [SQ.vertices], SQ, performance=("power", 4.0))
    assert h4 == pytest.approx(7 / 180, rel=1e-13)


def test_cost_of_partition__non_convex_cells_and_an_empty_one():
    # an L-shaped region and the square it leaves; a third agent serves nothing
    ell = [[0, 0], [1, 0], [1, 0.5], [0.5, 0.5], [0.5, 1], [0, 1]]
    box = [[0.5, 0.5], [1, 0.5], [1, 1], [0.5, 1]]
    p = np.array([[0.3, 0.3], [0.75, 0.75], [0.9, 0.1]])
    h = cost_of_partition(p, [ell, box, np.zeros((0, 2))], SQ, per_agent=True)

    def rect(x0, x1, y0, y1, c):
        ix = ((x1 - c[0]) ** 3 - (x0 - c[0]) ** 3) / 3 * (y1 - y0)
        iy = ((y1 - c[1]) ** 3 - (y0 - c[1]) ** 3) / 3 * (x1 - x0)
        return ix + iy

    ell_h = rect(0, 1, 0, 0.5, p[0]) + rect(0, 0.5, 0.5, 1, p[0])
    np.testing.assert_allclose(h, [ell_h, rect(0.5, 1, 0.5, 1, p[1]), 0.0], rtol=1e-13)


@pytest.mark.parametrize("seed", [0, 1])
def test_cost_of_partition__of_the_voronoi_partition_is_the_engines_H_V(seed):
    dom = ConvexPolygon.paper_fig1()
    dens = Gaussian((0.35, 0.25), 0.1)
    p = dom.sample_uniform(np.random.default_rng(seed), 12)
    for density, s in ((None, None), (dens, 2)):
        part = partition(p, dom, density, subdivisions=s, tol=float("inf"))  # the same rule
        h = cost_of_partition(p, part.cells, dom, density, subdivisions=s, per_agent=True)
        np.testing.assert_allclose(h, part.cost_per_agent, rtol=1e-12)
        # and the error-controlled partition within its tolerance
        tight = partition(p, dom, density).cost_per_agent
        np.testing.assert_allclose(h, tight, rtol=1e-5)


def test_triangulate_polygon__covers_the_polygon_in_either_orientation():
    comb = np.array(
        [[0, 0], [3, 0], [3, 2], [2.5, 2], [2, 0.5], [1.5, 2], [1, 2], [0.5, 0.5], [0, 2]]
    )
    area = 0.5 * abs(
        np.dot(comb[:, 0], np.roll(comb[:, 1], -1)) - np.dot(np.roll(comb[:, 0], -1), comb[:, 1])
    )
    for poly in (comb, comb[::-1]):
        tris = triangulate_polygon(poly)
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        signed = 0.5 * ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
        assert np.all(signed > 0) and signed.sum() == pytest.approx(area, rel=1e-14)


def test_cost_of_partition__rejects_what_is_not_a_partition():
    p = [[0.25, 0.5], [0.75, 0.5]]
    with pytest.raises(ValueError, match="one cell per point"):
        cost_of_partition(p, [LEFT], SQ)
    with pytest.raises(ValueError, match="overlap"):
        cost_of_partition(p, [LEFT, SQ.vertices], SQ)
    with pytest.raises(ValueError, match="cover"):
        cost_of_partition(p, [LEFT, [[0.5, 0], [0.9, 0], [0.9, 1], [0.5, 1]]], SQ)
    with pytest.raises(ValueError, match="inside the domain"):
        cost_of_partition(p, [LEFT, [[0.5, 0], [1.2, 0], [1.2, 1], [0.5, 1]]], SQ)
    with pytest.raises(ValueError, match="simple"):
        cost_of_partition(p, [LEFT, [[0.5, 0], [1, 1], [1, 0], [0.5, 1]]], SQ)
    with pytest.raises(ValueError, match=r"points\[1\]"):
        cost_of_partition([[0.25, 0.5], [np.nan, 0.5]], [LEFT, RIGHT], SQ)
    with pytest.raises(ValueError, match=r"cells\[0\]"):
        cost_of_partition(p, [[[0, 0], [1, 1]], RIGHT], SQ)
    with pytest.raises(ValueError, match="alpha"):
        cost_of_partition(p, [LEFT, RIGHT], SQ, performance=("power", 0.5))
    with pytest.raises(ValueError, match="subdivisions"):
        cost_of_partition(p, [LEFT, RIGHT], SQ, subdivisions=0)
    # without the check an overlapping "partition" is integrated as given
    assert cost_of_partition(p, [LEFT, SQ.vertices], SQ, check=False) > 5 / 48
