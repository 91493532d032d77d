"""Moments of Gaussians over the cells by Green's theorem (``geometry._gauss_kernels``, the
engine's mode for Gaussian forms under error control): closed forms on whole boxes, random
Voronoi cells against the independent 2-D quadrature, rank-1 and time-varying terms, cells
far from the mean, means on edges and vertices, and the dispatch."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import integrate

from benchmarks.accuracy import measures
from benchmarks.gauss_moments import engine_errors as _rel
from coverage_env import ConvexPolygon
from coverage_env.densities import (
    EllipseRing,
    Gaussian,
    GaussianMixture,
    Line,
    MovingTarget,
)
from coverage_env.geometry import IntegrationWarning, cell_integrals, engine, partition
from coverage_env.geometry import _gauss_kernels as gk
from coverage_env.geometry.batched import batched_partition
from coverage_env.scenarios import GaussianFeatures

BOX = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)


def _axis_moments(lo: float, hi: float, m: float, s: float) -> np.ndarray:
    """Integrals of x^k exp(-(x - m)^2 / (2 s^2)) over [lo, hi], k = 0, 1, 2 (adaptive 1-D
    quadrature to 1e-12 relative, about x - m so that nothing cancels)."""
    out = []
    for k in range(3):

        def f(u, k=k):
            return (u + m) ** k * np.exp(-0.5 * (u / s) ** 2)

        a, b = lo - m, hi - m
        pts = [0.0] if a < 0.0 < b else None
        with warnings.catch_warnings():  # its roundoff notice at 1e-12: the value is fine
            warnings.simplefilter("ignore", integrate.IntegrationWarning)
            v, _ = integrate.quad(f, a, b, points=pts, epsabs=0.0, epsrel=1e-12, limit=200)
        out.append(v)
    return np.array(out)


def _box_reference(p: np.ndarray, mean, sx: float, sy: float, box=(-1.0, 1.0, -1.0, 1.0)):
    """Mass, first moment about p, and H about p of an axis-aligned Gaussian over a box."""
    X = _axis_moments(box[0], box[1], mean[0], sx)
    Y = _axis_moments(box[2], box[3], mean[1], sy)
    mass = X[0] * Y[0]
    fx = (X[1] - p[0] * X[0]) * Y[0]
    fy = (Y[1] - p[1] * Y[0]) * X[0]
    h = (X[2] - 2 * p[0] * X[1] + p[0] ** 2 * X[0]) * Y[0] + (
        Y[2] - 2 * p[1] * Y[1] + p[1] ** 2 * Y[0]
    ) * X[0]
    return np.array([mass, fx, fy, h])


def _strict(*args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error", IntegrationWarning)
        return partition(*args, **kw)


def _quadrature(*args, **kw):
    """The same partition through the 2-D error-controlled quadrature (independent code)."""
    engine.GAUSS_MOMENTS = False
    try:
        return _strict(*args, **kw)
    finally:
        engine.GAUSS_MOMENTS = True


def _errors(P, ref_mass, ref_first, ref_h):
    ref = np.column_stack([ref_mass, ref_first, ref_h])
    return measures(P, ref)[1]


BOX_CASES = [
    ((0.0, 0.0), 1e-2, 1e-2),
    ((0.3, -0.2), 1e-3, 1e-3),
    ((0.98, 0.97), 1e-4, 1e-4),  # near a vertex of Q, partly outside
    ((0.2, 0.1), 0.3, 0.02),  # anisotropic
    ((1.3, 0.2), 1e-2, 1e-2),  # mean outside Q
    ((3.0, 0.0), 1e-2, 1e-2),  # 20 sigma outside: masses ~1e-90
    ((0.1, 0.0), 4.0, 4.0),  # wider than Q
]


@pytest.mark.parametrize("mean,vx,vy", BOX_CASES)
@pytest.mark.parametrize("tol", [1e-6, 1e-9])
def test_gauss_moments__whole_box_matches_the_closed_form(mean, vx, vy, tol):
    """One agent: its cell is Q, and the mass, first moments and H of an axis-aligned
    Gaussian over a box are products of 1-D integrals."""
    p = np.array([[0.15, -0.1]])
    P = _strict(p, BOX, Gaussian(mean, [vx, vy]), tol=tol)
    ref = _box_reference(p[0], mean, np.sqrt(vx), np.sqrt(vy))
    first = P.mass * (P.centroid - P.points)[:, 0], P.mass * (P.centroid - P.points)[:, 1]
    R = np.max(np.linalg.norm(P.cell(0) - p[0], axis=1))
    err = max(
        abs(P.mass[0] - ref[0]) / ref[0],
        abs(first[0][0] - ref[1]) / (ref[0] * R),
        abs(first[1][0] - ref[2]) / (ref[0] * R),
        abs(P.cost_per_agent[0] - ref[3]) / ref[3],
    )
    assert np.isfinite(P.mass).all() and P.mass[0] > 0
    assert P.integration_error[0] <= tol
    assert err <= tol
    assert err <= P.integration_error[0] + 1e-11


def test_gauss_moments__rotated_anisotropic_gaussian_on_a_rotated_box():
    """A rotated covariance over the box rotated with it is separable in the rotated frame."""
    a = 0.6
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    corners = np.array([[-1.0, -0.5], [1.0, -0.5], [1.0, 0.5], [-1.0, 0.5]])
    dom = ConvexPolygon(corners @ rot.T)
    cov = rot @ np.diag([0.05, 0.004]) @ rot.T
    mean_local = np.array([0.4, 0.3])
    p_local = np.array([-0.2, 0.1])
    P = _strict((rot @ p_local)[None], dom, Gaussian(rot @ mean_local, cov), tol=1e-9)
    ref = _box_reference(p_local, mean_local, np.sqrt(0.05), np.sqrt(0.004), (-1, 1, -0.5, 0.5))
    assert P.mass[0] == pytest.approx(ref[0], rel=1e-9)
    assert P.cost_per_agent[0] == pytest.approx(ref[3], rel=1e-9)
    first_local = rot.T @ (P.mass[0] * (P.centroid[0] - P.points[0]))
    np.testing.assert_allclose(first_local, ref[1:3], rtol=0, atol=1e-9 * ref[0])


def _mixture32(rng):
    return GaussianMixture(
        rng.uniform(-1.2, 1.2, (32, 2)), list(rng.uniform(0.002, 0.05, 32)), rng.uniform(0.5, 2, 32)
    )


DENSITIES = {
    "cov 1e-2": lambda rng: Gaussian((0.1, 0.2), 1e-2),
    "cov 1e-3 off-centre": lambda rng: Gaussian((0.55, -0.3), 1e-3),
    "cov 1e-4 near a vertex": lambda rng: Gaussian((0.97, -0.96), 1e-4),
    "anisotropic": lambda rng: Gaussian((-0.2, 0.3), [[0.08, 0.05], [0.05, 0.04]]),
    "mixture of 32": _mixture32,
    "line phi_1": lambda rng: Line(1.0, -1.0, 0.1, k=50.0),
}


@pytest.mark.parametrize("n", [4, 16, 64])
@pytest.mark.parametrize("name", list(DENSITIES))
def test_gauss_moments__voronoi_cells_against_the_2d_quadrature(name, n):
    """Random Voronoi cells: every cell's mass, first moments and H within tol (and within
    its estimate) of the 2-D error-controlled quadrature run to 1e-11."""
    rng = np.random.default_rng(n)
    dens = DENSITIES[name](rng)
    tol = 1e-6
    for _ in range(2):
        p = BOX.sample_uniform(rng, n)
        P = _strict(p, BOX, dens, tol=tol, compute_mec=False)
        Q = _quadrature(p, BOX, dens, tol=1e-11, compute_mec=False)
        np.testing.assert_array_equal(P.vertices, Q.vertices)
        true = _errors(P, Q.mass, Q.mass[:, None] * (Q.centroid - Q.points), Q.cost_per_agent)
        assert np.all(P.integration_error <= tol)
        assert np.all(true <= tol), true.max()
        assert np.all(true <= P.integration_error + 1e-11), np.max(true - P.integration_error)


def test_gauss_moments__lpac_features_and_fig1():
    """The scenarios' densities (32 features on a 1024 square, and paper-fig1's Gaussian)."""
    rng = np.random.default_rng(5)
    cases = [
        (ConvexPolygon.box(0.0, 0.0, 1024.0, 1024.0), GaussianFeatures()(rng), 32),
        (ConvexPolygon.paper_fig1(), Gaussian((0.35, 0.25), 0.1), 16),
    ]
    for dom, dens, n in cases:
        p = dom.sample_uniform(rng, n)
        P = _strict(p, dom, dens, compute_mec=False)
        Q = _quadrature(p, dom, dens, tol=1e-11, compute_mec=False)
        true = _errors(P, Q.mass, Q.mass[:, None] * (Q.centroid - Q.points), Q.cost_per_agent)
        assert np.all(true <= 1e-6) and np.all(P.integration_error <= 1e-6)
        assert P.cost == pytest.approx(Q.cost, rel=1e-6)


def test_gauss_moments__moving_target_rates_match_the_quadrature():
    """M_dot and C_dot of a moving mean (d(phi)/dt = phi (P d) . v) from the same edge
    integrals, against the 2-D quadrature's rates and a central difference in t."""
    dens = MovingTarget.circle(k=50.0)
    p = BOX.sample_uniform(np.random.default_rng(2), 8)
    t = 0.7
    P = _strict(p, BOX, dens, t, tol=1e-9, compute_mec=False)
    Q = _quadrature(p, BOX, dens, t, tol=1e-11, compute_mec=False)
    scale = P.mass.sum()
    np.testing.assert_allclose(P.mass_rate, Q.mass_rate, rtol=0, atol=1e-7 * scale)
    big = P.mass > 1e-6 * scale
    np.testing.assert_allclose(P.centroid_rate[big], Q.centroid_rate[big], rtol=0, atol=1e-5)
    # at the fixed cells, d/dt of the integrals
    h = 1e-5
    v, o = P.vertices, P.offsets
    m1, *_ = cell_integrals(v, o, p, dens, t + h, tol=1e-12)
    m0, *_ = cell_integrals(v, o, p, dens, t - h, tol=1e-12)
    np.testing.assert_allclose(P.mass_rate, (m1 - m0) / (2 * h), rtol=0, atol=1e-6 * scale)


