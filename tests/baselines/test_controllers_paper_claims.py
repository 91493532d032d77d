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
from coverage_env.densities import Gaussian, GaussianMixture, MovingTarget
from coverage_env.geometry import partition
from coverage_env.geometry.cost import cost_of_partition

ENV_DEFAULTS: dict = {}  # make_env(**kw) builds parallel_env(**kw)


# ------------------------------------------------------------------ Section 3, Lemma 3.1
@pytest.fixture(scope="module", params=[1.0, 2.5])
def lloyd_flow(request):
    """Eq. (4) without saturation (max_speed huge) and a small step, from the clustered
    start of Figure 1."""
    k = request.param
    env = voronoi_coverage_v0.parallel_env(
        scenario="paper-fig1", n_agents=8, dt=0.002, max_speed=1e4, max_cycles=600
    )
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


def test_lloyd__unit_square_n4_symmetric_start_reaches_the_2x2_grid(make_env):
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
def test_pcenter__lowers_the_covering_radius(scenario, make_env):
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
def test_distributed_lloyd__growing_radius_gives_the_exact_cell_trajectory(make_env):
    kw = dict(scenario="paper-fig1", n_agents=8, max_cycles=60)
    exact = rollout(make_env(**kw), DistributedLloyd(), seed=1)
    grown = rollout(make_env(sensing_radius="adaptive", **kw), DistributedLloyd(), seed=1)
    np.testing.assert_allclose(grown.positions, exact.positions, rtol=0, atol=1e-12)
    # a fixed radius too small to see all Voronoi neighbours does change the trajectory
    short = rollout(make_env(sensing_radius=0.25, **kw), DistributedLloyd(), seed=1)
    assert np.max(np.abs(short.positions - exact.positions)) > 1e-3


def test_distributed_lloyd__converges_with_bounded_steps(make_env):
    env = make_env(scenario="paper-fig1", n_agents=8, max_cycles=120, sensing_radius="adaptive")
    r = rollout(env, DistributedLloyd(), seed=2)
    steps = np.linalg.norm(np.diff(r.positions, axis=0), axis=-1)
    assert np.all(steps <= env.config.dynamics.max_speed * env.config.dt + 1e-12)
    assert np.all(np.diff(r.cost) <= 1e-9)
    assert r.centroid_distance[-1].max() < 1e-3 * env.config.domain.diameter


# ------------------------------------------------------------------ Section 5, formations
def test_formation__phi1_line_agents_end_near_the_line(make_env):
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


def test_formation__phi2_ring_agents_end_on_the_ellipse(make_env):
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


@pytest.mark.slow
def test_formation__phi3_disk_agents_end_inside_the_elliptic_disk(make_env):
    # Figure 3: every agent inside a x^2 + b y^2 <= r^2 and spread over it (not all on the
    # rim: some agents in the inner 60 % of the radius)
    env = make_env(scenario="paper-fig3")
    r = rollout(env, Lloyd(), seed=0)
    rho = _ellipse_radius(env, r.positions[-1])
    assert np.all(rho < 1.0)
    assert np.any(rho < 0.6)
    assert r.centroid_distance[-1].max() < 2e-3


# ------------------------------------------------------------------ Section 5, tracking
def test_tracking__feedforward_follows_a_translating_gaussian_better_than_lloyd(make_env):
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
def test_second_order_pd__energy_is_non_increasing_and_ends_centroidal(make_env):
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


def test_unicycle__every_agent_reaches_its_centroid(make_env):
    env = make_env(scenario="paper-fig1", n_agents=6, dynamics="unicycle")
    r = rollout(env, Unicycle(), seed=0)
    d = r.centroid_distance
    tol = 2e-3 * env.config.domain.diameter
    assert np.all(d[-1] < tol)
    # for every agent the distance to its centroid ends far below where it started or tol
    assert np.all(d[-1] <= np.maximum(0.05 * d[0], tol))
    assert np.all(np.diff(r.cost[100:]) <= 1e-9)  # after the transient, H_V decreases


def test_unicycle__distance_to_centroid_decreases_for_a_single_vehicle(make_env):
    # one vehicle, fixed cell = Q: C is constant, so ||p - C|| must decrease monotonically
    env = make_env(scenario="paper-fig1", n_agents=1, dynamics="unicycle", dt=0.01, max_cycles=800)
    r = rollout(env, Unicycle(k=1.0), seed=3)
    d = r.centroid_distance[:, 0]
    assert np.all(np.diff(d) <= 1e-12)
    assert d[-1] < 0.05 * d[0]


