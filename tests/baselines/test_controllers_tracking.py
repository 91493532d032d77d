"""The tracking laws built on the centroid Jacobian dC/dP (exact and distributed), against
the error dynamics they are designed for (dC/dP itself: tests/coverage_env/geometry/
test_jacobian.py)."""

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
from coverage_env.densities import MovingTarget, Uniform
from coverage_env.geometry import partition
from coverage_env.geometry.jacobian import centroid_jacobian
from coverage_env.scenarios import get_scenario

ENV_DEFAULTS: dict = {}  # make_env(**kw) builds parallel_env(**kw)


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
        env = voronoi_coverage_v0.parallel_env(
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


def test_exact_tracking__static_density_error_decays_as_exp_minus_k_t(make_env):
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


def test_tracking_laws__registered_and_bound_through_rollout(make_env):
    for name, cls in (
        ("exact_tracking", ExactTracking),
        ("distributed_tracking", DistributedTracking),
    ):
        c = make_controller(name, k=2.0)
        assert isinstance(c, cls) and c.k == 2.0
    env = make_env(scenario="moving-target", n_agents=4, max_cycles=3)
    r = rollout(env, make_controller("exact_tracking"), seed=1)
    assert r.steps == 3 and np.all(np.isfinite(r.positions))


def test_tracking_laws__explicit_world_gives_the_same_actions_as_the_bound_env(make_env):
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


def test_tracking_laws__reject_misuse_with_clear_errors(make_env):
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