def test_gauss_moments__mean_on_an_edge_and_on_a_vertex():
    """Agents placed symmetrically about the mean put it on their shared edge (two agents)
    or on a Voronoi vertex (four): equal masses that add up to the closed form."""
    g = Gaussian((0.0, 0.0), 1e-3)
    exact = _box_reference(np.zeros(2), (0.0, 0.0), np.sqrt(1e-3), np.sqrt(1e-3))[0]
    for pts in ([[-0.3, 0.0], [0.3, 0.0]], [[-0.4, -0.4], [0.4, -0.4], [0.4, 0.4], [-0.4, 0.4]]):
        P = _strict(pts, BOX, g, tol=1e-9)
        assert P.mass.sum() == pytest.approx(exact, rel=1e-9)
        np.testing.assert_allclose(P.mass, P.mass[0], rtol=1e-9)
        assert np.all(np.isfinite(P.centroid))


def test_gauss_moments__far_from_the_mean_no_cancellation():
    """A Gaussian 25 sigma outside Q: cell masses near 1e-140 come out to the tolerance,
    finite and positive, with the closed form's total."""
    g = Gaussian((1.5, 0.0), 4e-4)
    p = BOX.sample_uniform(np.random.default_rng(4), 16)
    P = _strict(p, BOX, g, tol=1e-6)
    exact = _box_reference(np.zeros(2), (1.5, 0.0), 0.02, 0.02)[0]
    assert 0 < exact < 1e-100
    assert P.mass.sum() == pytest.approx(exact, rel=1e-6)
    assert np.all(np.isfinite(P.centroid)) and np.all(P.mass >= 0)