# ------------------------------------------------------------------ Section 4, failures
def test_failures__lloyd_reconverges_and_the_survivors_cover_q(make_env):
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


def test_tracking__after_a_transient_from_a_uniform_start_the_lag_is_smaller_than_lloyds(make_env):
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


# ------------------------------------------------------------------ Section 3, Voronoi claims
@pytest.mark.parametrize("domain", [ConvexPolygon.unit_square(), ConvexPolygon.paper_fig1()])
def test_voronoi__the_nearest_agent_is_always_a_voronoi_neighbour(domain):
    # the midpoint of p_i and its nearest p_j is closer to both than to any other agent, and
    # lies in Q (convex), so V_i and V_j share an edge through it
    rng = np.random.default_rng(11)
    checked = 0
    for n in (2, 3, 5, 20, 100, 400):
        for _ in range(5):
            p = domain.sample_uniform(rng, n)
            if n >= 20:  # also tightly clustered agents, where cells are long and thin
                p[: n // 2] = domain.centroid + 0.01 * (p[: n // 2] - domain.centroid)
            part = partition(p, domain, compute_mec=False, compute_rates=False)
            d = np.linalg.norm(p[:, None] - p[None], axis=2)
            np.fill_diagonal(d, np.inf)
            nearest = np.argmin(d, axis=1)
            for i, nb in enumerate(part.neighbors):
                assert nearest[i] in nb, (n, i)
            checked += n
    assert checked > 2500


def _interior_mean_degree(n: int, seed: int) -> tuple[float, float]:
    sq = ConvexPolygon.unit_square()
    p = sq.sample_uniform(np.random.default_rng(seed), n)
    part = partition(p, sq, compute_mec=False, compute_rates=False)
    deg = np.diff(part.neighbor_offsets)
    v = part.vertices
    on_boundary = ((np.abs(v) < 1e-12) | (np.abs(v - 1.0) < 1e-12)).any(axis=1)
    touches = np.add.reduceat(on_boundary.astype(np.int64), part.offsets[:-1]) > 0
    return float(deg[~touches].mean()), float(deg.mean())


def test_voronoi__the_average_number_of_neighbours_tends_to_six():
    # Euler's formula: the Delaunay graph of n points has 3 n - 3 - h edges, so the mean
    # degree is 6 - (6 + 2 h) / n -> 6; cells touching the boundary of Q lose neighbours
    interior, overall = zip(*(_interior_mean_degree(n, seed=0) for n in (100, 1000, 10000)))
    # measured: interior 5.86, 5.97, 5.986; all cells 5.34, 5.76, 5.93
    assert interior[0] < interior[1] < interior[2] < 6.0
    assert abs(interior[2] - 6.0) < 0.03
    assert overall[0] < overall[1] < overall[2] < interior[2]
    # the boundary deficit 6 - mean shrinks like the share of boundary cells, ~ n^(-1/2)
    gaps = 6.0 - np.array(overall)
    assert gaps[2] < 0.5 * gaps[1] < 0.25 * gaps[0]


def test_lloyd__bimodal_density_has_distinct_local_minima_reached_from_different_starts():
    # two peaks of weights 1 and 0.7 and three agents: two on either peak are both centroidal
    dom = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)
    dens = GaussianMixture([[-0.5, -0.5], [0.5, 0.5]], 0.05, [1.0, 0.7])
    starts = {
        "two on the heavy peak": np.array([[-0.6, -0.5], [-0.4, -0.5], [0.5, 0.5]]),
        "two on the light peak": np.array([[-0.5, -0.5], [0.4, 0.5], [0.6, 0.5]]),
    }
    minima = {}
    for name, p0 in starts.items():
        x = lloyd_fixed_point(p0, dom, dens, tol=1e-10, max_iter=2000)
        part = partition(x, dom, dens)
        assert np.abs(part.centroid - x).max() < 1e-8  # centroidal
        # a strict local minimum: the Hessian of H_V (finite differences of eq. (2)) is
        # positive definite
        h = 1e-6
        H = np.zeros((6, 6))
        for k in range(6):
            up, down = x.copy(), x.copy()
            up.flat[k] += h
            down.flat[k] -= h
            H[:, k] = (
                partition(up, dom, dens).gradient - partition(down, dom, dens).gradient
            ).ravel() / (2 * h)
        eig = np.linalg.eigvalsh(0.5 * (H + H.T))
        assert eig.min() > 1e-3 * eig.max(), eig
        minima[name] = (x, part.cost)
    (xa, ha), (xb, hb) = minima.values()
    heavy = np.array([-0.5, -0.5])
    assert np.sum(np.linalg.norm(xa - heavy, axis=1) < 0.4) == 2
    assert np.sum(np.linalg.norm(xb - heavy, axis=1) < 0.4) == 1
    # measured H_V 0.03886 and 0.04158: the second is a local, not a global, minimum
    assert hb > 1.05 * ha


