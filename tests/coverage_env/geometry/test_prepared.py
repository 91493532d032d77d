"""coverage_env.geometry.Prepared: the prepared entry gives the unprepared functions'
numbers bit for bit, and refuses bad settings naming them."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon, geometry
from coverage_env.densities import Gaussian, Uniform
from coverage_env.geometry.batched import batched_partition

FIELDS = ("vertices", "offsets", "mass", "centroid", "cost_per_agent", "gradient",
          "neighbor_index", "neighbor_offsets")  # fmt: skip


@pytest.mark.parametrize("density", [Uniform(), Gaussian(mean=(0.35, 0.25), cov=0.1)])
@pytest.mark.parametrize("tol", [None, 1e-8])
def test_prepared_partitions_equal_the_unprepared_ones(density, tol):
    dom = ConvexPolygon.paper_fig1()
    prep = geometry.Prepared(dom, density, tol=tol)
    rng = np.random.default_rng(0)
    pts = dom.sample_uniform(rng, 9)
    kw = {} if tol is None else {"tol": tol}
    a, b = prep.partition(pts, 0.5), geometry.partition(pts, dom, density, 0.5, **kw)
    for f in FIELDS:
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert a.cost == b.cost
    batch = np.stack([dom.sample_uniform(rng, 9) for _ in range(4)])
    t = np.arange(4) * 0.1
    pa, pb = prep.batched(batch, t), batched_partition(batch, dom, density, t, **kw)
    for f in FIELDS + ("cost", "total_mass"):
        assert np.array_equal(getattr(pa, f), getattr(pb, f)), f


def test_prepared_refuses_bad_settings_naming_them():
    dom = ConvexPolygon.paper_fig1()
    with pytest.raises(ValueError, match="tol"):
        geometry.Prepared(dom, Uniform(), tol=-1.0)
    with pytest.raises(ValueError, match="subdivisions"):
        geometry.Prepared(dom, Uniform(), subdivisions=0)
    with pytest.raises(ValueError, match="domain"):
        geometry.Prepared("square", Uniform())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="points"):
        geometry.Prepared(dom, Uniform()).partition(np.zeros(3))
    with pytest.raises(ValueError, match="d2"):
        geometry.Prepared(dom, Uniform(), performance=("power", 3.0)).batched(
            np.full((1, 2, 2), 0.5), np.zeros(1)
        )
