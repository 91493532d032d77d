"""Quadrature accuracy against a very fine subdivision (s = 40) on the paper's scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.densities import EllipseRing, Gaussian
from coverage_env.geometry import partition

FIG1 = ConvexPolygon.paper_fig1()
BOX = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)


def _errors(p, dom, dens, s=None, fine=40):
    ref = partition(p, dom, dens, subdivisions=fine, compute_mec=False)
    P = partition(p, dom, dens, subdivisions=s, compute_mec=False)
    size = np.array([np.ptp(c, axis=0).max() for c in ref.cells])
    big = ref.mass > 1e-6 * ref.mass.sum()  # cells holding a non-negligible share
    em = np.max(np.abs(P.mass - ref.mass)[big] / ref.mass[big])
    ec = np.max(np.linalg.norm(P.centroid - ref.centroid, axis=1)[big] / size[big])
    eh = np.max(np.abs(P.cost_per_agent - ref.cost_per_agent)[big] / ref.cost_per_agent[big])
    return em, ec, eh


@pytest.mark.parametrize("n", [4, 16, 64])
def test_quadrature__gaussian_default_subdivision_accuracy(n):
    """The Gaussian of Figure 1 at s = density.subdivisions (= 1): per-cell relative error
    of mass and centroid ~1e-6, of the cost ~1e-5; the total cost to ~1e-6."""
    rng = np.random.default_rng(n)
    dens = Gaussian(mean=(0.35, 0.25), cov=0.1)
    for _ in range(3):
        p = FIG1.sample_uniform(rng, n)
        em, ec, eh = _errors(p, FIG1, dens)
        assert em < 5e-6 and ec < 5e-6 and eh < 3e-5, (em, ec, eh)
        fine = partition(p, FIG1, dens, subdivisions=40, compute_mec=False).cost
        assert partition(p, FIG1, dens).cost == pytest.approx(fine, rel=3e-6)


@pytest.mark.parametrize("n", [4, 16, 64])
def test_quadrature__ellipse_ring_documented_subdivision_reaches_1e3(n):
    """The paper's ring (k = 500) at its documented subdivisions (5): 1e-3 relative."""
    rng = np.random.default_rng(10 + n)
    dens = EllipseRing()
    assert dens.subdivisions == 5
    for _ in range(2):
        em, ec, eh = _errors(BOX.sample_uniform(rng, n), BOX, dens)
        assert max(em, ec, eh) < 1e-3, (em, ec, eh)


def test_quadrature__error_decreases_with_subdivision():
    rng = np.random.default_rng(2)
    p = BOX.sample_uniform(rng, 16)
    errs = [max(_errors(p, BOX, EllipseRing(), s=s)) for s in (1, 2, 4, 8)]
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