def _power_cells(p: np.ndarray, w: np.ndarray, domain: ConvexPolygon) -> list[np.ndarray]:
    """Cells {q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j}: Q clipped by half-planes (a
    convex partition of Q other than the Voronoi one for w != 0; cells may be empty)."""
    cells = []
    for i in range(p.shape[0]):
        poly = np.array(domain.vertices, dtype=np.float64)
        for j in range(p.shape[0]):
            if j == i or poly.shape[0] == 0:
                continue
            a = 2.0 * (p[j] - p[i])  # keep a . q <= b
            b = p[j] @ p[j] - p[i] @ p[i] + w[i] - w[j]
            g = poly @ a - b
            out = []
            for k in range(poly.shape[0]):
                u, v, gu, gv = (
                    poly[k],
                    poly[(k + 1) % poly.shape[0]],
                    g[k],
                    g[(k + 1) % poly.shape[0]],
                )
                if gu <= 0:
                    out.append(u)
                if (gu < 0 < gv) or (gv < 0 < gu):
                    out.append(u + (v - u) * gu / (gu - gv))
            poly = np.array(out) if len(out) >= 3 else np.zeros((0, 2))
        cells.append(poly)
    return cells


@pytest.mark.parametrize(
    "density", [None, Gaussian((0.35, 0.25), 0.1)], ids=["uniform", "gaussian"]
)
def test_voronoi__minimises_H_over_partitions_at_fixed_positions(density):
    # H(P, W) >= H(P, V(P)) for every partition W; the Voronoi partition is stationary, so a
    # perturbation of size eps of its edges raises H by O(eps^2)
    dom = ConvexPolygon.paper_fig1()
    rng = np.random.default_rng(5)
    p = dom.sample_uniform(rng, 10)
    s = 2  # the same quadrature for every partition (see test_cost_of_partition)
    h_v = cost_of_partition(p, partition(p, dom, density).cells, dom, density, subdivisions=s)
    fixed = partition(p, dom, density, subdivisions=s, tol=float("inf"))  # that rule, unrefined
    assert h_v == pytest.approx(fixed.cost, rel=1e-12)
    scale = dom.diameter
    for trial in range(8):
        # W = V(P') for moved generators P', and power partitions of P with random weights
        dp = rng.standard_normal(p.shape)
        dw = rng.standard_normal(p.shape[0])
        gaps = []
        for eps in (0.01, 0.005):
            moved = dom.project(p + eps * scale * dp)
            w_moved = partition(moved, dom, compute_mec=False, compute_rates=False).cells
            w_power = _power_cells(p, 0.2 * eps * scale**2 * dw, dom)
            g = [
                cost_of_partition(p, w, dom, density, subdivisions=s) - h_v
                for w in (w_moved, w_power)
            ]
            gaps.append(g)
        gaps = np.array(gaps)  # (eps, kind)
        assert np.all(gaps > 1e-12 * h_v), (trial, gaps)
        # halving eps divides the excess by about 4 (second order): the Voronoi partition is
        # the stationary point, not just a better one
        np.testing.assert_allclose(gaps[0] / gaps[1], 4.0, rtol=0.15)  # measured 3.95 .. 4.22
    # and a partition far from it: the agents' cells handed round by one
    far = partition(p, dom, compute_mec=False, compute_rates=False).cells
    assert cost_of_partition(p, far[1:] + far[:1], dom, density, subdivisions=s) > 2 * h_v
