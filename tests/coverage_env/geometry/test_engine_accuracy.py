"""Quadrature accuracy on the paper's scenarios against a much tighter tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.densities import EllipseRing, Gaussian
from coverage_env.geometry import partition

FIG1 = ConvexPolygon.paper_fig1()
BOX = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)


def _errors(p, dom, dens, **kw):
    """Worst relative errors (mass, centroid / cell radius, cost) over the cells holding
    more than 1e-6 of the mass, against the engine at tol = 1e-9 from s = 8."""
    ref = partition(p, dom, dens, subdivisions=8, tol=1e-9, compute_mec=False)
    P = partition(p, dom, dens, compute_mec=False, **kw)
    size = np.array([np.max(np.linalg.norm(c - p[i], axis=1)) for i, c in enumerate(ref.cells)])
    big = ref.mass > 1e-6 * ref.mass.sum()
    em = np.max(np.abs(P.mass - ref.mass)[big] / ref.mass[big])
    ec = np.max(np.linalg.norm(P.centroid - ref.centroid, axis=1)[big] / size[big])
    eh = np.max(np.abs(P.cost_per_agent - ref.cost_per_agent)[big] / ref.cost_per_agent[big])
    return em, ec, eh, P


@pytest.mark.parametrize("n", [4, 16, 64])
def test_quadrature__gaussian_meets_the_default_tolerance(n):
    """The Gaussian of Figure 1: every cell within 1e-6 and within its own estimate."""
    rng = np.random.default_rng(n)
    dens = Gaussian(mean=(0.35, 0.25), cov=0.1)
    for _ in range(3):
        p = FIG1.sample_uniform(rng, n)
        em, ec, eh, P = _errors(p, FIG1, dens)
        assert max(em, ec, eh) <= 1e-6, (em, ec, eh)
        assert np.all(P.integration_error <= 1e-6)


@pytest.mark.parametrize("n", [4, 16, 64])
def test_quadrature__ellipse_ring_meets_the_default_tolerance(n):
    """The paper's ring (k = 500): its declared s = 5 alone gives about 1e-3; error control
    brings every cell to 1e-6."""
    rng = np.random.default_rng(10 + n)
    dens = EllipseRing()
    for _ in range(2):
        p = BOX.sample_uniform(rng, n)
        em, ec, eh, _ = _errors(p, BOX, dens)
        assert max(em, ec, eh) <= 1e-6, (em, ec, eh)
        fixed = _errors(p, BOX, dens, tol=math.inf)[:3]
        assert max(fixed) > 1e-6  # the fixed rule alone would not have met it


def test_quadrature__fixed_rule_error_decreases_with_subdivision():
    rng = np.random.default_rng(2)
    p = BOX.sample_uniform(rng, 16)
    errs = [
        max(_errors(p, BOX, EllipseRing(), subdivisions=s, tol=math.inf)[:3]) for s in (1, 2, 4, 8)
    ]
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