def test_gauss_moments__batched_partition_equals_partition_env_by_env():
    """The batched kernel runs the same edge integrals (a moving mean: each env its time)."""
    rng = np.random.default_rng(9)
    for dens in (Gaussian((0.35, 0.25), 0.1), MovingTarget.circle(k=20.0)):
        pts = np.stack([BOX.sample_uniform(rng, 12) for _ in range(5)])
        tt = np.linspace(0.0, 2.0, 5)
        bp = batched_partition(pts, BOX, dens, tt, tol=1e-6)
        for b in range(5):
            one = partition(
                pts[b], BOX, dens, tt[b], tol=1e-6, compute_mec=False, compute_rates=False
            )
            np.testing.assert_array_equal(bp.env(b).mass, one.mass)
            np.testing.assert_array_equal(bp.env(b).cost_per_agent, one.cost_per_agent)
            np.testing.assert_array_equal(bp.env(b).integration_error, one.integration_error)


def test_gauss_moments__used_only_for_gaussian_forms_under_error_control():
    g = Gaussian((0.1, 0.2), 1e-2)
    kind, form = g.compiled_form()
    assert engine._prefer_gauss(engine.MODE_FORM, kind, form, 1e-6) == engine.MODE_GAUSS
    assert engine._prefer_gauss(engine.MODE_FORM, kind, form, np.inf) == engine.MODE_FORM
    rk, rf = EllipseRing().compiled_form()
    assert engine._prefer_gauss(engine.MODE_FORM, rk, rf, 1e-6) == engine.MODE_FORM
    bad = form.copy()
    bad[0, 2] = -1.0  # not positive semi-definite
    assert not gk.supported(bad)
    assert engine._prefer_gauss(engine.MODE_FORM, kind, bad, 1e-6) == engine.MODE_FORM
    # the fixed rule and other performance functions keep the 2-D quadrature
    p = BOX.sample_uniform(np.random.default_rng(0), 6)
    fixed = partition(p, BOX, g, tol=np.inf)
    assert np.all(np.isinf(fixed.integration_error))


