"""Property tests (hypothesis) over random convex polygons, densities and point sets."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coverage_env import ConvexPolygon
from coverage_env.densities import EllipseRing, Gaussian, GaussianMixture, MovingTarget, Uniform
from coverage_env.geometry import partition
from coverage_env.geometry.reference import EDGE_TOL, SMALL_TEAM

SETTINGS = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


@st.composite
def polygons(draw):
    """Random convex polygons: the convex hull of 3..12 random points, scale 0.1..10."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    k = draw(st.integers(3, 12))
    scale = draw(st.sampled_from([0.1, 1.0, 10.0]))
    while True:
        pts = rng.standard_normal((k, 2)) * scale * np.array([1.0, rng.uniform(0.2, 1.0)])
        hull = shapely.MultiPoint(pts).convex_hull
        if hull.geom_type == "Polygon" and hull.area > 1e-3 * scale**2:
            try:
                return ConvexPolygon(np.asarray(hull.exterior.coords)[:-1])
            except ValueError:  # nearly collinear hull vertices
                continue


def _density(kind: str, dom: ConvexPolygon):
    c = dom.centroid
    d = dom.diameter
    if kind == "uniform":
        return Uniform(1.5)
    if kind == "gaussian":
        return Gaussian(c + 0.1 * d, (0.3 * d) ** 2)
    if kind == "mixture":
        return GaussianMixture([c, c - 0.2 * d], [(0.2 * d) ** 2, (0.1 * d) ** 2], [1.0, 2.0])
    if kind == "moving":
        return MovingTarget.circle(center=c, radius=0.2 * d, k=4.0 / d**2)
    return EllipseRing(k=50.0, xc=c[0], yc=c[1], r2=0.1 * d * d, a=1.0, b=1.0)


