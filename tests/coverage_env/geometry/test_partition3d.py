import warnings

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.special import erf

from coverage_env import ConvexPolyhedron
from coverage_env.densities import DensityFunction, Gaussian, Uniform
from coverage_env.densities3d import Gaussian3D, GaussianMixture3D
from coverage_env.geometry import IntegrationWarning, partition
from coverage_env.geometry import partition3d as p3
from coverage_env.geometry.partition3d import Partition3D, tet_rule

CUBE = ConvexPolyhedron.unit_cube()


def _grid(k: int) -> np.ndarray:
    c = (np.arange(k) + 0.5) / k
    return np.array(np.meshgrid(c, c, c, indexing="ij")).reshape(3, -1).T


def _assert_matches(P, R, domain, tol=1e-10):
    """Fast against reference: masses / volume, centroids / diameter, H_i / H, cells."""
    vol, diam = domain.volume, domain.diameter
    assert np.max(np.abs(P.mass - R.mass)) <= tol * R.mass.sum()
    assert np.max(np.abs(P.centroid - R.centroid)) <= tol * diam
    assert np.max(np.abs(P.cost_per_agent - R.cost_per_agent)) <= tol * R.cost
    assert abs(P.cost - R.cost) <= tol * R.cost
    assert np.max(np.abs(P.polar_moment - R.polar_moment)) <= tol * R.cost
    assert np.max(np.abs(P.gradient - R.gradient)) <= tol * R.mass.sum() * diam
    assert abs(P.covering_radius - R.covering_radius) <= tol * diam
    assert P.mass.sum() == pytest.approx(R.mass.sum(), rel=tol)
    for a, b in zip(P.neighbors, R.neighbors):
        np.testing.assert_array_equal(a, b)
    for i in range(P.n):  # the same cells: the corners of each lie in the other
        a, b = P.cell(i), R.cell(i)
        assert (a.size == 0) == (b.size == 0)
        if a.size:
            for u, w in ((a, b), (b, a)):
                eq = ConvexHull(w).equations
                assert np.max(u @ eq[:, :3].T + eq[:, 3]) <= 1e-9 * diam
    del vol


# ---------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("k, cost", [(1, 1 / 4), (2, 1 / 16), (3, 1 / 36), (4, 1 / 64)])
def test_unit_cube_grid_closed_forms(k, cost):
    # H of the k^3 grid in [0, 1]^3: k^3 cells of side 1/k, each 3 (1/k)^5 / 12
    P = partition(_grid(k), CUBE)
    assert isinstance(P, Partition3D)
    assert P.cost == pytest.approx(cost, rel=1e-13)
    np.testing.assert_allclose(P.mass, 1.0 / k**3, rtol=1e-13)
    np.testing.assert_allclose(P.centroid, _grid(k), atol=1e-14)
    np.testing.assert_allclose(P.gradient, 0.0, atol=1e-15)
    assert P.cost_lower_bound == pytest.approx(cost, rel=1e-12)
    np.testing.assert_allclose(P.mec_radius, np.sqrt(3) / (2 * k), rtol=1e-12)
    np.testing.assert_allclose(P.mec_center, _grid(k), atol=1e-13)
    assert P.covering_radius == pytest.approx(np.sqrt(3) / (2 * k), rel=1e-13)
    # face neighbours only: 6 in the interior, 3 at a corner; edge and corner contacts don't count
    deg = np.diff(P.neighbor_offsets)
    interior = np.all((_grid(k) > 1 / k) & (_grid(k) < 1 - 1 / k), axis=1)
    assert np.all(deg[interior] == 6)
    assert deg.min() == (3 if k > 1 else 0)
    assert P.integration_error is not None and np.all(P.integration_error == 0.0)


def test_uniform_value_scales_integrals():
    P = partition(_grid(2), CUBE, Uniform(3.0))
    assert P.cost == pytest.approx(3.0 / 16, rel=1e-13)
    np.testing.assert_allclose(P.mass, 3.0 / 8, rtol=1e-13)


