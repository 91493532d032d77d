"""Power (weighted) partitions: ``partition(..., weights=w)``.

The cells W_i = {q in Q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j} are checked against
the shapely reference (half-plane intersections), against a Monte Carlo argmin of the power
distance, and against closed forms; the cost against a direct quadrature of the power
distance; the gradient 2 M_i (p_i - C_i) against finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian, MovingTarget
from coverage_env.geometry import partition

DOMAINS = {
    "square": ConvexPolygon.unit_square(),
    "box": ConvexPolygon.box(-1.0, 2.0, 2.0, 3.5),
    "hexagon": ConvexPolygon.regular(6, 1.0, (0.3, -0.2), 0.2),
    "heptagon": ConvexPolygon.paper_fig1(),
}


def _config(domain: ConvexPolygon, n: int, seed: int, scale: float = 1.0):
    """n points in the domain and weights of the order of the squared cell size."""
    rng = np.random.default_rng(seed)
    p = domain.sample_uniform(rng, n)
    w = scale * rng.normal(0.0, domain.area / n, n)
    return p, w


def _rel(a, b, scale):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale


def _power_argmin(q, p, w):
    """Owner and the gap between the two smallest power distances at points q (m, 2)."""
    pd = ((q[:, None, :] - p[None, :, :]) ** 2).sum(axis=2) - w[None, :]
    order = np.argsort(pd, axis=1)
    rows = np.arange(q.shape[0])
    gap = pd[rows, order[:, 1]] - pd[rows, order[:, 0]] if p.shape[0] > 1 else np.inf
    return order[:, 0], gap


def _in_cell(q, cell, tol):
    """Points q (m, 2) inside the CCW convex polygon ``cell`` (within tol)."""
    if cell.shape[0] < 3:
        return np.zeros(q.shape[0], dtype=bool)
    a = cell
    b = np.roll(cell, -1, axis=0)
    e = b - a
    cr = e[None, :, 0] * (q[:, None, 1] - a[None, :, 1]) - e[None, :, 1] * (
        q[:, None, 0] - a[None, :, 0]
    )
    return np.all(cr >= -tol * np.linalg.norm(e, axis=1)[None, :], axis=1)


# ------------------------------------------------------------------ fast vs reference
def test_fast_matches_reference_uniform():
    """Uniform density (closed-form moments in both): mass, centroid, cost, cells and
    neighbours agree to 1e-10 relative over many configurations, empty cells included."""
    worst = {"mass": 0.0, "centroid": 0.0, "cost": 0.0}
    empties = 0
    outside = 0
    for name, dom in DOMAINS.items():
        for n in (2, 3, 5, 8, 16, 33, 64):
            for seed in range(3):
                scale = (0.5, 1.0, 3.0)[seed]
                p, w = _config(dom, n, 100 * n + seed, scale)
                F = partition(p, dom, weights=w)
                R = partition(p, dom, weights=w, method="reference")
                msg = f"{name} n={n} seed={seed}"
                m_tot = dom.area
                worst["mass"] = max(worst["mass"], _rel(F.mass, R.mass, m_tot))
                worst["centroid"] = max(
                    worst["centroid"], _rel(F.centroid, R.centroid, dom.diameter)
                )
                h_scale = float(np.sum(F.polar_moment) + np.sum(np.abs(w) * F.mass)) + 1e-300
                h_scale = max(h_scale, abs(F.cost))
                worst["cost"] = max(worst["cost"], abs(F.cost - R.cost) / h_scale)
                np.testing.assert_allclose(
                    F.cost_per_agent, R.cost_per_agent, rtol=0, atol=1e-10 * h_scale, err_msg=msg
                )
                np.testing.assert_array_equal(np.diff(F.offsets), np.diff(R.offsets), msg)
                np.testing.assert_allclose(F.vertices, R.vertices, atol=1e-10 * dom.diameter)
                assert [list(a) for a in F.neighbors] == [list(b) for b in R.neighbors], msg
                assert F.covering_radius == pytest.approx(R.covering_radius, rel=1e-10)
                np.testing.assert_allclose(F.mec_radius, R.mec_radius, atol=1e-9 * dom.diameter)
                np.testing.assert_allclose(F.gradient, R.gradient, atol=1e-10 * h_scale)
                assert F.cost_lower_bound == pytest.approx(R.cost_lower_bound, abs=1e-10 * h_scale)
                empties += int(np.sum(F.mass == 0.0))
                inside = [
                    _in_cell(p[i : i + 1], c, 1e-12)[0] for i, c in enumerate(F.cells) if c.size
                ]
                outside += inside.count(False)
    assert worst["mass"] < 1e-10 and worst["centroid"] < 1e-10 and worst["cost"] < 1e-10, worst
    assert empties > 20 and outside > 20  # the configurations do exercise both


@pytest.mark.parametrize(
    "density",
    [Gaussian((0.6, 0.4), 0.05), MovingTarget.circle((0.5, 0.5), 0.2)],
    ids=["gaussian", "moving"],
)
def test_fast_matches_reference_fixed_rule(density):
    """A non-uniform density at the fixed rule (tol=inf): the same fan quadrature rooted at
    each cell's point nearest its generator; mass, centroid, cost and rates to 1e-10."""
    dom = DOMAINS["square"]
    for n in (3, 9, 40):
        for seed in range(2):
            p, w = _config(dom, n, 7 * n + seed, 2.0)
            F = partition(p, dom, density, 0.3, weights=w, tol=float("inf"))
            R = partition(p, dom, density, 0.3, weights=w, method="reference")
            m_tot = float(np.sum(R.mass))
            assert _rel(F.mass, R.mass, m_tot) < 1e-10
            assert _rel(F.centroid, R.centroid, dom.diameter) < 1e-10
            h_scale = float(np.sum(R.polar_moment) + np.sum(np.abs(w) * R.mass))
            assert abs(F.cost - R.cost) < 1e-10 * h_scale
            assert _rel(F.mass_rate, R.mass_rate, m_tot + float(np.abs(R.mass_rate).sum())) < 1e-10
            np.testing.assert_allclose(F.centroid_rate, R.centroid_rate, atol=1e-9)