def test_gauss_moments__whitening_of_rank_one_and_rotated_forms():
    """whiten: u_1, u_2 reproduce P = u_1 u_1' + g u_2 u_2', orientation is kept, and the
    Jacobian and rate vector follow."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(2, 2))
    P = A @ A.T + 0.1 * np.eye(2)
    v = np.array([0.3, -0.7])
    rows = np.array([[0.1, 0.2, P[0, 0], P[0, 1], P[1, 1], 2.0, v[0], v[1]],
                     [0.0, 0.0, 2.0, -2.0, 2.0, 1.0, 0.0, 0.0]])  # fmt: skip
    W, ok = gk.whiten(rows)
    assert ok
    u1, u2 = W[0, 2:4], W[0, 4:6]
    np.testing.assert_allclose(np.outer(u1, u1) + np.outer(u2, u2), P, atol=1e-12)
    assert np.linalg.det(np.stack([u1, u2])) > 0
    assert W[0, 7] == pytest.approx(2.0 / np.sqrt(np.linalg.det(P)))
    d = np.array([0.4, 0.5])
    z = np.array([u1 @ d, u2 @ d])
    assert W[0, 8] * z[0] + W[0, 9] * z[1] == pytest.approx((P @ d) @ v)
    assert W[1, 6] == 0.0  # rank 1 (a Line)
    u1 = W[1, 2:4]
    np.testing.assert_allclose(np.outer(u1, u1), [[2.0, -2.0], [-2.0, 2.0]], atol=1e-12)


def test_gauss_moments__tiny_cell_far_from_the_mean_falls_back_to_the_2d_rule():
    """Moments about the mean cancel in a cell 1e-4 sigma wide at 3 sigma (relative rounding
    ~(3 / 1e-4)^2 eps): the edge integrals say so, and the cell is integrated with the 2-D
    rule instead, within tol and without a warning."""
    g = Gaussian((0.0, 0.0), 1e-2)
    tri = np.array([[0.3, 0.0], [0.30001, 0.0], [0.3, 0.00001]])
    v, o, root = tri, np.array([0, 3]), tri.mean(axis=0)[None]
    with warnings.catch_warnings():
        warnings.simplefilter("error", IntegrationWarning)
        m, c, j, _, _, err = cell_integrals(v, o, root, g, tol=1e-6, return_error=True)
    raw = np.zeros((1, 10))
    est = np.zeros(1)
    form = np.ascontiguousarray(g.compiled_form()[1])
    gk.gauss_cells(root, v, o, form, False, 1e-6, raw, est, np.zeros(0, dtype=np.int64))
    assert est[0] > 1e-6  # the edge integrals alone miss tol here
    engine.GAUSS_MOMENTS = False
    try:
        m2, c2, j2, *_ = cell_integrals(v, o, root, g, tol=1e-11)
    finally:
        engine.GAUSS_MOMENTS = True
    assert err[0] <= 1e-6
    assert m[0] == pytest.approx(m2[0], rel=1e-6)
    assert j[0] == pytest.approx(j2[0], rel=1e-6)


def _raw_cells(dom, dens, p, tol, share):
    """gauss_cells_shared on the partition's cells: raw sums, estimates, cell radii."""
    P = partition(p, dom, dens, tol=np.inf, compute_mec=False)
    v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
    form = np.ascontiguousarray(dens.compiled_form()[1])
    raw = np.zeros((p.shape[0], 10))
    est = np.zeros(p.shape[0])
    gk.gauss_cells_shared(p, v, o, form, False, tol, raw, est, share)
    R = np.array([np.max(np.linalg.norm(P.cell(i) - p[i], axis=1)) for i in range(P.n)])
    return raw, est, R, P