def test_fields_shapes_and_faces():
    rng = np.random.default_rng(0)
    x = rng.random((20, 3))
    P = partition(x, CUBE)
    n = 20
    for name in ("points", "centroid", "gradient", "centroid_rate", "mec_center"):
        assert getattr(P, name).shape == (n, 3), name
    for name in ("mass", "cost_per_agent", "polar_moment", "mass_rate", "mec_radius"):
        assert getattr(P, name).shape == (n,), name
    np.testing.assert_allclose(P.gradient, 2 * P.mass[:, None] * (P.points - P.centroid))
    assert P.mass.sum() == pytest.approx(1.0, rel=1e-13)
    # faces CCW seen from outside: their area vectors point away from the generator, and
    # each cell is closed (area vectors sum to zero)
    for i in range(n):
        total = np.zeros(3)
        for f in P.faces(i):
            a = 0.5 * sum(np.cross(f[k] - f[0], f[k + 1] - f[0]) for k in range(1, len(f) - 1))
            assert a @ (f.mean(axis=0) - P.points[i]) >= -1e-15
            total += a
        np.testing.assert_allclose(total, 0.0, atol=1e-13)
    # symmetric adjacency, and the balls hold their cells
    A = {(i, int(j)) for i in range(n) for j in P.neighbors[i]}
    assert A == {(j, i) for i, j in A}
    for i in range(n):
        d = np.linalg.norm(P.cell(i) - P.mec_center[i], axis=1)
        assert d.max() <= P.mec_radius[i] * (1 + 1e-12)


# ---------------------------------------------------------------------------- reference
def _random_domain(rng: np.random.Generator, kind: int) -> ConvexPolyhedron:
    if kind == 0:
        return ConvexPolyhedron(rng.normal(size=(25, 3)) * rng.uniform(0.5, 2.0, 3) + 3.0)
    if kind == 1:
        A = rng.normal(size=(14, 3))
        return ConvexPolyhedron.from_halfspaces(A, np.ones(14))
    return ConvexPolyhedron.regular("dodecahedron", 2.0, (100.0, -50.0, 7.0))


@pytest.mark.parametrize("seed", range(6))
def test_random_configurations_match_reference(seed):
    rng = np.random.default_rng(seed)
    Q = _random_domain(rng, seed % 3)
    n = int(rng.choice([1, 2, 7, 30]))
    x = Q.sample_uniform(rng, n)
    P = partition(x, Q)
    R = partition(x, Q, method="reference")
    _assert_matches(P, R, Q)
    assert P.mass.sum() == pytest.approx(Q.volume, rel=1e-12)
    np.testing.assert_allclose(P.mec_radius, R.mec_radius, rtol=1e-7)


def test_coincident_generators():
    rng = np.random.default_rng(1)
    x = rng.random((10, 3))
    y = np.vstack([x, x[3:4], x[7:8] + 1e-12])  # 10 and 11 repeat 3 and 7
    P = partition(y, CUBE)
    R = partition(y, CUBE, method="reference")
    _assert_matches(P, R, CUBE)
    P0 = partition(x, CUBE)
    np.testing.assert_allclose(P.mass[:10], P0.mass, atol=1e-15)
    assert P.mass[10] == 0.0 and P.mass[11] == 0.0
    np.testing.assert_array_equal(P.centroid[10:], y[10:])
    np.testing.assert_array_equal(P.mec_radius[10:], 0.0)
    assert P.cell(10).shape == (0, 3) and not {10, 11} & set(P.neighbor_index.tolist())
    # the lowest index owns the cell
    z = np.vstack([x[3:4], x])
    Pz = partition(z, CUBE)
    assert Pz.mass[4] == 0.0 and Pz.mass[0] == pytest.approx(P0.mass[3], rel=1e-13)


@pytest.mark.parametrize("case", ["coplanar", "collinear", "faces", "corners", "lattice"])
def test_degenerate_generators_match_reference(case):
    rng = np.random.default_rng(2)
    if case == "coplanar":
        x = np.c_[rng.random((12, 2)), np.full(12, 0.5)]
    elif case == "collinear":
        x = np.c_[np.linspace(0.05, 0.95, 6), np.full(6, 0.3), np.full(6, 0.7)]
    elif case == "faces":  # generators on the boundary of Q
        x = rng.random((12, 3))
        x[np.arange(12), rng.integers(0, 3, 12)] = rng.integers(0, 2, 12)
    elif case == "corners":
        x = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    else:  # a jittered-free lattice with a coplanar-symmetric defect
        x = np.vstack([_grid(3), [[0.5, 0.5, 0.0]]])
    P = partition(x, CUBE)
    R = partition(x, CUBE, method="reference")
    _assert_matches(P, R, CUBE)
    assert P.mass.sum() == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_jittered_lattice_in_a_thin_box_stays_closed(seed):
    # bisectors at small angles: slivers of vertices within rounding of a plane; each cell
    # must stay a closed surface (its faces' area vectors sum to zero) and tile Q
    Q = ConvexPolyhedron.box((0, 0, 0), (1, 1e-3, 1))
    rng = np.random.default_rng(seed)
    x = _grid(3) * [1, 1e-3, 1] + rng.normal(size=(27, 3)) * 1e-13
    P = partition(x, Q)
    _assert_matches(P, partition(x, Q, method="reference"), Q)
    assert P.mass.sum() == pytest.approx(Q.volume, rel=1e-12)
    for i in range(P.n):
        total = sum(
            0.5 * sum(np.cross(f[k] - f[0], f[k + 1] - f[0]) for k in range(1, len(f) - 1))
            for f in P.faces(i)
        )
        np.testing.assert_allclose(total, 0.0, atol=1e-15)