def test_error_controlled_quadrature_meets_tol():
    """With error control, a Gaussian density: the integrals agree with a much tighter
    computation to the requested tolerance."""
    dom = DOMAINS["heptagon"]
    dens = Gaussian(tuple(dom.vertices.mean(axis=0)), 0.3 * dom.area)
    p, w = _config(dom, 12, 5, 2.0)
    A = partition(p, dom, dens, weights=w, tol=1e-6)
    B = partition(p, dom, dens, weights=w, tol=1e-11)
    m_tot = float(np.sum(B.mass))
    assert _rel(A.mass, B.mass, m_tot) < 1e-6
    assert _rel(A.centroid, B.centroid, dom.diameter) < 1e-6
    assert float(np.max(A.integration_error)) <= 1e-6


# ------------------------------------------------------------------ the cells
@pytest.mark.parametrize("name", ["square", "hexagon"])
@pytest.mark.parametrize("n", [4, 20, 50])
def test_cells_are_power_argmin(name, n):
    """Monte Carlo: a sample point lies in cell i exactly when i minimises the power
    distance there (20k points; ties within 1e-9 skipped)."""
    dom = DOMAINS[name]
    p, w = _config(dom, n, 31 * n, 2.0)
    P = partition(p, dom, weights=w, compute_mec=False)
    q = dom.sample_uniform(np.random.default_rng(n), 20_000)
    owner, gap = _power_argmin(q, p, w)
    clear = gap > 1e-9 * dom.area
    hit = np.zeros(q.shape[0], dtype=int)
    for i, c in enumerate(P.cells):
        inside = _in_cell(q, c, 1e-12)
        hit += inside
        assert np.all(owner[inside & clear] == i), f"a point of cell {i} is owned elsewhere"
        assert np.all(inside[(owner == i) & clear]), f"a point owned by {i} is outside its cell"
    assert np.all(hit[clear] == 1)  # the cells tile the domain
    # the area fractions match the Monte Carlo shares (a statistical check, 6 sigma)
    share = np.bincount(owner, minlength=n) / q.shape[0]
    frac = P.mass / dom.area
    sigma = np.sqrt(frac * (1 - frac) / q.shape[0])
    assert np.all(np.abs(frac - share) <= 6 * sigma + 1e-9)


