"""Translation and scale invariance: moving Q anywhere and scaling it by 1e-6 .. 1e6 changes
nothing relative to Q (the domain, the partition, the env's observations), to the precision
that coordinates of that magnitude carry.

Q' = s Q + t with offsets |t| up to 1e6 diameters of Q': coordinates there carry about
2e-16 * 1e6 = 2e-10 diameters of rounding, so relative quantities are compared to 1e-7.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian, Uniform
from coverage_env.geometry import partition

SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
REL = 1e-7  # of Q's size, for every moved quantity
FIG1 = ConvexPolygon.paper_fig1()
# the reported cases: a 20 m field in lon/lat, a 2 m one, UTM-sized offsets at both ends
EXTREMES = [
    (1e-4, np.array([-122.4194, 37.7749])),
    (1e-5, np.array([-122.4194, 37.7749])),
    (1.0, np.array([1e6, 1e6])),
    (1e-6, np.array([1.0, -1.0])),
    (1e6, np.array([-1e12, 2e11])),
]


@st.composite
def base_polygons(draw):
    """A random convex polygon of diameter about 2 near the origin (hull of 3..12 points)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    k = draw(st.integers(3, 12))
    while True:
        pts = rng.standard_normal((k, 2)) * np.array([1.0, rng.uniform(0.2, 1.0)])
        hull = shapely.MultiPoint(pts).convex_hull
        if hull.geom_type == "Polygon" and hull.area > 1e-2:
            try:
                return ConvexPolygon(np.asarray(hull.exterior.coords)[:-1])
            except ValueError:  # nearly collinear hull vertices
                continue


@st.composite
def moves(draw):
    """(scale s, offset t) with s in 1e-6 .. 1e6 and |t| / (s D) in {0} or 1e-2 .. 1e6."""
    s = 10.0 ** draw(st.floats(-6.0, 6.0))
    rel = draw(st.sampled_from([0.0, 1.0]) | st.floats(-2.0, 6.0).map(lambda e: 10.0**e))
    ang = draw(st.floats(0.0, 2 * np.pi))
    return s, rel * s * np.array([np.cos(ang), np.sin(ang)])


def _moved(Q0: ConvexPolygon, s: float, t: np.ndarray) -> ConvexPolygon:
    return ConvexPolygon(Q0.vertices * s + t)


def _back(x: np.ndarray, s: float, t: np.ndarray) -> np.ndarray:
    return (x - t) / s


@SETTINGS
@given(base_polygons(), moves(), st.integers(0, 2**32 - 1))
@example(FIG1, EXTREMES[0], 0)
@example(FIG1, EXTREMES[1], 1)
@example(FIG1, EXTREMES[2], 2)
@example(FIG1, EXTREMES[3], 3)
@example(FIG1, EXTREMES[4], 4)
def test_domain__moved_and_scaled_polygon_is_the_same_polygon(Q0, move, seed):
    s, t = move
    Q = _moved(Q0, s, t)
    D0 = Q0.diameter
    assert Q.n_vertices == Q0.n_vertices
    assert Q.area == pytest.approx(Q0.area * s * s, rel=REL)
    assert Q.diameter == pytest.approx(D0 * s, rel=REL)
    assert Q.polar_moment == pytest.approx(Q0.polar_moment * s**4, rel=10 * REL)
    np.testing.assert_allclose(_back(Q.centroid, s, t), Q0.centroid, rtol=0, atol=REL * D0)
    assert Q.contains(Q.centroid[None])[0]
    np.testing.assert_allclose(Q.edge_normals, Q0.edge_normals, rtol=0, atol=REL)
    # sampling draws the same points, moved
    a = Q0.sample_uniform(np.random.default_rng(seed), 200)
    b = Q.sample_uniform(np.random.default_rng(seed), 200)
    np.testing.assert_allclose(_back(b, s, t), a, rtol=0, atol=REL * D0)
    assert Q.contains(b).all()
    Q.validate_points(b)
    # containment, signed distances and projections of points around Q
    q0 = np.random.default_rng(seed).uniform(-3.0, 3.0, (200, 2))
    clear = np.abs(Q0.signed_distance(q0)) > 1e-6 * D0
    q = q0 * s + t
    np.testing.assert_array_equal(Q.contains(q)[clear], Q0.contains(q0)[clear])
    np.testing.assert_allclose(
        Q.signed_distance(q) / s, Q0.signed_distance(q0), rtol=0, atol=REL * D0
    )
    proj = Q.project(q)
    np.testing.assert_allclose(_back(proj, s, t), Q0.project(q0), rtol=0, atol=REL * D0)
    assert Q.contains(proj, tol=0.0).all()