def test_boundary_generators_of_a_random_polyhedron():
    rng = np.random.default_rng(3)
    Q = _random_domain(rng, 0)
    x = Q.project(Q.centroid + 10 * rng.normal(size=(10, 3)))  # on faces, edges, corners
    x = np.vstack([x, Q.vertices[:3], Q.sample_uniform(rng, 10)])
    _assert_matches(partition(x, Q), partition(x, Q, method="reference"), Q)


@pytest.mark.parametrize("offset, scale", [(1e6, 1.0), (1e4, 1e-3), (0.0, 1e3)])
def test_exact_at_any_offset_and_scale(offset, scale):
    rng = np.random.default_rng(4)
    x = rng.random((40, 3))
    P0 = partition(x, CUBE)
    shift = np.array([offset, 2 * offset, -offset])
    Q = ConvexPolyhedron.box(shift, shift + scale)
    xs = x * scale + shift
    P = partition(xs, Q)
    ulp = 4 * np.finfo(float).eps * (np.abs(shift).max() / scale + 1)
    tol = 1e-10 + 1e3 * ulp
    assert np.max(np.abs(P.mass / scale**3 - P0.mass)) <= tol
    assert np.max(np.abs((P.centroid - shift) / scale - P0.centroid)) <= tol
    assert P.cost / scale**5 == pytest.approx(P0.cost, rel=tol)
    np.testing.assert_allclose(P.cost_per_agent / scale**5, P0.cost_per_agent, atol=tol * P0.cost)


# ---------------------------------------------------------------------------- densities
def test_tet_rule_is_exact_to_degree_7():
    bary, w = tet_rule(4)
    assert w.shape == (64,) and np.all(w > 0) and w.sum() == pytest.approx(1.0, abs=1e-15)
    rng = np.random.default_rng(5)
    T = rng.normal(size=(4, 3))
    q = bary @ T
    vol = abs(np.linalg.det(T[1:] - T[0])) / 6
    # the exact integral of a monomial over the tetrahedron: a fine Monte Carlo would be too
    # loose, so compare with the rule on the 8^2 red-refined children (exact too)
    kids = p3._refine(p3._refine(T[None]))
    for e in [(0, 0, 0), (1, 2, 0), (3, 1, 3), (0, 0, 7), (2, 2, 2), (4, 0, 3)]:

        def f(y, e=e):
            return y[..., 0] ** e[0] * y[..., 1] ** e[1] * y[..., 2] ** e[2]

        coarse = vol * np.sum(w * f(q))
        fine = np.sum(p3._volumes(kids) * np.sum(w * f(np.matmul(bary, kids)), axis=1))
        assert coarse == pytest.approx(fine, rel=1e-12, abs=1e-12)
    # degree 8 is not integrated exactly
    coarse = vol * np.sum(w * q[:, 0] ** 8)
    fine = np.sum(p3._volumes(kids) * np.sum(w * np.matmul(bary, kids)[..., 0] ** 8, axis=1))
    assert abs(coarse - fine) > 1e-10 * abs(fine)