def test_cells_tile_the_domain():
    """Total mass = the domain's mass, total area = the domain's area, for uniform and
    Gaussian densities."""
    dens = Gaussian((0.2, 0.3), 0.2)
    for dom in DOMAINS.values():
        for n in (5, 40):
            p, w = _config(dom, n, n, 3.0)
            P = partition(p, dom, weights=w)
            assert float(np.sum(P.mass)) == pytest.approx(dom.area, rel=1e-13)
            areas = [
                0.5 * float(np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1]))
                for c in P.cells
                if c.shape[0] >= 3
            ]
            assert sum(areas) == pytest.approx(dom.area, rel=1e-13)
            G = partition(p, dom, dens, weights=w, tol=1e-9)
            G0 = partition(p, dom, dens, tol=1e-9)
            assert float(np.sum(G.mass)) == pytest.approx(float(np.sum(G0.mass)), rel=1e-8)


def test_two_agents_closed_form():
    """Two agents on the unit square, w = (0, 0.02): the power bisector is x = 0.35, so
    agent 0 at x = 0.4 lies outside its own cell [0, 0.35] x [0, 1]; masses, centroids and
    costs (integrals of the power distance) in closed form."""
    dom = DOMAINS["square"]
    p = np.array([[0.4, 0.5], [0.5, 0.5]])
    w = np.array([0.0, 0.02])
    for method in ("fast", "reference"):
        P = partition(p, dom, weights=w, method=method)
        np.testing.assert_allclose(P.mass, [0.35, 0.65], rtol=1e-14)
        np.testing.assert_allclose(P.centroid, [[0.175, 0.5], [0.675, 0.5]], rtol=1e-14)
        h0 = (0.4**3 - 0.05**3) / 3 + 0.35 / 12
        h1 = (0.5**3 + 0.15**3) / 3 + 0.65 / 12 - 0.02 * 0.65
        np.testing.assert_allclose(P.cost_per_agent, [h0, h1], rtol=1e-13)
        assert P.cost == pytest.approx(h0 + h1, rel=1e-13)
        assert [list(x) for x in P.neighbors] == [[1], [0]]
        np.testing.assert_allclose(P.gradient, 2 * P.mass[:, None] * (p - P.centroid))
        # the farthest point from its own agent: a corner of cell 1 at distance hypot(.5, .5)
        assert P.covering_radius == pytest.approx(np.hypot(0.5, 0.5), rel=1e-14)


def test_empty_cells():
    """An agent with a low enough weight has no cell: zero mass, centroid and MEC at the
    generator (radius 0), zero gradient, nobody's neighbour; the others tile the domain."""
    dom = DOMAINS["square"]
    p = np.array([[0.2, 0.5], [0.5, 0.5], [0.8, 0.5], [0.5, 0.9]])
    w = np.array([0.0, -1.0, 0.0, 0.05])  # max ||q - p_0||^2 over Q is 0.89 < 1
    for method in ("fast", "reference"):
        P = partition(p, dom, weights=w, method=method)
        assert P.offsets[2] - P.offsets[1] == 0
        assert P.mass[1] == 0.0 and P.cost_per_agent[1] == 0.0
        np.testing.assert_array_equal(P.centroid[1], p[1])
        np.testing.assert_array_equal(P.mec_center[1], p[1])
        assert P.mec_radius[1] == 0.0
        np.testing.assert_array_equal(P.gradient[1], [0.0, 0.0])
        assert P.neighbors[1].size == 0
        assert all(1 not in nb for nb in P.neighbors)
        assert float(np.sum(P.mass)) == pytest.approx(1.0, rel=1e-14)
        assert np.all(np.isfinite(P.centroid)) and np.isfinite(P.cost)
    # one dominant weight: a single cell is the whole domain
    w2 = np.array([0.0, 5.0, 0.0, 0.0])
    for method in ("fast", "reference"):
        P = partition(p, dom, weights=w2, method=method)
        np.testing.assert_allclose(P.mass, [0.0, 1.0, 0.0, 0.0], atol=0)
        assert P.cost_per_agent[1] == pytest.approx(1.0 / 6.0 - 5.0, rel=1e-14)
        assert all(nb.size == 0 for nb in P.neighbors)
    # large team (bucket grid): an empty cell whose generator sits among others
    p3, w3 = _config(dom, 80, 3, 1.0)
    w3[10] = -10.0
    F = partition(p3, dom, weights=w3)
    R = partition(p3, dom, weights=w3, method="reference")
    assert F.mass[10] == 0.0 and R.mass[10] == 0.0
    assert _rel(F.mass, R.mass, 1.0) < 1e-10