@SETTINGS
@given(
    base_polygons(),
    moves(),
    st.integers(0, 2**32 - 1),
    st.sampled_from([1, 3, 8, 40]),
    st.sampled_from(["uniform", "gaussian"]),
)
@example(FIG1, EXTREMES[0], 0, 16, "gaussian")
@example(FIG1, EXTREMES[1], 1, 40, "uniform")
@example(FIG1, EXTREMES[2], 2, 8, "gaussian")
@example(FIG1, EXTREMES[4], 4, 40, "gaussian")
def test_partition__moved_and_scaled_partition_is_the_same_partition(Q0, move, seed, n, dens):
    s, t = move
    Q = _moved(Q0, s, t)
    D0 = Q0.diameter
    p0 = Q0.sample_uniform(np.random.default_rng(seed), n)
    p = Q.validate_points(p0 * s + t)
    if dens == "uniform":
        d0, d1 = Uniform(), Uniform()
    else:
        m0 = Q0.centroid + 0.1 * D0
        d0, d1 = Gaussian(m0, (0.3 * D0) ** 2), Gaussian(m0 * s + t, (0.3 * D0 * s) ** 2)
    A = partition(p0, Q0, d0)
    B = partition(p, Q, d1)
    np.testing.assert_array_equal(A.offsets, B.offsets)  # same cells, same vertex counts
    np.testing.assert_allclose(_back(B.vertices, s, t), A.vertices, rtol=0, atol=REL * D0)
    np.testing.assert_allclose(B.mass / B.mass.sum(), A.mass / A.mass.sum(), rtol=0, atol=REL)
    np.testing.assert_allclose(_back(B.centroid, s, t), A.centroid, rtol=0, atol=REL * D0)
    np.testing.assert_allclose(_back(B.mec_center, s, t), A.mec_center, rtol=0, atol=REL * D0)
    np.testing.assert_allclose(B.mec_radius / s, A.mec_radius, rtol=0, atol=REL * D0)
    assert B.covering_radius / s == pytest.approx(A.covering_radius, rel=REL)
    # H_V = sum of integrals of ||q - p||^2 phi: scale s^2 from the distances
    ratio = B.mass.sum() / A.mass.sum()
    assert B.cost / (ratio * s * s) == pytest.approx(A.cost, rel=10 * REL)
    for i in range(n):
        np.testing.assert_array_equal(A.neighbors[i], B.neighbors[i])


def _env_observations(Q: ConvexPolygon, s: float, p: np.ndarray, actions: list) -> list:
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(
        scenario="uniform",
        n_agents=p.shape[0],
        domain=Q,
        density=Uniform(),
        max_speed=s,  # speeds in units of Q's size: the same motion relative to Q
        initial_positions=p,
        max_cycles=len(actions),
    )
    obs, _ = env.reset(seed=0)
    out = [np.stack([obs[a] for a in env.possible_agents])]
    for act in actions:
        obs, *_ = env.step({a: act[k] for k, a in enumerate(env.possible_agents)})
        out.append(np.stack([obs[a] for a in env.possible_agents]))
    return out


@settings(max_examples=15, deadline=None, derandomize=True)
@given(base_polygons(), moves(), st.integers(0, 2**32 - 1))
@example(FIG1, EXTREMES[0], 0)
@example(FIG1, EXTREMES[1], 1)
@example(FIG1, EXTREMES[2], 2)
@example(FIG1, EXTREMES[4], 4)
def test_env__observations_relative_to_q_do_not_move_with_q(Q0, move, seed):
    s, t = move
    Q = _moved(Q0, s, t)
    rng = np.random.default_rng(seed)
    p0 = Q0.sample_uniform(rng, 5)
    actions = [rng.uniform(-1, 1, (5, 2)).astype(np.float32) for _ in range(3)]
    a = _env_observations(Q0, 1.0, p0, actions)
    b = _env_observations(Q, s, Q.validate_points(p0 * s + t), actions)
    for step, (x, y) in enumerate(zip(a, b)):
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-5, err_msg=f"step {step}")


def test_partition__accepts_every_point_the_domain_accepts_far_from_the_origin():
    # a 0.26 m field in lon/lat; points on its boundary (as the motion step leaves agents
    # pushed against it). scripts/soak.py met a 2.6 m field's agent the engine refused.
    Q = ConvexPolygon(FIG1.vertices * 1e-6 + np.array([-122.4194, 37.7749]))
    rng = np.random.default_rng(0)
    p = Q.project(Q.centroid + rng.normal(size=(400, 2)) * Q.diameter)
    Q.validate_points(p)  # inside, to the precision of these coordinates
    for k in range(0, 400, 10):
        P = partition(p[k : k + 10], Q)
        assert P.mass.sum() == pytest.approx(Q.area, rel=1e-6)