def _gauss_box(mu, s, p):
    """Exact mass, centroid and H of the Gaussian exp(-|q - mu|^2 / (2 s^2)) over [0, 1]^3
    about p (a product of 1-D integrals)."""
    m0, m1, m2 = [], [], []
    for k in range(3):
        a, b = -mu[k] / (np.sqrt(2) * s), (1 - mu[k]) / (np.sqrt(2) * s)
        z0 = s * np.sqrt(np.pi / 2) * (erf(b) - erf(a))
        ga, gb = np.exp(-(mu[k] ** 2) / (2 * s * s)), np.exp(-((1 - mu[k]) ** 2) / (2 * s * s))
        z1 = s * s * (ga - gb)  # int (x - mu) g
        z2 = s * s * z0 + s * s * (-mu[k] * ga - (1 - mu[k]) * gb)  # int (x - mu)^2 g
        c = mu[k] - p[k]
        m0.append(z0)
        m1.append(z1 + c * z0)  # about p
        m2.append(z2 + 2 * c * z1 + c * c * z0)
    M = m0[0] * m0[1] * m0[2]
    F = np.array([m1[0] * m0[1] * m0[2], m0[0] * m1[1] * m0[2], m0[0] * m0[1] * m1[2]])
    H = m2[0] * m0[1] * m0[2] + m0[0] * m2[1] * m0[2] + m0[0] * m0[1] * m2[2]
    return M, p + F / M, H


@pytest.mark.parametrize(
    "s, tol", [(0.5, 1e-6), (0.2, 1e-6), (0.1, 1e-6), (0.5, 1e-9), (0.2, 1e-9)]
)
def test_gaussian_error_below_estimate_and_tol(s, tol):
    mu = np.array([0.4, 0.55, 0.7])
    p = np.array([0.3, 0.6, 0.45])
    M, C, H = _gauss_box(mu, s, p)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IntegrationWarning)
        P = partition(p[None], CUBE, Gaussian3D(mu, s * s), tol=tol)
    assert P.integration_error is not None
    est = float(P.integration_error[0])
    err = max(abs(P.mass[0] - M) / M, np.abs(P.centroid[0] - C).max() / CUBE.diameter,
              abs(P.cost - H) / H)  # fmt: skip
    assert est <= tol
    assert err <= est


def test_gaussian_fixed_rule_and_narrow_warning():
    mu, p = np.array([0.4, 0.55, 0.7]), np.array([0.3, 0.6, 0.45])
    P = partition(p[None], CUBE, Gaussian3D(mu, 0.01), tol=float("inf"))
    M, _, _ = _gauss_box(mu, 0.1, p)
    assert P.integration_error is not None and np.isinf(P.integration_error[0])
    assert abs(P.mass[0] - M) < 1e-3 * M
    with pytest.warns(IntegrationWarning, match="cell 0 has an estimated"):
        partition(p[None], CUBE, Gaussian3D(mu, 1e-4), tol=1e-8)
    with pytest.raises(ValueError, match="cell 0 has an estimated"):
        partition(p[None], CUBE, Gaussian3D(mu, 1e-4), tol=1e-8, strict=True)


def test_mixture_and_callables_match_reference():
    rng = np.random.default_rng(6)
    Q = _random_domain(rng, 1)
    x = Q.sample_uniform(rng, 12)
    mix = GaussianMixture3D(Q.sample_uniform(rng, 2), [0.3, 0.5], [1.0, 2.0])

    def fn(q):
        return 1.0 + q[:, 0] ** 2 + 0.5 * np.sin(q[:, 1])

    for dens in (mix, fn, DensityFunction(fn)):
        P = partition(x, Q, dens, tol=1e-10)
        R = partition(x, Q, dens, method="reference")
        _assert_matches(P, R, Q, tol=1e-8)
        assert P.integration_error is not None and np.all(P.integration_error <= 1e-10)


def test_compiled_gaussian_rule_equals_the_node_path():
    mix = GaussianMixture3D(
        [[0.2, 0.3, 0.4], [0.7, 0.1, 0.6]],
        [[[0.05, 0.01, 0.0], [0.01, 0.03, 0.005], [0.0, 0.005, 0.02]], 0.1],
        [1.0, 2.5],
    )
    rng = np.random.default_rng(8)
    T, b = rng.random((200, 4, 3)), rng.random((200, 3))
    sums, pairs = p3._rule_on(mix, 0.0, False)
    fn = p3._density_fn(mix, 0.0, False)
    ref = p3._leaf_sums(T, b, fn)
    np.testing.assert_allclose(sums(T, b), ref, rtol=0, atol=1e-14 * np.abs(ref).max())
    q2, e = pairs(T, b)
    r2, re = p3._leaf_pairs(T, b, fn)
    np.testing.assert_allclose(q2, r2, rtol=0, atol=1e-14 * np.abs(r2).max())
    np.testing.assert_allclose(e, re, rtol=1e-9, atol=1e-16)

    class Shifted(Gaussian3D):  # its own values: the node path
        def __call__(self, q, t=0.0):
            return super().__call__(q, t) + 1.0

    assert p3._gauss_form(Shifted()) is None
    assert p3._gauss_form(Gaussian3D()) is not None