def test_coincident_generators_largest_weight_owns():
    dom = DOMAINS["square"]
    p = np.array([[0.3, 0.3], [0.7, 0.6], [0.3, 0.3], [0.3, 0.3]])
    for w, owner in (([0.0, 0.0, 0.01, 0.0], 2), ([0.01, 0.0, 0.01, -0.01], 0)):
        w = np.array(w)
        F = partition(p, dom, weights=w)
        R = partition(p, dom, weights=w, method="reference")
        for P in (F, R):
            full = [i for i in (0, 2, 3) if P.mass[i] > 0]
            assert full == [owner]
            assert all(j not in nb for nb in P.neighbors for j in (0, 2, 3) if j != owner)
        assert _rel(F.mass, R.mass, 1.0) < 1e-12


# ------------------------------------------------------------------ invariances
def test_constant_shift_of_weights():
    """Adding c to every weight keeps the cells and integrals; the cost drops by c M."""
    dens = Gaussian((0.5, 0.4), 0.1)
    dom = DOMAINS["hexagon"]
    for n in (6, 45):
        p, w = _config(dom, n, n + 1, 2.0)
        for density in (None, dens):
            A = partition(p, dom, density, weights=w)
            for c in (0.37, -2.5):
                B = partition(p, dom, density, weights=w + c)
                np.testing.assert_array_equal(np.diff(A.offsets), np.diff(B.offsets))
                np.testing.assert_allclose(A.vertices, B.vertices, atol=1e-12 * dom.diameter)
                assert [list(x) for x in A.neighbors] == [list(x) for x in B.neighbors]
                m_tot = float(np.sum(A.mass))
                assert _rel(A.mass, B.mass, m_tot) < 1e-9
                assert _rel(A.centroid, B.centroid, dom.diameter) < 1e-9
                np.testing.assert_allclose(
                    B.cost_per_agent, A.cost_per_agent - c * A.mass, atol=1e-9 * m_tot
                )
                assert B.cost == pytest.approx(A.cost - c * m_tot, abs=1e-9 * m_tot)


FIELDS = (
    "points", "vertices", "offsets", "mass", "centroid", "cost_per_agent", "polar_moment",
    "gradient", "mass_rate", "centroid_rate", "mec_center", "mec_radius", "neighbor_index",
    "neighbor_offsets", "integration_error",
)  # fmt: skip


@pytest.mark.parametrize("n", [7, 60])
def test_equal_weights_are_voronoi_bit_for_bit(n):
    """weights = 0 is the Voronoi partition bit for bit; equal weights c give its cells and
    integrals bit for bit and every H_i lowered by c M_i."""
    dom = DOMAINS["heptagon"]
    p, _ = _config(dom, n, n, 1.0)
    dens = MovingTarget.circle(tuple(dom.vertices.mean(axis=0)), 0.3)
    for density in (None, dens):
        V = partition(p, dom, density, 0.2)
        for w in (np.zeros(n), [np.float32(0.0)] * n, np.zeros(n, dtype=np.int64)):
            W = partition(p, dom, density, 0.2, weights=w)
            for f in FIELDS:
                np.testing.assert_array_equal(getattr(W, f), getattr(V, f), f)
            assert (W.cost, W.cost_lower_bound, W.covering_radius) == (
                V.cost,
                V.cost_lower_bound,
                V.covering_radius,
            )
        C = partition(p, dom, density, 0.2, weights=np.full(n, 0.25))
        for f in FIELDS:
            if f != "cost_per_agent":
                np.testing.assert_array_equal(getattr(C, f), getattr(V, f), f)
        np.testing.assert_array_equal(C.cost_per_agent, V.cost_per_agent - 0.25 * V.mass)
        assert C.cost == pytest.approx(V.cost - 0.25 * float(np.sum(V.mass)), rel=1e-12)
        R = partition(p, dom, density, 0.2, weights=np.full(n, 0.25), method="reference")
        np.testing.assert_array_equal(
            R.cost_per_agent,
            partition(p, dom, density, 0.2, method="reference").cost_per_agent - 0.25 * R.mass,
        )