@st.composite
def scenarios(draw):
    dom = draw(polygons())
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.sampled_from([1, 2, 3, 5, 9, 20, 70]))
    p = dom.sample_uniform(rng, n)
    extra = draw(st.sampled_from(["none", "duplicate", "vertex", "edge", "collinear"]))
    if extra == "duplicate" and n > 1:
        p[-1] = p[0]
    elif extra == "vertex":
        p[0] = dom.vertices[0]
    elif extra == "edge":
        p[0] = 0.5 * (dom.vertices[0] + dom.vertices[1])
    elif extra == "collinear" and n > 2:
        a, b = dom.vertices[0], dom.vertices[1 + dom.n_vertices // 2]
        p[: min(n, 6)] = a + np.linspace(0.1, 0.9, min(n, 6))[:, None] * (b - a)
    kind = draw(st.sampled_from(["uniform", "gaussian", "mixture", "moving", "ring"]))
    return dom, p, _density(kind, dom)


@SETTINGS
@given(scenarios())
def test_partition__properties_hold_on_random_inputs(sc):
    dom, p, dens = sc
    P = partition(p, dom, dens, 0.3)
    n = p.shape[0]
    for name in ("mass", "centroid", "cost_per_agent", "gradient", "polar_moment",
                 "mass_rate", "centroid_rate", "mec_center", "mec_radius"):  # fmt: skip
        assert np.all(np.isfinite(getattr(P, name))), name
    # the cells tile Q
    areas = [shapely.Polygon(c).area if c.shape[0] >= 3 else 0.0 for c in P.cells]
    assert sum(areas) == pytest.approx(dom.area, rel=1e-11)
    for i, c in enumerate(P.cells):
        if c.shape[0] == 0:  # only a coincident generator of higher index
            assert np.any(np.linalg.norm(p[:i] - p[i], axis=1) <= 1e-9 * dom.diameter)
            assert P.mass[i] == 0 and np.all(P.centroid[i] == p[i])
            continue
        poly = shapely.Polygon(c)
        assert poly.buffer(1e-9 * dom.diameter).contains(shapely.Point(p[i]))
        e = np.roll(c, -1, axis=0) - c
        turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        assert np.all(turn >= -1e-12 * dom.diameter**2)  # convex, CCW
        # MEC contains the cell and is no larger than the circle about the generator
        assert np.all(
            np.linalg.norm(c - P.mec_center[i], axis=1) <= P.mec_radius[i] * (1 + 1e-9) + 1e-12
        )
        assert P.mec_radius[i] <= np.max(np.linalg.norm(c - p[i], axis=1)) * (1 + 1e-12) + 1e-15
        if P.mass[i] > 0:  # centroids of a non-negative density lie in the cell
            assert poly.buffer(1e-7 * dom.diameter).contains(shapely.Point(P.centroid[i]))
    # parallel-axis identity and the d^2 gradient
    h2 = np.sum(P.mass * np.sum((p - P.centroid) ** 2, axis=1))
    assert P.cost == pytest.approx(P.cost_lower_bound + h2, rel=1e-10, abs=1e-300)
    np.testing.assert_allclose(
        P.gradient,
        2 * P.mass[:, None] * (p - P.centroid),
        atol=1e-10 * max(1e-300, P.mass.max()) * dom.diameter,
    )
    # neighbours are symmetric
    for i in range(n):
        for j in P.neighbors[i]:
            assert i in P.neighbors[j]
    assert P.covering_radius <= dom.diameter * (1 + 1e-12)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(scenarios())
def test_partition__fast_matches_reference_on_random_inputs(sc):
    dom, p, dens = sc
    if p.shape[0] > 20:
        p = p[:20]
    A = partition(p, dom, dens, 0.3)
    B = partition(p, dom, dens, 0.3, method="reference")
    scale = max(1e-300, float(B.mass.max()))
    np.testing.assert_allclose(A.mass, B.mass, atol=1e-10 * scale)
    np.testing.assert_allclose(A.centroid, B.centroid, atol=1e-10 * dom.diameter)
    np.testing.assert_allclose(
        A.cost_per_agent, B.cost_per_agent, atol=1e-10 * scale * dom.diameter**2
    )
    np.testing.assert_allclose(A.mec_radius, B.mec_radius, atol=1e-9 * dom.diameter)
    assert A.covering_radius == pytest.approx(B.covering_radius, rel=1e-10)
    for i in range(p.shape[0]):
        np.testing.assert_array_equal(A.neighbors[i], B.neighbors[i])


@settings(max_examples=20, deadline=None, derandomize=True)
@given(scenarios(), st.sampled_from([None, SMALL_TEAM + 1, 90]))
def test_partition__reference_cells_start_where_the_fast_engine_starts(sc, n_big):
    """Both engines list every cell's vertices in the same order (CCW from the same first
    vertex): observations built from either agree, not only the integrals."""
    dom, p, dens = sc
    if n_big is not None:  # teams beyond SMALL_TEAM: the engine's bucket-ring order
        p = dom.sample_uniform(np.random.default_rng(p.shape[0]), n_big)
    A = partition(p, dom, compute_mec=False)
    B = partition(p, dom, compute_mec=False, method="reference")
    np.testing.assert_array_equal(A.offsets, B.offsets)
    np.testing.assert_allclose(A.vertices, B.vertices, rtol=0, atol=1e-10 * dom.diameter)
    for i in range(p.shape[0]):
        np.testing.assert_array_equal(A.neighbors[i], B.neighbors[i])


@pytest.mark.parametrize("shared", [1e-12, 3e-11, 6e-11, 2e-10, 1e-9, 1e-8, 1e-7, 1e-5])
@pytest.mark.parametrize("angle", [0.0, 0.3, 1.1])
def test_neighbors__one_documented_tolerance_for_both_engines(shared, angle):
    """Four nearly cocircular generators: cells 0 and 1 share an edge of ``shared``
    diameters; they are neighbours in both engines exactly when it exceeds EDGE_TOL."""
    dom = ConvexPolygon.box(-1, -1, 1, 1)
    length = shared * dom.diameter
    x = 0.45
    y = 0.5 * (length + np.sqrt(length * length + 4 * x * x))  # edge (y^2 - x^2) / y
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    p = np.array([[-x, 0.0], [x, 0.0], [0.0, y], [0.0, -y]]) @ rot.T
    expect = shared > EDGE_TOL
    for method in ("fast", "reference"):
        P = partition(p, dom, method=method, compute_mec=False)
        assert (1 in P.neighbors[0]) == expect, method
        assert (0 in P.neighbors[1]) == expect, method
        assert 2 in P.neighbors[0] and 3 in P.neighbors[0]


def test_reference_env__observations_equal_the_fast_env(make_env):

    kw = dict(scenario="paper-fig1", n_agents=6, max_cycles=4)
    fast = make_env(**kw)
    ref = make_env(**kw, geometry_method="reference")
    a, _ = fast.reset(seed=3)
    b, _ = ref.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(4):
        for name in a:
            np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-6)  # float32
        act = {name: rng.uniform(-1, 1, 2).astype(np.float32) for name in fast.agents}
        a, ra, *_ = fast.step(act)
        b, rb, *_ = ref.step(act)
        for name in ra:
            assert ra[name] == pytest.approx(rb[name], rel=1e-9)


@pytest.mark.parametrize(
    "scale, offset",
    [(1.0, (1e6, -1e6)), (1e-4, (-122.4194, 37.7749)), (1e3, (5e5, 4e6)), (1e-6, (0.0, 0.0))],
)
def test_partition__reference_matches_fast_far_from_the_origin(scale, offset):
    dom = ConvexPolygon(ConvexPolygon.paper_fig1().vertices * scale + np.asarray(offset))
    for seed, n in enumerate([5, 20, 40]):
        p = dom.sample_uniform(np.random.default_rng(seed), n)
        A = partition(p, dom, compute_mec=False)
        B = partition(p, dom, compute_mec=False, method="reference")
        np.testing.assert_array_equal(A.offsets, B.offsets)
        np.testing.assert_allclose(A.vertices, B.vertices, rtol=0, atol=1e-9 * dom.diameter)
        np.testing.assert_allclose(A.mass, B.mass, rtol=1e-7)
        for i in range(n):
            np.testing.assert_array_equal(A.neighbors[i], B.neighbors[i])