def test_gauss_moments__edge_twins_pair_the_two_sides_of_each_voronoi_edge():
    """Every edge between two cells has exactly one twin, in the other cell, running the
    other way; edges on the boundary of Q have none."""
    dom = ConvexPolygon.paper_fig1()
    p = dom.sample_uniform(np.random.default_rng(1), 16)
    P = partition(p, dom, compute_mec=False)
    v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
    tw = gk.edge_twins(v, o)
    nxt = np.array([o[i] + (a + 1) % (o[i + 1] - o[i]) for i in range(P.n)
                    for a in range(o[i + 1] - o[i])])  # fmt: skip
    cell = np.repeat(np.arange(P.n), np.diff(o))
    paired = tw >= 0
    assert np.all(tw[tw[paired]] == np.flatnonzero(paired))
    assert np.all(cell[tw[paired]] != cell[paired])
    np.testing.assert_allclose(v[tw[paired]], v[nxt[paired]], atol=1e-13)
    np.testing.assert_allclose(v[nxt[tw[paired]]], v[paired], atol=1e-13)
    # unpaired edges lie on the boundary of Q
    q = dom.vertices
    qa, qb = q, np.roll(q, -1, axis=0)
    for x in 0.5 * (v[~paired] + v[nxt[~paired]]):
        s = np.clip(np.einsum("ij,ij->i", x - qa, qb - qa) / np.sum((qb - qa) ** 2, 1), 0, 1)
        assert np.min(np.linalg.norm(qa + s[:, None] * (qb - qa) - x, axis=1)) < 1e-12
    # each cell's neighbours are the cells across its paired edges
    nb = P.neighbors
    for i in range(P.n):
        t = tw[o[i] : o[i + 1]]
        assert set(cell[t[t >= 0]].tolist()) == set(nb[i].tolist())


def _labelled_cells(dom, p, weights=None):
    """The clipper's cells of p flattened as the engine flattens them: vertices, offsets
    and the label of each edge (the agent whose bisector carries it, < 0 for Q's)."""
    from coverage_env.geometry import _k_cells

    qv, qn, qo = engine._domain_arrays(dom)
    w = np.zeros(0) if weights is None else weights
    n = p.shape[0]
    bad, cx, cy, cl, cnt, _ = _k_cells._clip_all(
        p, qv, qn, qo, dom.diameter, np.arange(n), np.inf, False, w
    )
    assert bad < 0
    o = np.concatenate([[0], np.cumsum(cnt)])
    v = np.concatenate([np.column_stack([cx[i, : cnt[i]], cy[i, : cnt[i]]]) for i in range(n)])
    lab = np.concatenate([cl[i, : cnt[i]] for i in range(n)])
    return np.ascontiguousarray(v), o, lab


