"""The centroid Jacobian dC/dP and the tracking laws built on it (exact and distributed).

dC/dP is checked against central finite differences of the engine's centroids (the
engine integrates the cells, the Jacobian integrates along their edges: two independent
computations); the laws against the error dynamics they are designed for.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines import (
    DistributedTracking,
    ExactTracking,
    Tracking,
    lloyd_fixed_point,
    make_controller,
    rollout,
)
from coverage_env import ConvexPolygon, voronoi_coverage_v0
from coverage_env.densities import Gaussian, GaussianMixture, MovingTarget, Uniform
from coverage_env.geometry import partition
from coverage_env.geometry.jacobian import bisector_edges, centroid_jacobian
from coverage_env.scenarios import get_scenario

make_env = voronoi_coverage_v0.parallel_env


def finite_difference_jacobian(p, domain, density, t, *, h, subdivisions):
    n = p.shape[0]
    J = np.zeros((n, 2, n, 2))
    for j in range(n):
        for b in range(2):
            up, down = p.copy(), p.copy()
            up[j, b] += h
            down[j, b] -= h
            cu = partition(up, domain, density, t, subdivisions=subdivisions).centroid
            cd = partition(down, domain, density, t, subdivisions=subdivisions).centroid
            J[:, :, j, b] = (cu - cd) / (2 * h)
    return J


def _fig1():
    sc = get_scenario("paper-fig1")
    return sc.make_domain(), sc.make_density()


# (name, domain, density, n, time, subdivisions of the engine's cell quadrature)
JACOBIAN_CASES = [
    ("uniform-square", ConvexPolygon.unit_square(), Uniform(), 10, 0.0, None),
    ("fig1-heptagon", *_fig1(), 8, 0.0, 4),
    ("moving-target", ConvexPolygon.box(-1, -1, 1, 1), MovingTarget.circle((0, 0), 0.5), 8, 0.7, 4),
    (
        "bimodal",
        ConvexPolygon.box(-1, -1, 1, 1),
        GaussianMixture([[-0.5, -0.4], [0.45, 0.5]], 0.08, [1.0, 0.6]),
        7,
        0.0,
        4,
    ),
]


@pytest.mark.parametrize(
    "name, domain, density, n, t, s", JACOBIAN_CASES, ids=[c[0] for c in JACOBIAN_CASES]
)
@pytest.mark.parametrize("seed", [0, 1])
def test_centroid_jacobian__matches_central_finite_differences(
    name, domain, density, n, t, s, seed
):
    p = domain.sample_uniform(np.random.default_rng(seed), n)
    part = partition(p, domain, density, t, subdivisions=s)
    J = centroid_jacobian(part, density)
    # h = 1e-6 D: truncation ~h^2 and rounding ~1e-16 / h are both below 1e-9 relative; the
    # engine's quadrature at s = 4 is accurate to ~1e-10 (at its default s the finite
    # differences of its own quadrature error reach ~4e-6, measured)
    J_fd = finite_difference_jacobian(
        p, domain, density, t, h=1e-6 * domain.diameter, subdivisions=s
    )
    rel = np.abs(J - J_fd).max() / np.abs(J).max()
    assert rel < 1e-5, rel  # measured over 6 seeds: at most 2e-8 (uniform), 9e-10 .. 2.5e-8


def test_centroid_jacobian__closed_form_for_two_agents_on_the_unit_square():
    # p = (x1, 1/2), (x2, 1/2): V_1 = [0, m] x [0, 1], m = (x1 + x2) / 2, d = x2 - x1, and
    # the edge integrals give dC_1/dp_1 = diag(1/4, 1/(12 m d)), dC_1/dp_2 = diag(1/4, -1/(12 m d))
    x1, x2 = 0.3, 0.7
    m, d = 0.5 * (x1 + x2), x2 - x1
    part = partition([[x1, 0.5], [x2, 0.5]], ConvexPolygon.unit_square())
    J = centroid_jacobian(part)
    np.testing.assert_allclose(J[0, :, 0, :], np.diag([0.25, 1 / (12 * m * d)]), atol=1e-14)
    np.testing.assert_allclose(J[0, :, 1, :], np.diag([0.25, -1 / (12 * m * d)]), atol=1e-14)
    # by symmetry about x = 1/2 the right cell mirrors it (1 - m = m here)
    np.testing.assert_allclose(J[1, :, 1, :], np.diag([0.25, 1 / (12 * m * d)]), atol=1e-14)


def test_centroid_jacobian__blocks_vanish_outside_the_voronoi_neighbours():
    dom = ConvexPolygon.unit_square()
    p = dom.sample_uniform(np.random.default_rng(3), 30)
    part = partition(p, dom, Gaussian((0.4, 0.6), 0.05))
    J = centroid_jacobian(part, Gaussian((0.4, 0.6), 0.05))
    nz = np.abs(J).max(axis=(1, 3)) > 0
    pattern = np.eye(30, dtype=bool)
    for i, nb in enumerate(part.neighbors):
        pattern[i, nb] = True
    np.testing.assert_array_equal(nz, pattern)


def test_bisector_edges__pair_every_shared_edge_once_from_each_side():
    dom = ConvexPolygon.paper_fig1()
    part = partition(dom.sample_uniform(np.random.default_rng(4), 20), dom)
    owner, other, a, b = bisector_edges(part)
    pairs = set(zip(owner.tolist(), other.tolist()))
    expected = {(i, int(j)) for i, nb in enumerate(part.neighbors) for j in nb}
    assert pairs == expected and len(pairs) == owner.size
    # the same segment from both sides, traversed in opposite directions (both cells CCW)
    for k in range(owner.size):
        back = np.flatnonzero((owner == other[k]) & (other == owner[k]))[0]
        np.testing.assert_allclose(a[k], b[back], atol=1e-12)
        np.testing.assert_allclose(b[k], a[back], atol=1e-12)


def test_centroid_jacobian__zero_mass_cell_follows_the_c_equals_p_convention():
    # the coincident generator gets an empty cell, M = 0, C := p
    part = partition([[0.2, 0.2], [0.2, 0.2], [0.8, 0.7]], ConvexPolygon.unit_square())
    J = centroid_jacobian(part)
    np.testing.assert_array_equal(J[1, :, 1, :], np.eye(2))
    assert np.all(J[1, :, [0, 2], :] == 0)


def test_centroid_jacobian__rejects_bad_arguments():
    part = partition([[0.2, 0.2], [0.8, 0.7]], ConvexPolygon.unit_square())
    with pytest.raises(ValueError, match="Partition"):
        centroid_jacobian(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="order"):
        centroid_jacobian(part, order=0)
    with pytest.raises(ValueError, match="subdivisions"):
        centroid_jacobian(part, subdivisions=1.5)
    with pytest.raises(ValueError, match="t must be finite"):
        centroid_jacobian(part, t=float("nan"))


# ------------------------------------------------------------------ tracking laws
def _translating_target():
    """The moving-target set-up of the paper-claims tests: exp(-5 ||q - (-0.5 + 0.1 t, 0)||^2)
    on [-2, 2] x [-1.5, 1.5], 6 agents started at a centroidal configuration of phi(., 0)."""
    dom = ConvexPolygon.box(-2.0, -1.5, 2.0, 1.5)

    def density():
        return MovingTarget.linear((-0.5, 0.0), (0.1, 0.0), k=5.0)

    p0 = lloyd_fixed_point(dom.sample_uniform(np.random.default_rng(0), 6), dom, density())
    return dom, density, p0


@pytest.fixture(scope="module")
def tracking_runs():
    """H_V,2(t) of law (6), the distributed law (1 and 2 terms) and exact tracking over 5
    time units, dt = 0.02, gain k = 1, no saturation."""
    dom, density, p0 = _translating_target()
    out = {}
    for key, ctrl in (
        ("law6", Tracking(k=1.0)),
        ("distributed1", DistributedTracking(k=1.0)),
        ("distributed2", DistributedTracking(k=1.0, terms=2)),
        ("exact", ExactTracking(k=1.0)),
    ):
        env = make_env(
            scenario="moving-target", n_agents=6, domain=dom, density=density(),
            initial_positions=p0, dt=0.02, max_speed=1e4, max_cycles=250,
        )  # fmt: skip
        r = rollout(env, ctrl, seed=0)
        out[key] = r
    return out


def test_exact_tracking__a_centroidal_start_stays_centroidal(tracking_runs):
    r = tracking_runs["exact"]
    h2 = r.cost - r.cost_lower_bound
    assert r.times[-1] == pytest.approx(5.0)
    assert h2[0] < 1e-10
    assert h2.max() < 1e-6  # measured max 1.6e-10 (law (6): 1.6e-3 at t = 5)


def test_distributed_tracking__lies_between_law_6_and_the_exact_law(tracking_runs):
    h2 = {k: r.cost - r.cost_lower_bound for k, r in tracking_runs.items()}
    # measured at t = 5: law (6) 1.64e-3, 1 term 4.7e-4, 2 terms 1.8e-4, exact 3.5e-11
    for late in (slice(50, None), slice(-1, None)):
        m = {k: float(v[late].mean()) for k, v in h2.items()}
        assert m["exact"] < m["distributed2"] < m["distributed1"] < m["law6"]
    assert h2["distributed1"][-1] < 0.5 * h2["law6"][-1]


def test_exact_tracking__static_density_error_decays_as_exp_minus_k_t():
    # with a static density the law gives d/dt (p - C) = -k (p - C): each error vector keeps
    # its direction and shrinks by (1 - k dt) per Euler step, up to O(dt) per unit time
    sc = get_scenario("paper-fig1")
    dom, dens = sc.make_domain(), sc.make_density()
    rng = np.random.default_rng(2)
    star = lloyd_fixed_point(dom.sample_uniform(rng, 8), dom, dens)
    p0 = star + 0.01 * rng.standard_normal(star.shape)
    k, dt = 2.0, 0.005
    env = make_env(
        scenario="paper-fig1",
        n_agents=8,
        initial_positions=p0,
        dt=dt,
        max_speed=1e4,
        max_cycles=100,
    )
    r = rollout(env, ExactTracking(k=k), seed=0)
    e = r.positions - r.centroids  # (T + 1, n, 2)
    scale = np.linalg.norm(e[0], axis=1).max()
    for step in (20, 60, 100):
        np.testing.assert_allclose(e[step], e[0] * (1 - k * dt) ** step, atol=0.02 * scale)
    # the Lloyd law (eq. (4)) at the same gain is off that curve: dC/dP is not small here
    rl = rollout(
        make_env(
            scenario="paper-fig1",
            n_agents=8,
            initial_positions=p0,
            dt=dt,
            max_speed=1e4,
            max_cycles=100,
        ),
        Tracking(k=k),
        seed=0,
    )
    el = rl.positions - rl.centroids
    assert np.abs(el[100] - e[0] * (1 - k * dt) ** 100).max() > 0.1 * scale


def test_tracking_laws__registered_and_bound_through_rollout():
    for name, cls in (
        ("exact_tracking", ExactTracking),
        ("distributed_tracking", DistributedTracking),
    ):
        c = make_controller(name, k=2.0)
        assert isinstance(c, cls) and c.k == 2.0
    env = make_env(scenario="moving-target", n_agents=4, max_cycles=3)
    r = rollout(env, make_controller("exact_tracking"), seed=1)
    assert r.steps == 3 and np.all(np.isfinite(r.positions))


def test_tracking_laws__explicit_world_gives_the_same_actions_as_the_bound_env():
    # the bound law integrates as its env does; the explicit one with the geometry's default
    env = make_env(scenario="moving-target", n_agents=5, integration_tol=1e-6)
    env.reset(seed=3)
    views = env.agent_views()
    bound = ExactTracking()
    bound.bind(env)
    explicit = ExactTracking(domain=env.config.domain, density=env.config.density)
    a, b = bound.act(views), explicit.act(views)
    for agent in views:
        np.testing.assert_array_equal(a[agent], b[agent])


def test_tracking_laws__reject_misuse_with_clear_errors():
    env = make_env(scenario="moving-target", n_agents=4)
    env.reset(seed=0)
    views = env.agent_views()
    with pytest.raises(ValueError, match="not bound"):
        ExactTracking().act(views)
    c = DistributedTracking()
    c.bind(env)
    with pytest.raises(ValueError, match="whole team"):
        c(next(iter(views.values())))
    with pytest.raises(ValueError, match="terms"):
        DistributedTracking(terms=0)
    with pytest.raises(ValueError, match="k must be"):
        ExactTracking(k=-1.0)
    with pytest.raises(ValueError, match="domain"):
        ExactTracking(density=Uniform())
    with pytest.raises(ValueError, match="dynamics"):
        c.act(
            {
                "a": views[env.agents[0]].__class__(
                    **{**vars(views[env.agents[0]]), "dynamics": "unicycle"}
                )
            }
        )


def test_tracking_error_figure__draws_one_curve_per_law(tracking_runs):
    pytest.importorskip(
        "matplotlib", reason="the figures need matplotlib (the train or docs extra)"
    )
    from baselines.plotting import import_pyplot, tracking_error_figure

    fig = tracking_error_figure([("translating target", tracking_runs)], caption="test")
    (ax,) = fig.axes
    assert len(ax.get_lines()) == len(tracking_runs)
    y = ax.get_lines()[-1].get_ydata()  # exact tracking: clipped at 1e-16, never 0 on a log axis
    assert y.min() >= 1e-16 and y.max() < 1e-6
    import_pyplot().close(fig)


def test_centroid_jacobian__sparse_form_is_the_dense_matrix():
    dom = ConvexPolygon.paper_fig1()
    dens = Gaussian((0.35, 0.25), 0.1)
    part = partition(dom.sample_uniform(np.random.default_rng(6), 40), dom, dens)
    dense = centroid_jacobian(part, dens).reshape(80, 80)
    sparse = centroid_jacobian(part, dens, sparse=True)
    assert sparse.shape == (80, 80) and sparse.nnz <= 4 * (40 + sum(map(len, part.neighbors)))
    np.testing.assert_allclose(sparse.toarray(), dense, rtol=0, atol=1e-13 * np.abs(dense).max())


def test_exact_tracking__solves_the_linear_system_and_distributed_truncates_its_series():
    # both laws at one configuration, against the dense formulas
    dom = ConvexPolygon.box(-1, -1, 1, 1)
    dens = MovingTarget.circle((0, 0), 0.5)
    p = dom.sample_uniform(np.random.default_rng(8), 9)
    part = partition(p, dom, dens, 0.4)
    J = centroid_jacobian(part, dens).reshape(18, 18)
    u = (part.centroid_rate - 2.0 * (p - part.centroid)).reshape(18)
    exact = ExactTracking(k=2.0, domain=dom, density=dens).velocities(p, 0.4).reshape(18)
    np.testing.assert_allclose((np.eye(18) - J) @ exact, u, atol=1e-12)
    for terms in (1, 2, 3):
        d = DistributedTracking(k=2.0, terms=terms, domain=dom, density=dens).velocities(p, 0.4)
        want = sum(np.linalg.matrix_power(J, m) @ u for m in range(terms + 1))
        np.testing.assert_allclose(d.reshape(18), want, atol=1e-12)


def test_tracking_laws__an_agent_with_a_zero_mass_cell_holds_still():
    # the cells are the strips split at x = 0.2 and 0.6; phi = max(0, 0.55 - x)^3 vanishes on
    # the third
    from coverage_env.densities import DensityFunction

    dens = DensityFunction(lambda q, t=0.0: np.maximum(0.0, 0.55 - q[:, 0]) ** 3)
    sq = ConvexPolygon.unit_square()
    p = np.array([[0.1, 0.5], [0.3, 0.5], [0.9, 0.5]])
    assert partition(p, sq, dens).mass[2] == 0.0
    for ctrl in (
        ExactTracking(domain=sq, density=dens),
        DistributedTracking(domain=sq, density=dens),
    ):
        v = ctrl.velocities(p, 0.0)
        assert np.all(np.isfinite(v)) and np.all(v[2] == 0.0)
        assert np.abs(v[:2]).max() > 0  # the others still move
