"""Unit tests of the paper's control laws on hand-built agent views."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.controllers import (
    CONTROLLERS,
    Controller,
    DistributedLloyd,
    Gradient,
    Lloyd,
    PCenter,
    RandomController,
    SecondOrderPD,
    Tracking,
    Unicycle,
    ZeroController,
    make_controller,
)
from coverage_env import ConvexPolygon
from coverage_env.views import AgentView

ENV_DEFAULTS = {"scenario": "uniform"}


def make_view(**kw) -> AgentView:
    base = dict(
        agent="agent_0",
        position=np.array([0.2, 0.3]),
        velocity=np.zeros(2),
        heading=0.0,
        cell=np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
        sensing_radius=np.inf,
        mass=1.0,
        centroid=np.array([0.5, 0.5]),
        mass_rate=0.0,
        centroid_rate=np.zeros(2),
        mec_center=np.array([0.5, 0.5]),
        mec_radius=np.sqrt(0.5),
        neighbors=np.zeros((0, 2)),
        t=0.0,
        dt=0.01,
        dynamics="single_integrator",
        action_scale=np.array([100.0, 100.0]),
    )
    for k, v in kw.items():
        base[k] = np.asarray(v, dtype=np.float64) if isinstance(v, (list, tuple)) else v
    return AgentView(**base)


def physical(view: AgentView, action: np.ndarray) -> np.ndarray:
    return np.asarray(action, dtype=np.float64) * view.action_scale


# ----------------------------------------------------------------- Lloyd, eq. (4)
def test_lloyd__command_is_minus_k_times_offset_to_centroid():
    v = make_view()
    a = Lloyd(k=2.0)(v)
    assert a.dtype == np.float32 and a.shape == (2,)
    np.testing.assert_allclose(physical(v, a), -2.0 * (v.position - v.centroid), rtol=1e-6)


def test_lloyd__saturates_along_the_same_direction():
    v = make_view(action_scale=[0.1, 0.1])
    a = Lloyd(k=5.0)(v).astype(np.float64)
    assert np.isclose(np.linalg.norm(a), 1.0, atol=1e-6)
    d = v.centroid - v.position
    np.testing.assert_allclose(a, d / np.linalg.norm(d), atol=1e-6)


def test_lloyd__zero_at_the_centroid():
    v = make_view(position=[0.5, 0.5])
    np.testing.assert_array_equal(Lloyd()(v), np.zeros(2, np.float32))


def test_lloyd__rejects_unsupported_dynamics():
    with pytest.raises(ValueError, match="double_integrator"):
        Lloyd()(make_view(dynamics="double_integrator"))


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, "x", None])
def test_lloyd__rejects_bad_gain(bad):
    with pytest.raises(ValueError, match="k"):
        Lloyd(k=bad)


# ----------------------------------------------------------------- distributed Lloyd
def test_distributed_lloyd__default_gain_gives_the_papers_discrete_step():
    v = make_view(dt=0.05)
    a = DistributedLloyd()(v)
    step = physical(v, a) * v.dt  # displacement in one env step
    d = v.centroid - v.position
    np.testing.assert_allclose(step, d / (1.0 + np.linalg.norm(d)), rtol=1e-6)
    assert np.linalg.norm(step) < 1.0


def test_distributed_lloyd__explicit_gain_scales_the_bounded_law():
    v = make_view(centroid=[10.2, 0.3])  # ||C - p|| = 10
    a = DistributedLloyd(gain=3.0)(v)
    np.testing.assert_allclose(physical(v, a), 3.0 * np.array([10.0, 0.0]) / 11.0, rtol=1e-6)


# ----------------------------------------------------------------- p-center
def test_pcenter__moves_toward_the_mec_center_not_the_centroid():
    v = make_view(centroid=[0.6, 0.6], mec_center=[0.2, 0.9])
    a = PCenter(k=1.5)(v)
    np.testing.assert_allclose(physical(v, a), 1.5 * np.array([0.0, 0.6]), rtol=1e-6)


# ----------------------------------------------------------------- tracking, eq. (6)
def test_tracking__static_density_reduces_to_lloyd():
    v = make_view()
    np.testing.assert_allclose(Tracking(k=1.3)(v), Lloyd(k=1.3)(v), rtol=1e-6)


def test_tracking__feedforward_and_mass_rate_terms():
    v = make_view(mass=2.0, mass_rate=0.5, centroid_rate=[0.1, -0.2])
    a = Tracking(k=1.0)(v)
    expected = np.array([0.1, -0.2]) - (1.0 + 0.25) * (v.position - v.centroid)
    np.testing.assert_allclose(physical(v, a), expected, rtol=1e-6)


def test_tracking__zero_mass_cell_gives_feedforward_only_without_nan():
    v = make_view(mass=0.0, mass_rate=0.3, centroid=[0.2, 0.3], centroid_rate=[0.4, 0.0])
    a = Tracking()(v)
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(physical(v, a), [0.4, 0.0], rtol=1e-6)


# ----------------------------------------------------------------- second-order PD
def test_pd__command_is_the_papers_pd_law():
    v = make_view(dynamics="double_integrator", mass=0.7, velocity=[0.3, -0.1])
    a = SecondOrderPD(k_prop=2.0, k_deriv=0.5)(v)
    expected = -2 * 2.0 * 0.7 * (v.position - v.centroid) - 0.5 * np.array([0.3, -0.1])
    np.testing.assert_allclose(physical(v, a), expected, rtol=1e-6)


def test_pd__rejects_single_integrator():
    with pytest.raises(ValueError, match="single_integrator"):
        SecondOrderPD()(make_view())


# ----------------------------------------------------------------- unicycle
def uni_view(theta, p=(0.0, 0.0), c=(1.0, 0.5), scale=(100.0, 100.0)):
    return make_view(dynamics="unicycle", heading=theta, position=p, centroid=c, action_scale=scale)


@pytest.mark.parametrize("theta", [0.0, 0.4, -1.0, 2.5])
def test_unicycle__matches_the_formula_when_facing_the_centroid(theta):
    v = uni_view(theta, c=(np.cos(theta + 0.3) * 0.5, np.sin(theta + 0.3) * 0.5))
    e = v.position - v.centroid
    h = np.array([np.cos(theta), np.sin(theta)])
    hp = np.array([-np.sin(theta), np.cos(theta)])
    assert h @ e <= 0
    vel, omega = physical(v, Unicycle(k=0.8)(v))
    assert np.isclose(omega, 2 * 0.8 * np.arctan((hp @ e) / (h @ e)), rtol=1e-6)
    assert np.isclose(vel, -0.8 * (h @ e), rtol=1e-6)
    assert vel >= 0  # drives forward toward C


@pytest.mark.parametrize("theta", [0.0, 0.7, -2.0, 3.0])
def test_unicycle__heading_flip_gives_the_same_motion(theta):
    # the state (theta + pi, -v) is the same vehicle motion: omega unchanged, v reversed
    ctrl = Unicycle(k=1.0)
    v1, w1 = physical(uni_view(theta), ctrl(uni_view(theta)))
    v2, w2 = physical(uni_view(theta + np.pi), ctrl(uni_view(theta + np.pi)))
    assert np.isclose(w1, w2, atol=1e-5)
    assert np.isclose(v1, -v2, atol=1e-5)
    # ground velocity v h is identical
    h1 = np.array([np.cos(theta), np.sin(theta)])
    np.testing.assert_allclose(v1 * h1, v2 * -h1, atol=1e-5)


def test_unicycle__facing_away_drives_backwards_with_bounded_turn():
    v = uni_view(np.pi, p=(0.0, 0.0), c=(1.0, 0.1))  # heading points away from C
    vel, omega = physical(v, Unicycle(k=1.0)(v))
    assert vel < 0  # backwards, toward C
    assert abs(omega) <= np.pi * 1.0 + 1e-9


def test_unicycle__perpendicular_heading_turns_at_k_pi():
    v = uni_view(np.pi / 2, p=(0.0, 0.0), c=(1.0, 0.0))
    vel, omega = physical(v, Unicycle(k=1.0)(v))
    assert abs(vel) < 1e-6
    assert np.isclose(abs(omega), np.pi, rtol=1e-6)


def test_unicycle__at_the_centroid_is_zero():
    v = uni_view(0.3, p=(1.0, 0.5), c=(1.0, 0.5))
    np.testing.assert_array_equal(Unicycle()(v), np.zeros(2, np.float32))


@pytest.mark.parametrize("theta0", [0.0, 1.0, 2.0, np.pi, -2.5])
def test_unicycle__closed_loop_distance_to_a_fixed_centroid_decreases(theta0):
    # integrate the unicycle kinematics under the law with a small step
    ctrl, dt = Unicycle(k=1.0), 2e-3
    th, p, c = float(theta0), np.array([0.0, 0.0]), np.array([0.8, -0.4])
    dist = [np.linalg.norm(p - c)]
    for _ in range(7500):
        view = uni_view(th, p=p, c=c, scale=(1e3, 1e3))
        vel, omega = physical(view, ctrl(view))
        p = p + dt * vel * np.array([np.cos(th), np.sin(th)])
        th += dt * omega
        dist.append(np.linalg.norm(p - c))
    dist = np.array(dist)
    assert np.all(np.diff(dist) <= 1e-6)
    assert dist[-1] < 1e-2 * dist[0]


# ----------------------------------------------------------------- random / zero / misc
def test_random__is_reproducible_from_its_own_seed_and_in_bounds():
    v = make_view()
    c1, c2 = RandomController(seed=3), RandomController(seed=3)
    a1 = np.array([c1(v) for _ in range(50)])
    a2 = np.array([c2(v) for _ in range(50)])
    np.testing.assert_array_equal(a1, a2)
    assert a1.dtype == np.float32 and np.all(np.abs(a1) <= 1.0)
    c1.reset()
    np.testing.assert_array_equal(np.array([c1(v) for _ in range(50)]), a1)
    c1.reset(seed=4)
    assert not np.array_equal(np.array([c1(v) for _ in range(50)]), a1)


def test_random__does_not_touch_the_global_rng():
    state = np.random.get_state()[1].copy()  # noqa: NPY002
    RandomController(seed=1)(make_view())
    np.testing.assert_array_equal(np.random.get_state()[1], state)  # noqa: NPY002


def test_zero__gives_zero_for_every_dynamics():
    for dyn in ("single_integrator", "double_integrator", "unicycle"):
        np.testing.assert_array_equal(ZeroController()(make_view(dynamics=dyn)), np.zeros(2))


def test_controller__act_maps_every_agent():
    views = {f"agent_{i}": make_view(agent=f"agent_{i}", position=[0.1 * i, 0.2]) for i in range(3)}
    out = Lloyd().act(views)
    assert list(out) == list(views)
    for k, a in out.items():
        np.testing.assert_allclose(a, Lloyd()(views[k]))


def test_controller__non_finite_view_gives_zero_action_not_nan():
    v = make_view(centroid=[np.nan, 0.5])
    a = Lloyd()(v)
    np.testing.assert_array_equal(a, np.zeros(2, np.float32))


def test_make_controller__builds_every_registered_law_and_rejects_unknown():
    for name in CONTROLLERS:
        c = make_controller(name)
        assert isinstance(c, Controller) and c.name == name
    assert make_controller("lloyd", k=3.0).k == 3.0
    with pytest.raises(ValueError, match="lloid"):
        make_controller("lloid")


# ----------------------------------------------------------------- gradient, eq. (2)
def _square_views(points, t=0.0):
    """Views of agents at ``points`` on the unit square (uniform density), unsaturated."""
    from coverage_env.geometry import partition

    part = partition(points, ConvexPolygon.unit_square())
    return {
        f"agent_{i}": make_view(
            agent=f"agent_{i}",
            position=np.array(p, dtype=float),
            cell=part.cell(i),
            mass=float(part.mass[i]),
            centroid=part.centroid[i],
            t=t,
        )  # fmt: skip
        for i, p in enumerate(points)
    }


def _grad_d4_unit_square(x: float, y: float) -> np.ndarray:
    """dH/dp for H(p) = integral over [0, 1]^2 of ||q - p||^4 dq (one agent, closed form):
    -4 integral of ||u||^2 u, u = q - p; with U_k = integral of u^k over [-x, 1 - x]."""

    def mom(c: float, k: int) -> float:
        return ((1 - c) ** (k + 1) - (-c) ** (k + 1)) / (k + 1)

    gx = -4 * (mom(x, 3) * mom(y, 0) + mom(x, 1) * mom(y, 2))
    gy = -4 * (mom(y, 3) * mom(x, 0) + mom(y, 1) * mom(x, 2))
    return np.array([gx, gy])


def test_gradient__alpha_4_matches_the_closed_form_on_the_unit_square():
    sq = ConvexPolygon.unit_square()
    ctrl = Gradient(k=2.0, alpha=4.0, domain=sq)
    for p in ([0.2, 0.3], [0.5, 0.5], [0.9, 0.15]):
        views = _square_views([p])
        u = physical(views["agent_0"], ctrl.act(views)["agent_0"])
        # p_dot = -(k / (alpha M)) dH/dp with M = 1 (float32 actions: rtol 1e-6)
        np.testing.assert_allclose(u, -(2.0 / 4.0) * _grad_d4_unit_square(*p), rtol=1e-5, atol=1e-7)


def test_gradient__alpha_2_is_the_lloyd_law():
    views = _square_views([[0.2, 0.3], [0.7, 0.6], [0.4, 0.9]])
    g = Gradient(k=1.5, alpha=2.0, domain=ConvexPolygon.unit_square()).act(views)
    lloyd = Lloyd(k=1.5).act(views)
    for a in views:
        np.testing.assert_allclose(g[a], lloyd[a], rtol=1e-6, atol=1e-7)


def test_gradient__alpha_4_descends_H_to_the_2x2_grid_from_a_symmetric_start(make_env):
    # the quarter-turn symmetric start keeps its symmetry; the 2 x 2 grid is then the
    # critical point, with H = 4 * integral over [-a, a]^2 of ||u||^4 = 4 * 8 a^6 * 14 / 45
    from coverage_env.geometry import partition

    p = [(0.1, 0.2)]
    for _ in range(3):
        x, y = p[-1]
        p.append((1 - y, x))
    env = make_env(n_agents=4, initial_positions=np.array(p), max_cycles=200)
    from baselines import rollout

    # near the optimum the scaled gradient of d^4 is (4/3) a^2 = 1/12 of the offset (a = 1/4,
    # against 1 for d^2), so the gain is 12 times Lloyd's default; the slowest mode (the
    # rotation about the centre) decays ~3 % per step: measured H / H* - 1 = 4e-7 at 200
    r = rollout(env, Gradient(k=12.0, alpha=4.0), seed=0)
    sq = ConvexPolygon.unit_square()
    h4 = [partition(x, sq, performance=("power", 4.0)).cost for x in r.positions[::10]]
    assert np.all(np.diff(h4) <= 1e-12)
    a = 0.25
    assert h4[-1] == pytest.approx(4 * 8 * a**6 * 14 / 45, rel=2e-6)
    grid = np.array([[0.25, 0.25], [0.75, 0.25], [0.75, 0.75], [0.25, 0.75]])
    for q in grid:
        assert np.min(np.linalg.norm(r.positions[-1] - q, axis=1)) < 5e-4


def test_gradient__takes_alpha_from_the_bound_env_else_two(make_env):

    env = make_env(n_agents=3)
    c = Gradient()
    c.bind(env)
    expected = getattr(env.config, "performance", None)
    assert c.exponent == (2.0 if expected is None else float(getattr(expected, "alpha", 2.0)))
    assert Gradient(alpha=3).exponent == 3.0
    with pytest.raises(ValueError, match="alpha"):
        Gradient(alpha=0.5)
    with pytest.raises(ValueError, match="not bound"):
        Gradient().act(_square_views([[0.2, 0.3]]))


def test_whole_team_laws_integrate_their_cells_as_the_env_does(make_env):
    # the lpac scenarios integrate with the fixed rule (integration_tol=inf); the tracking laws'
    # own partitions must too (error control on the truncated features took seconds a step)

    env = make_env(scenario="lpac-small", n_agents=4, max_cycles=3)
    env.reset(seed=0)
    ctrl = make_controller("exact_tracking")
    ctrl.bind(env)
    mine = ctrl._partition(np.asarray(env.positions), env.time)
    np.testing.assert_array_equal(mine.mass, env.partition.mass)
    np.testing.assert_array_equal(mine.centroid, env.partition.centroid)
