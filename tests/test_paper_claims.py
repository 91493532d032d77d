"""The paper's claims, checked numerically in the real env with the scripted baselines.

Each test names the claim (section / lemma of Cortes, Martinez, Karatas and Bullo) and its
tolerance; tolerances come from the discretisation (forward Euler with step dt) and the
quadrature of the geometry engine, and are stated where they are used.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines import (
    DistributedLloyd,
    Lloyd,
    PCenter,
    SecondOrderPD,
    Tracking,
    Unicycle,
    lloyd_fixed_point,
    optimal_cost,
    rollout,
)
from coverage_env import ConvexPolygon, voronoi_coverage_v0
from coverage_env.densities import MovingTarget
from coverage_env.geometry import partition

make_env = voronoi_coverage_v0.parallel_env


# ------------------------------------------------------------------ Section 3, Lemma 3.1
@pytest.fixture(scope="module", params=[1.0, 2.5])
def lloyd_flow(request):
    """Eq. (4) without saturation (max_speed huge) and a small step, from the clustered
    start of Figure 1."""
    k = request.param
    env = make_env(scenario="paper-fig1", n_agents=8, dt=0.002, max_speed=1e4, max_cycles=600)
    return k, rollout(env, Lloyd(k=k), seed=0)


def test_lemma_3_1__cost_is_non_increasing_under_eq4(lloyd_flow):
    _, r = lloyd_flow
    assert np.all(np.diff(r.cost) <= 1e-12 * r.cost[0])
    assert r.final_cost < 0.3 * r.cost[0]  # t = 1.2: most of the initial cost is gone


def test_lemma_3_1__dH_dt_equals_minus_2k_H2(lloyd_flow):
    # the identity of the proof: d/dt H_V = -2k sum M_i ||p_i - C_i||^2 = -2k H_V,2;
    # 3 % covers the Euler step and the quadrature error at the stretched initial cells
    k, r = lloyd_flow
    h2 = r.cost - r.cost_lower_bound
    rate = -np.diff(r.cost) / r.dt / (0.5 * (h2[1:] + h2[:-1]))
    early = r.times[1:] <= 0.5
    np.testing.assert_allclose(rate[early], 2 * k, rtol=0.03)


def test_lemma_3_1__H2_decays_at_rate_2k_over_the_early_phase(lloyd_flow):
    # fitted exponential rate of H_V,2 on t in [0, 0.5 / k] (the first ~60 % decay of H_V,2)
    k, r = lloyd_flow
    h2 = r.cost - r.cost_lower_bound
    m = r.times <= 0.5 / k
    slope = np.polyfit(r.times[m], np.log(h2[m]), 1)[0]
    assert -slope == pytest.approx(2 * k, rel=0.05)


def test_lloyd__unit_square_n4_symmetric_start_reaches_the_2x2_grid():
    # a start invariant under the quarter turn (x, y) -> (1 - y, x) keeps that symmetry
    p = [(0.1, 0.2)]
    for _ in range(3):
        x, y = p[-1]
        p.append((1 - y, x))
    env = make_env(scenario="uniform", n_agents=4, initial_positions=np.array(p), max_cycles=300)
    r = rollout(env, Lloyd(), seed=0)
    assert r.final_cost == pytest.approx(1 / 24, rel=1e-6)
    grid = np.array([[0.25, 0.25], [0.75, 0.25], [0.75, 0.75], [0.25, 0.75]])
    final = r.positions[-1]
    for q in grid:
        assert np.min(np.linalg.norm(final - q, axis=1)) < 1e-4


# ------------------------------------------------------------------ Section 3, p-center
@pytest.mark.parametrize("scenario", ["paper-fig1", "uniform"])
def test_pcenter__lowers_the_covering_radius(scenario):
    env = make_env(scenario=scenario, n_agents=8, max_cycles=150)
    r = rollout(env, PCenter(), seed=0)
    lloyd = rollout(make_env(scenario=scenario, n_agents=8, max_cycles=150), Lloyd(), seed=0)
    assert r.covering_radius[-1] < 0.5 * r.covering_radius[0]
    # it optimises the worst case, so it ends with a smaller radius than Lloyd
    assert r.covering_radius[-1] < lloyd.covering_radius[-1]
    # and its agents end at the centres of their cells' minimum enclosing circles
    env2 = make_env(scenario=scenario, n_agents=8, max_cycles=150)
    rollout(env2, PCenter(), seed=0, max_steps=149)
    for v in env2.agent_views().values():
        assert np.linalg.norm(v.position - v.mec_center) < 0.02 * env2.config.domain.diameter


# ------------------------------------------------------------------ Section 4
def test_distributed_lloyd__growing_radius_gives_the_exact_cell_trajectory():
    kw = dict(scenario="paper-fig1", n_agents=8, max_cycles=60)
    exact = rollout(make_env(**kw), DistributedLloyd(), seed=1)
    grown = rollout(make_env(sensing_radius="adaptive", **kw), DistributedLloyd(), seed=1)
    np.testing.assert_allclose(grown.positions, exact.positions, rtol=0, atol=1e-12)
    # a fixed radius too small to see all Voronoi neighbours does change the trajectory
    short = rollout(make_env(sensing_radius=0.25, **kw), DistributedLloyd(), seed=1)
    assert np.max(np.abs(short.positions - exact.positions)) > 1e-3


def test_distributed_lloyd__converges_with_bounded_steps():
    env = make_env(scenario="paper-fig1", n_agents=8, max_cycles=120, sensing_radius="adaptive")
    r = rollout(env, DistributedLloyd(), seed=2)
    steps = np.linalg.norm(np.diff(r.positions, axis=0), axis=-1)
    assert np.all(steps <= env.config.dynamics.max_speed * env.config.dt + 1e-12)
    assert np.all(np.diff(r.cost) <= 1e-9)
    assert r.centroid_distance[-1].max() < 1e-3 * env.config.domain.diameter


# ------------------------------------------------------------------ Section 5, formations
def test_formation__phi1_line_agents_end_near_the_line():
    # phi_1 = exp(-50 (x - y)^2): the perpendicular spread of the density is
    # sigma = 1 / sqrt(200) ~ 0.07; agents end within 0.1 of the line (mean within 0.05)
    for seed in (0, 1):
        env = make_env(scenario="line")
        r = rollout(env, Lloyd(), seed=seed)
        d = env.config.density
        p = r.positions[-1]
        dist = np.abs(d.a * p[:, 0] + d.b * p[:, 1] + d.c) / np.hypot(d.a, d.b)
        assert dist.max() < 0.1 and dist.mean() < 0.05
        assert r.centroid_distance[-1].max() < 1e-3


def _ellipse_radius(env, p):
    d = env.config.density
    return np.sqrt((d.a * (p[:, 0] - d.xc) ** 2 + d.b * (p[:, 1] - d.yc) ** 2) / d.r2)


def test_formation__phi2_ring_agents_end_on_the_ellipse():
    # Figure 2 (k=500): all 16 agents within 2 % of the ellipse a x^2 + b y^2 = r^2
    # (normalised radius sqrt((a x^2 + b y^2) / r^2) in [0.98, 1.02]; measured ~0.992)
    env = make_env(scenario="paper-fig2")
    r = rollout(env, Lloyd(), seed=0)
    rho = _ellipse_radius(env, r.positions[-1])
    assert np.all(np.abs(rho - 1.0) < 0.02)
    # spread around the ring: the angular gaps are all well below a quarter turn
    p = r.positions[-1]
    ang = np.sort(np.arctan2(p[:, 1], p[:, 0]))
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    assert gaps.max() < np.pi / 4


def test_formation__phi3_disk_agents_end_inside_the_elliptic_disk():
    # Figure 3: every agent inside a x^2 + b y^2 <= r^2 and spread over it (not all on the
    # rim: some agents in the inner 60 % of the radius)
    env = make_env(scenario="paper-fig3")
    r = rollout(env, Lloyd(), seed=0)
    rho = _ellipse_radius(env, r.positions[-1])
    assert np.all(rho < 1.0)
    assert np.any(rho < 0.6)
    assert r.centroid_distance[-1].max() < 2e-3


# ------------------------------------------------------------------ Section 5, tracking
def test_tracking__feedforward_follows_a_translating_gaussian_better_than_lloyd():
    # target exp(-5 ||q - (-0.5 + 0.1 t, 0)||^2) on [-2, 2] x [-1.5, 1.5]; agents start at
    # a centroidal configuration of phi(., 0) (the paper: "if starting from one such
    # tessellation ..."), gain k = 1 for both laws.
    dom = ConvexPolygon.box(-2.0, -1.5, 2.0, 1.5)

    def density():
        return MovingTarget.linear((-0.5, 0.0), (0.1, 0.0), k=5.0)

    p0 = lloyd_fixed_point(dom.sample_uniform(np.random.default_rng(0), 6), dom, density())
    res = {}
    for ctrl in (Tracking(k=1.0), Lloyd(k=1.0)):
        env = make_env(
            scenario="moving-target",
            n_agents=6,
            domain=dom,
            density=density(),
            initial_positions=p0,
            max_cycles=100,
        )
        r = rollout(env, ctrl, seed=0)
        h2 = r.cost - r.cost_lower_bound  # sum_i M_i ||p_i - C_i||^2
        wdist = np.sum(r.masses * r.centroid_distance, axis=1) / np.sum(r.masses, axis=1)
        res[ctrl.name] = (h2.mean(), wdist.mean())
    (h2_t, w_t), (h2_l, w_l) = res["tracking"], res["lloyd"]
    # measured: H_V,2 1.5e-3 vs 3.3e-3, mass-weighted distance 0.043 vs 0.066 (D = 5)
    assert h2_t < 0.6 * h2_l
    assert w_t < 0.75 * w_l
    assert w_t < 0.01 * dom.diameter


# ------------------------------------------------------------------ Section 6, dynamics
def test_second_order_pd__energy_is_non_increasing_and_ends_centroidal():
    # E = k_prop H_V + 1/2 sum ||p_dot||^2 with a small step and no saturation
    kp, kd = 5.0, 2.0
    env = make_env(
        scenario="uniform",
        n_agents=6,
        dynamics="double_integrator",
        dt=0.01,
        max_speed=100.0,
        max_accel=1e4,
        max_cycles=2000,
    )
    r = rollout(env, SecondOrderPD(kp, kd), seed=0, max_steps=1200)
    energy = kp * r.cost + 0.5 * np.sum(r.velocities**2, axis=(1, 2))
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])
    assert energy[-1] < 0.7 * energy[0]
    assert r.centroid_distance[-1].max() < 5e-3
    assert np.abs(r.velocities[-1]).max() < 5e-3
    # centroidal: H_V = H_V,1 at the end
    assert r.final_cost == pytest.approx(r.cost_lower_bound[-1], rel=1e-3)


def test_unicycle__every_agent_reaches_its_centroid():
    env = make_env(scenario="paper-fig1", n_agents=6, dynamics="unicycle")
    r = rollout(env, Unicycle(), seed=0)
    d = r.centroid_distance
    tol = 2e-3 * env.config.domain.diameter
    assert np.all(d[-1] < tol)
    # for every agent the distance to its centroid ends far below where it started or tol
    assert np.all(d[-1] <= np.maximum(0.05 * d[0], tol))
    assert np.all(np.diff(r.cost[100:]) <= 1e-9)  # after the transient, H_V decreases


def test_unicycle__distance_to_centroid_decreases_for_a_single_vehicle():
    # one vehicle, fixed cell = Q: C is constant, so ||p - C|| must decrease monotonically
    env = make_env(scenario="paper-fig1", n_agents=1, dynamics="unicycle", dt=0.01, max_cycles=800)
    r = rollout(env, Unicycle(k=1.0), seed=3)
    d = r.centroid_distance[:, 0]
    assert np.all(np.diff(d) <= 1e-12)
    assert d[-1] < 0.05 * d[0]


# ------------------------------------------------------------------ Section 4, failures
def test_failures__lloyd_reconverges_and_the_survivors_cover_q():
    env = make_env(
        scenario="paper-fig1",
        n_agents=8,
        max_cycles=250,
        failure_schedule={80: ["agent_0", "agent_3", "agent_5"]},
    )
    r = rollout(env, Lloyd(), seed=0)
    assert r.alive[-1].sum() == 5
    assert r.cost[80] > r.cost[79]  # losing sensors raises the cost ...
    assert np.all(np.diff(r.cost[80:]) <= 1e-9)  # ... then Lloyd lowers it again
    assert r.centroid_distance[-1].max() < 1e-3 * env.config.domain.diameter
    c = env.config
    total = partition(c.domain.centroid[None], c.domain, c.density, subdivisions=8).mass.sum()
    assert r.masses[-1].sum() == pytest.approx(total, rel=1e-4)  # the 5 cells tile Q
    h5 = optimal_cost(c.domain, c.density, 5, n_starts=4).cost
    assert r.final_cost <= 1.05 * h5  # a centroidal configuration of the 5 survivors


def test_tracking__after_a_transient_from_a_uniform_start_the_lag_is_smaller_than_lloyds():
    # same target, agents start uniformly in Q; compare H_V,2 averaged over t in [5, 10]
    dom = ConvexPolygon.box(-2.0, -1.5, 2.0, 1.5)
    h2 = {}
    for ctrl in (Tracking(k=1.0), Lloyd(k=1.0)):
        env = make_env(
            scenario="moving-target",
            n_agents=6,
            domain=dom,
            density=MovingTarget.linear((-0.5, 0.0), (0.1, 0.0), k=5.0),
            initial_positions="uniform",
            max_cycles=100,
        )
        r = rollout(env, ctrl, seed=0)
        h2[ctrl.name] = float(np.mean((r.cost - r.cost_lower_bound)[50:]))
    # measured ratio 0.42 for seed 0 (0.41 to 0.73 over seeds 0-3)
    assert h2["tracking"] < 0.75 * h2["lloyd"]
