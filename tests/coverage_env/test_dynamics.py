"""Dynamics models: the discrete-time laws, saturation, projection onto Q, batching."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import ConvexPolygon
from coverage_env.dynamics import (
    AgentState,
    DoubleIntegrator,
    SingleIntegrator,
    Unicycle,
    make_dynamics,
    project_onto_domain,
    saturate_norm,
    separate_coincident,
)

SQ = ConvexPolygon.unit_square()
FIG1 = ConvexPolygon.paper_fig1()


def test_single_integrator__moves_by_dt_times_scaled_action():
    dyn = SingleIntegrator(max_speed=2.0)
    s = AgentState.at([[0.5, 0.5], [0.2, 0.3]])
    out = dyn.step(s, np.array([[0.5, 0.0], [0.0, -0.25]]), 0.1, SQ)
    np.testing.assert_allclose(out.positions, [[0.6, 0.5], [0.2, 0.25]], atol=1e-15)
    np.testing.assert_allclose(out.velocities, [[1.0, 0.0], [0.0, -0.5]], atol=1e-12)


def test_single_integrator__saturates_to_unit_norm_after_clipping():
    dyn = SingleIntegrator(max_speed=1.0)
    s = AgentState.at([[0.5, 0.5]])
    # (5, 5) clips to (1, 1), then saturates to norm 1: ||u|| = max_speed exactly
    out = dyn.step(s, np.array([[5.0, 5.0]]), 0.1, SQ)
    step = out.positions[0] - s.positions[0]
    assert np.linalg.norm(step) == pytest.approx(0.1, rel=1e-12)
    np.testing.assert_allclose(step, [0.1 / np.sqrt(2)] * 2, rtol=1e-12)
    # the AgentView convention agrees
    np.testing.assert_allclose(dyn.command(np.array([5.0, 5.0])), [1 / np.sqrt(2)] * 2)


def test_single_integrator__projects_onto_domain():
    dyn = SingleIntegrator(max_speed=10.0)
    s = AgentState.at([[0.9, 0.5]])
    out = dyn.step(s, np.array([[1.0, 0.0]]), 0.1, SQ)
    np.testing.assert_allclose(out.positions, [[1.0, 0.5]])
    np.testing.assert_allclose(out.velocities, [[1.0, 0.0]])  # realised velocity


def test_double_integrator__semi_implicit_euler_and_speed_cap():
    dyn = DoubleIntegrator(max_speed=1.0, max_accel=4.0)
    s = AgentState.at([[0.5, 0.5]], velocities=[[0.5, 0.0]])
    out = dyn.step(s, np.array([[1.0, 0.0]]), 0.1, SQ)
    np.testing.assert_allclose(out.velocities, [[0.9, 0.0]])
    np.testing.assert_allclose(out.positions, [[0.59, 0.5]])
    # keep accelerating: speed stays at the cap
    for _ in range(10):
        out = dyn.step(out, np.array([[0.0, 1.0]]), 0.1, SQ)
        assert np.linalg.norm(out.velocities[0]) <= 1.0 + 1e-12


def test_double_integrator__wall_removes_outward_velocity():
    dyn = DoubleIntegrator(max_speed=1.0, max_accel=1.0)
    s = AgentState.at([[0.99, 0.5]], velocities=[[0.6, 0.6]])
    out = dyn.step(s, np.zeros((1, 2)), 0.1, SQ)
    np.testing.assert_allclose(out.positions, [[1.0, 0.56]], atol=1e-12)
    np.testing.assert_allclose(out.velocities, [[0.0, 0.6]], atol=1e-12)


def test_unicycle__turns_then_moves_along_heading_and_wraps():
    dyn = Unicycle(max_speed=1.0, max_turn_rate=np.pi)
    s = AgentState.at([[0.5, 0.5]], headings=[np.pi - 0.05])
    out = dyn.step(s, np.array([[1.0, 1.0]]), 0.1, SQ)
    h = np.pi - 0.05 + 0.1 * np.pi
    h_wrapped = (h + np.pi) % (2 * np.pi) - np.pi
    assert out.headings[0] == pytest.approx(h_wrapped)
    assert -np.pi <= out.headings[0] < np.pi
    np.testing.assert_allclose(out.positions[0], [0.5 + 0.1 * np.cos(h), 0.5 + 0.1 * np.sin(h)])


def test_unicycle__negative_speed_reverses_and_no_norm_saturation():
    dyn = Unicycle(max_speed=0.5, max_turn_rate=1.0)
    np.testing.assert_allclose(dyn.command(np.array([-3.0, 0.8])), [-0.5, 0.8])
    s = AgentState.at([[0.5, 0.5]])
    out = dyn.step(s, np.array([[-1.0, 0.0]]), 0.2, SQ)
    np.testing.assert_allclose(out.positions, [[0.4, 0.5]])


@pytest.mark.parametrize("kind", ["single_integrator", "double_integrator", "unicycle"])
def test_dynamics__compiled_step_equals_numpy_step(kind):
    rng = np.random.default_rng(3)
    dyn = make_dynamics(kind, max_speed=1.3)
    p = FIG1.sample_uniform(rng, 64)
    s = AgentState.at(p, velocities=rng.normal(size=(64, 2)) * 0.5, headings=rng.uniform(-3, 3, 64))
    a = rng.normal(size=(64, 2)) * 2.0  # many clipped, many projected
    fast = dyn.step(s, a, 0.4, FIG1)
    slow = dyn.step_numpy(s, a, 0.4, FIG1)
    np.testing.assert_allclose(fast.positions, slow.positions, atol=1e-12)
    np.testing.assert_allclose(fast.velocities, slow.velocities, atol=1e-12)
    np.testing.assert_allclose(fast.headings, slow.headings, atol=1e-12)
    assert FIG1.contains(fast.positions, tol=1e-12).all()


@pytest.mark.parametrize("kind", ["single_integrator", "double_integrator", "unicycle"])
def test_dynamics__batched_step_equals_per_env_steps(kind):
    rng = np.random.default_rng(5)
    dyn = make_dynamics(kind)
    p = FIG1.sample_uniform(rng, 3 * 5).reshape(3, 5, 2)
    s = AgentState.at(p, headings=rng.uniform(-3, 3, (3, 5)))
    a = rng.uniform(-2, 2, (3, 5, 2))
    batched = dyn.step(s, a, 0.3, FIG1, min_separation=1e-6)
    for b in range(3):
        one = dyn.step(
            AgentState.at(p[b], headings=s.headings[b]), a[b], 0.3, FIG1, min_separation=1e-6
        )
        np.testing.assert_allclose(batched.positions[b], one.positions, atol=1e-15)
        np.testing.assert_allclose(batched.headings[b], one.headings, atol=1e-15)


def test_separate_coincident__agents_pushed_into_one_corner_stay_apart():
    dyn = SingleIntegrator(max_speed=10.0)
    s = AgentState.at([[0.95, 0.9], [0.9, 0.95], [0.5, 0.5]])
    # both first agents overshoot the corner (1, 1) and would be projected onto it
    out = dyn.step(s, np.array([[1.0, 1.0], [1.0, 1.0], [0.1, 0.0]]), 0.2, SQ, min_separation=1e-6)
    np.testing.assert_allclose(out.positions[:2], s.positions[:2])
    np.testing.assert_allclose(out.velocities[:2], 0.0)
    assert out.positions[2, 0] > 0.5
    d = np.linalg.norm(out.positions[:, None] - out.positions[None], axis=-1)
    assert d[np.triu_indices(3, 1)].min() > 1e-6


def test_separate_coincident__cascade_resolves():
    old = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    new = np.array([[5.0, 5.0], [5.0, 5.0], [0.0, 0.0]])  # 0, 1 collide; 2 lands on old 0
    held = separate_coincident(new, old, 1e-6)
    assert held.all()
    np.testing.assert_array_equal(new, old)


def _separate_by_all_pairs(new, old, sep):
    """Plain numpy twin of the separation rule: rounds over all pairs."""
    new = new.copy()
    held = np.zeros(len(new), dtype=bool)
    for _ in range(len(new)):
        d2 = ((new[:, None] - new[None]) ** 2).sum(-1)
        np.fill_diagonal(d2, np.inf)
        flag = (d2 < sep * sep).any(axis=1) & ~held
        if not flag.any():
            break
        held |= flag
        new[held] = old[held]
    return new, held


@pytest.mark.parametrize("n", [40, 127, 128, 600])
def test_separate_coincident__grid_and_all_pairs_agree(n):
    # clusters of agents landing on a few points (and on the old spots of others), over
    # both the all-pairs kernel (small n) and the bucket grid (n >= 128)
    rng = np.random.default_rng(n)
    old = rng.uniform(0, 1, (n, 2))
    new = old + rng.normal(0, 0.01, (n, 2))
    spots = rng.uniform(0, 1, (5, 2))
    pick = rng.choice(n, n // 4, replace=False)
    new[pick] = spots[rng.integers(0, 5, pick.size)]
    land = rng.choice(n, 10, replace=False)
    new[land[:5]] = old[land[5:]] + 1e-9
    sep = 1e-6
    want_pos, want_held = _separate_by_all_pairs(new, old, sep)
    got = new.copy()
    held = separate_coincident(got, old, sep)
    np.testing.assert_array_equal(held, want_held)
    np.testing.assert_array_equal(got, want_pos)
    assert held.sum() >= 2  # collisions happened, and were resolved:
    d2 = ((got[:, None] - got[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    assert d2.min() >= sep * sep


def test_separate_coincident__grid_handles_collinear_and_one_point():
    # a degenerate bounding box (all on one line, then all on one spot)
    n = 300
    old = np.column_stack([np.linspace(0, 1, n), np.zeros(n)])
    new = old.copy()
    new[::3] = new[1::3]  # every third lands on its neighbour
    want_pos, want_held = _separate_by_all_pairs(new, old, 1e-6)
    got = new.copy()
    held = separate_coincident(got, old, 1e-6)
    np.testing.assert_array_equal(held, want_held)
    np.testing.assert_array_equal(got, want_pos)
    same = np.tile([[0.5, 0.5]], (n, 1))
    got = same.copy()
    held = separate_coincident(got, old, 1e-6)
    assert held.all()
    np.testing.assert_array_equal(got, old)


def test_project_onto_domain__matches_domain_project():
    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, (200, 2))
    p, moved = project_onto_domain(FIG1, q)
    np.testing.assert_allclose(p, FIG1.project(q), atol=1e-12)
    np.testing.assert_array_equal(moved, ~FIG1.contains(q, tol=0.0))


def test_saturate_norm__only_long_rows_change():
    u = np.array([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    np.testing.assert_allclose(saturate_norm(u), [[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"kind": "rocket"},
        {"kind": "single_integrator", "max_speed": 0.0},
        {"kind": "single_integrator", "max_speed": float("nan")},
        {"kind": "double_integrator", "max_accel": -1.0},
        {"kind": "unicycle", "max_turn_rate": float("inf")},
    ],
)
def test_make_dynamics__bad_arguments_raise(kwargs):
    kind = kwargs.pop("kind")
    with pytest.raises(ValueError):
        make_dynamics(kind, **kwargs)


def test_dynamics__declare_action_size_and_scale():
    assert SingleIntegrator(2.0).action_size == 2
    np.testing.assert_array_equal(SingleIntegrator(2.0).action_scale, [2.0, 2.0])
    np.testing.assert_array_equal(DoubleIntegrator(1.0).action_scale, [2.0, 2.0])
    np.testing.assert_array_equal(Unicycle(1.5, 0.5).action_scale, [1.5, 0.5])