# ------------------------------------------------------------------ the cost and its gradient
def test_cost_is_the_integral_of_the_power_distance():
    """H = sum_i int_{W_i} (||q - p_i||^2 - w_i) phi = int_Q min_i (||q - p_i||^2 - w_i) phi:
    the cost against a midpoint rule of the minimum power distance on a fine grid."""
    dom = DOMAINS["box"]
    xmin, ymin, xmax, ymax = dom.bounds
    k = 1200
    xs = xmin + (np.arange(k) + 0.5) * (xmax - xmin) / k
    ys = ymin + (np.arange(k // 2) + 0.5) * (ymax - ymin) / (k // 2)
    q = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    da = (xmax - xmin) * (ymax - ymin) / q.shape[0]
    dens = Gaussian((0.0, 2.8), 0.4)
    for density in (None, dens):
        phi = np.ones(q.shape[0]) if density is None else dens(q, 0.0)
        for n in (3, 12):
            p, w = _config(dom, n, 50 + n, 2.0)
            P = partition(p, dom, density, weights=w, tol=1e-10)
            pd = ((q[:, None, :] - p[None]) ** 2).sum(axis=2) - w[None, :]
            owner = np.argmin(pd, axis=1)
            best = pd[np.arange(q.shape[0]), owner]
            direct = float(np.sum(best * phi)) * da
            scale = float(np.sum(np.abs(best) * phi)) * da
            assert P.cost == pytest.approx(direct, abs=2e-5 * scale)
            per = np.bincount(owner, weights=best * phi, minlength=n) * da
            np.testing.assert_allclose(P.cost_per_agent, per, atol=2e-4 * scale)


@pytest.mark.parametrize("density", [None, Gaussian((0.45, 0.55), 0.08)], ids=["uniform", "gauss"])
def test_gradient_matches_finite_differences(density):
    """dH/dp_i = 2 M_i (p_i - C_i) for the power cost (the boundary terms cancel: the power
    distance is continuous across cell boundaries), against central differences of H."""
    dom = DOMAINS["square"]
    p, w = _config(dom, 10, 4, 1.5)
    p = 0.1 + 0.8 * p
    tol = None if density is None else 1e-12
    P = partition(p, dom, density, weights=w, tol=tol)
    h = 1e-5 if density is None else 1e-4
    fd = np.zeros_like(p)
    for i in range(p.shape[0]):
        for a in range(2):
            dp = np.zeros_like(p)
            dp[i, a] = h
            hp = partition(p + dp, dom, density, weights=w, tol=tol, compute_mec=False).cost
            hm = partition(p - dp, dom, density, weights=w, tol=tol, compute_mec=False).cost
            fd[i, a] = (hp - hm) / (2 * h)
    scale = float(np.max(np.abs(P.gradient)))
    np.testing.assert_allclose(P.gradient, fd, atol=1e-6 * scale)
    np.testing.assert_allclose(P.gradient, 2 * P.mass[:, None] * (p - P.centroid))
    # the cost is a sum of integrals of the power distance over the cells, so the centroids
    # are its minimisers with the cells held fixed
    assert P.cost_lower_bound == pytest.approx(
        float(np.sum(P.polar_moment - w * P.mass)), rel=1e-12
    )
    assert P.cost_lower_bound <= P.cost


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("method", ["fast", "reference"])
@pytest.mark.parametrize(
    "weights, match",
    [
        ([0.0, 1.0], r"shape \(3,\)"),
        (np.zeros((3, 1)), r"shape \(3,\)"),
        ([0.0, np.nan, 1.0], r"weights\[1\] = nan"),
        ([0.0, 1.0, np.inf], r"weights\[2\] = inf"),
        (["a", "b", "c"], "real numbers"),
        ([0.0, None, 1.0], "real numbers"),
        ([True, False, True], "real numbers"),
        ([1 + 1j, 0, 0], "real numbers"),
        ([[0.0], [1.0, 2.0], 3.0], "finite numbers"),
        (0.5, r"shape \(3,\)"),
    ],
)
def test_bad_weights_raise(method, weights, match):
    dom = DOMAINS["square"]
    p = np.array([[0.2, 0.2], [0.5, 0.7], [0.8, 0.3]])
    with pytest.raises(ValueError, match=match):
        partition(p, dom, weights=weights, method=method)


@pytest.mark.parametrize("method", ["fast", "reference"])
def test_weights_need_d2(method):
    dom = DOMAINS["square"]
    p = np.array([[0.2, 0.2], [0.5, 0.7]])
    with pytest.raises(ValueError, match=r"d\^2 only, got performance d\^3"):
        partition(p, dom, weights=[0.0, 0.1], performance=("power", 3.0), method=method)
    # a bad point is still reported by index
    with pytest.raises(ValueError, match=r"points\[1\]"):
        partition([[0.2, 0.2], [2.0, 0.5]], dom, weights=[0.0, 0.1], method=method)