def test_3d_densities_check_their_arguments():
    with pytest.raises(ValueError, match=r"mean must be a finite \(3,\)"):
        Gaussian3D(mean=(0.0, 0.0))
    with pytest.raises(ValueError, match="symmetric positive definite"):
        Gaussian3D(cov=-1.0)
    with pytest.raises(ValueError, match="amplitude"):
        Gaussian3D(amplitude=0.0)
    with pytest.raises(ValueError, match="one covariance per component"):
        GaussianMixture3D([[0, 0, 0], [1, 1, 1]], [0.1])
    with pytest.raises(ValueError, match="weights"):
        GaussianMixture3D([[0, 0, 0]], 0.1, [-1.0])
    with pytest.raises(ValueError, match=r"shape \(m, 3\)"):
        Gaussian3D()(np.zeros((2, 2)))


def test_time_varying_density_rates():
    def fn(q, t):
        return np.exp(-np.sum((q - [0.3 + 0.1 * t, 0.5, 0.5]) ** 2, axis=1) / 0.1)

    dens = DensityFunction(fn, static=False)
    x = np.random.default_rng(7).random((6, 3))
    P = partition(x, CUBE, dens, 0.5, tol=1e-8)
    h = 1e-3
    Pp = partition(x, CUBE, dens, 0.5 + h, tol=1e-8)
    Pm = partition(x, CUBE, dens, 0.5 - h, tol=1e-8)
    np.testing.assert_allclose(P.mass_rate, (Pp.mass - Pm.mass) / (2 * h), rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(
        P.centroid_rate, (Pp.centroid - Pm.centroid) / (2 * h), rtol=1e-3, atol=1e-6
    )
    assert np.all(partition(x, CUBE, dens, 0.5, compute_rates=False).mass_rate == 0.0)


# ---------------------------------------------------------------------------- Lloyd, errors
def test_lloyd_from_random_starts_is_monotone():
    for seed in range(3):
        x = np.random.default_rng(seed).random((16, 3))
        costs = []
        for _ in range(30):
            P = partition(x, CUBE, compute_mec=False)
            costs.append(P.cost)
            x = P.centroid
        assert np.all(np.diff(costs) <= 1e-14 * costs[0])
        assert costs[-1] < 0.8 * costs[0]


def test_lloyd_at_64_reaches_the_grid_cost():
    # 4 x 4 x 4 grid: H = 1/64; Lloyd from random starts ends at or below it
    for seed in range(2):
        x = CUBE.sample_uniform(np.random.default_rng(seed), 64)
        costs = []
        for _ in range(150):
            P = partition(x, CUBE, compute_mec=False)
            costs.append(P.cost)
            x = P.centroid
        assert np.all(np.diff(costs) <= 1e-14 * costs[0])
        assert costs[-1] <= 1 / 64
        step = np.linalg.norm(P.gradient, axis=1) / (2 * P.mass)  # ||p_i - C_i||
        assert step.max() < 0.01 * 0.25  # a hundredth of the cells' width


def test_arguments_are_checked():
    x = np.full((2, 3), 0.5) + [[0.1, 0, 0], [-0.1, 0, 0]]
    with pytest.raises(ValueError, match=r"points\[1\] = .* lies outside"):
        partition([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]], CUBE)
    with pytest.raises(ValueError, match=r"shape \(m, 3\)"):
        partition([[0.5, 0.5]], CUBE)
    with pytest.raises(ValueError, match="not finite"):
        partition([[0.5, np.nan, 0.5]], CUBE)
    with pytest.raises(ValueError, match="weights"):
        partition(x, CUBE, weights=[0.0, 1.0])
    with pytest.raises(ValueError, match="performance='d2' only"):
        partition(x, CUBE, performance=("power", 3.0))
    with pytest.raises(ValueError, match="method must be"):
        partition(x, CUBE, method="qhull")
    with pytest.raises(ValueError, match="2-D density"):
        partition(x, CUBE, Gaussian())
    with pytest.raises(ValueError, match="ConvexPolygon .* or a ConvexPolyhedron"):
        partition(x, "cube")
    with pytest.raises(ValueError, match="invalid value"):
        partition(x, CUBE, lambda q: -np.ones(q.shape[0]))
    with pytest.raises(ValueError, match="tol must be"):
        partition(x, CUBE, tol=0.0)
