"""Property-based fuzzing of the coverage env over configurations and action sequences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coverage_env import geometry, voronoi_coverage_v0

SCENARIOS = ["uniform", "paper-fig1", "paper-fig2", "paper-fig3", "line", "moving-target"]

configs = st.fixed_dictionaries(
    {
        "scenario": st.sampled_from(SCENARIOS),
        "n_agents": st.integers(1, 12),
        "dynamics": st.sampled_from(["single_integrator", "double_integrator", "unicycle"]),
        "sensing_radius": st.one_of(
            st.none(), st.just("adaptive"), st.floats(0.05, 3.0, allow_nan=False)
        ),
        "observation": st.sampled_from(["flat", "dict"]),
        "reward": st.sampled_from(["team", "local", "improvement"]),
        "include_mass_centroid": st.booleans(),
        "failure_prob": st.sampled_from([0.0, 0.0, 0.05]),
        "max_speed": st.floats(0.05, 20.0),
        "initial_positions": st.sampled_from(["uniform", "clustered"]),
    }
)
action_values = st.one_of(
    st.floats(-2.0, 2.0), st.sampled_from([-1e6, 1e6, 0.0, 1.0, -1.0, 1e-300])
)


def _area(cell: np.ndarray) -> float:
    x, y = cell[:, 0], cell[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _total_mass(env) -> float:
    """M_total by an independent route: a fixed 8 x 8 lattice of generators, finely
    subdivided quadrature."""
    dom = env.config.domain
    xmin, ymin, xmax, ymax = dom.bounds
    g = np.linspace(0.03, 0.97, 8)
    gx, gy = np.meshgrid(xmin + g * (xmax - xmin), ymin + g * (ymax - ymin))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    pts = pts[dom.contains(pts)]
    part = geometry.partition(pts, dom, env.config.density, env.time, subdivisions=8)
    return float(part.mass.sum())


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    cfg=configs,
    seed=st.integers(0, 2**16),
    actions=st.lists(st.lists(action_values, min_size=24, max_size=24), min_size=1, max_size=12),
)
def test_env_fuzz__outputs_finite_agents_inside_masses_sum(cfg, seed, actions):
    env = voronoi_coverage_v0.parallel_env(max_cycles=50, **cfg)
    obs, infos = env.reset(seed=seed)
    dom = env.config.domain
    total = None
    for row in actions:
        if not env.agents:
            break
        a = np.asarray(row, dtype=np.float64).reshape(12, 2)
        acts = {name: a[i] for i, name in enumerate(env.agents)}
        obs, rew, term, trunc, infos = env.step(acts)
        for name, o in obs.items():
            assert env.observation_space(name).contains(o)
            leaves = o.values() if isinstance(o, dict) else [o]
            assert all(np.isfinite(x).all() for x in leaves)
        assert all(np.isfinite(r) for r in rew.values())
        assert env.state_space.contains(env.state())
        if not env.agents:
            break
        p = env.positions
        assert dom.contains(p, tol=1e-9).all()
        part = env.partition
        if total is None or not env.config.density.is_static:
            total = _total_mass(env)
        # the cells tile Q exactly ...
        areas = [_area(c) for c in part.cells]
        assert sum(areas) == pytest.approx(dom.area, rel=1e-9)
        # ... and their masses add up to M_total: exactly for the uniform density; for the
        # sharp ones the fan quadrature is good to ~1e-2 on cells of typical size (with
        # fewer than 4 agents a cell can be most of Q, seen from a corner: not checked)
        if env.config.density.is_uniform:
            assert part.mass.sum() == pytest.approx(total, rel=1e-9)
        elif len(env.agents) >= 4:
            assert part.mass.sum() == pytest.approx(total, rel=5e-2, abs=1e-12)
        for name in env.agents:
            assert np.isfinite(infos[name]["cost"]) and infos[name]["mass"] >= 0
        views = env.agent_views()
        assert all(np.isfinite(v.centroid).all() and np.isfinite(v.mass) for v in views.values())