@pytest.mark.parametrize("n", [2, 16, 64])
def test_gauss_moments__label_twins_equal_the_geometric_twins(n):
    """The twins read off the clipper's edge labels (what the engine shares) are the twins
    found by matching endpoints (edge_twins), Voronoi cells and power cells alike, also
    with agents on a common line (collinear bisector ends)."""
    dom = ConvexPolygon.paper_fig1()
    rng = np.random.default_rng(n)
    for trial in range(6):
        p = dom.sample_uniform(rng, n)
        if trial == 5:  # a row of agents: parallel bisectors ending on Q's edges
            p[:, 1] = 0.1
            p[:, 0] = np.linspace(-0.3, 0.5, n)
        w = None if trial % 2 == 0 else rng.uniform(0.0, 0.01, n)
        v, o, lab = _labelled_cells(dom, p, w)
        got = gk.label_twins(v, o, lab)
        ref = gk.edge_twins(v, o)
        np.testing.assert_array_equal(got, ref)
        if n > 2:
            assert (got >= 0).sum() > 0


@pytest.mark.parametrize("tol", [1e-2, 1e-6, 1e-9])
def test_gauss_moments__shared_edges_equal_unshared(tol):
    """One Gaussian (paper-fig1's, and an anisotropic one): the cells that reuse their
    twin's edge integrals get the sums that integrating every edge gives, to 2e-13 (1.0e-13
    measured: the rounding of the two copies of each vertex) where both refine the same
    pieces, as most cells do; a cell that inherits pieces its twin split further differs
    by at most the two estimates."""
    dom = ConvexPolygon.paper_fig1()
    rng = np.random.default_rng(7)
    for dens in (Gaussian((0.35, 0.25), 0.1), Gaussian((-0.2, 0.4), [[0.05, 0.02], [0.02, 0.03]])):
        for _ in range(3):
            p = dom.sample_uniform(rng, 16)
            a, ea, R, _ = _raw_cells(dom, dens, p, tol, True)
            b, eb, _, _ = _raw_cells(dom, dens, p, tol, False)
            d = _rel(a, b, R)
            assert np.all(d <= ea + eb + 2e-13), d.max()
            assert np.median(d) <= 2e-13
            assert np.all(ea <= tol) and np.all(eb <= tol)


def test_gauss_moments__shared_edges_within_tol_of_a_fine_reference():
    """A mixture (lpac's 32 features, and 32 narrow terms on the box): with shared edges the
    cells refine what they inherit further where their own tolerance asks for it, so the two
    ways differ by at most their estimates, and both are within tol of the 2-D quadrature
    run to 1e-11."""
    rng = np.random.default_rng(11)
    cases = [
        (ConvexPolygon.box(0.0, 0.0, 1024.0, 1024.0), GaussianFeatures()(rng), 32),
        (BOX, _mixture32(rng), 24),
    ]
    tol = 1e-6
    for dom, dens, n in cases:
        p = dom.sample_uniform(rng, n)
        a, ea, R, P = _raw_cells(dom, dens, p, tol, True)
        b, eb, _, _ = _raw_cells(dom, dens, p, tol, False)
        Q = _quadrature(p, dom, dens, tol=1e-11, compute_mec=False)
        ref = np.column_stack([Q.mass, Q.mass[:, None] * (Q.centroid - Q.points), Q.cost_per_agent])
        assert np.all(ea <= tol) and np.all(eb <= tol)
        assert np.all(_rel(a, ref, R) <= tol)
        assert np.all(_rel(b, ref, R) <= tol)
        assert np.all(_rel(a, ref, R) <= ea + 1e-11)
        assert np.all(_rel(a, b, R) <= ea + eb + 1e-11)
