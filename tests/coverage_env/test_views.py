"""Agent views under limited sensing: integrals and enclosing circles are deferred until
read, and then equal to a direct computation over the sensed cells."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from coverage_env import geometry, voronoi_coverage_v0
from coverage_env.views import AgentView


def _env(**kw):
    env = voronoi_coverage_v0.parallel_env(
        scenario="paper-fig1", n_agents=9, sensing_radius=0.8, max_cycles=10, **kw
    )
    env.reset(seed=4)
    u = np.random.default_rng(4).uniform(-1, 1, (len(env.agents), 2)).astype(np.float32)
    env.step(dict(zip(env.agents, u)))
    return env


def _direct(env):
    cfg = env.config
    p = env.positions
    v, o, r = geometry.sensed_cells(p, cfg.domain, cfg.sensing_radius)
    mass, cen, _, _, _ = geometry.cell_integrals(
        v, o, p, cfg.density, env.time, cfg.subdivisions, **cfg.tol_kwargs
    )
    return v, o, r, mass, cen


def test_views__deferred_fields_equal_a_direct_computation():
    env = _env()
    views = env.agent_views()
    v, o, r, mass, cen = _direct(env)
    for i, a in enumerate(env.agents):
        view = views[a]
        assert isinstance(view, AgentView)
        np.testing.assert_array_equal(view.cell, v[o[i] : o[i + 1]])
        assert view.sensing_radius == r[i]
        assert view.mass == pytest.approx(mass[i], rel=1e-12)  # the same computation
        np.testing.assert_allclose(view.centroid, cen[i], rtol=1e-12, atol=1e-15)
        c, rad = geometry.minimum_enclosing_circle(view.cell)
        np.testing.assert_allclose(view.mec_center, c, atol=1e-12)
        assert view.mec_radius == pytest.approx(rad, rel=1e-12)
        assert view.mass_rate == 0.0 and not view.centroid_rate.any()  # static density


def test_views__integrals_run_once_and_only_when_read(monkeypatch):
    env = _env()
    calls = []
    real = geometry.cell_integrals
    monkeypatch.setattr(
        geometry, "cell_integrals", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    views = list(env.agent_views().values())
    _ = [v.cell for v in views], [v.position for v in views]
    assert calls == []  # cells and positions only: no density integral
    masses = [v.mass for v in views]
    _ = [v.centroid for v in views]
    assert len(calls) == 1 and all(np.isfinite(masses))


def test_views__deferred_views_copy_pickle_replace_and_never_alias():
    env = _env()
    view = env.agent_views()["agent_2"]
    for other in (copy.deepcopy(view), pickle.loads(pickle.dumps(view))):
        assert other.mass == view.mass
        np.testing.assert_array_equal(other.centroid, view.centroid)
    moved = dataclasses.replace(view, position=view.position + 0.01)
    assert moved.mass == view.mass and moved.position[0] == view.position[0] + 0.01
    view.centroid[0] += 1.0  # a view's arrays are its own
    fresh = _direct(env)[4][2]
    assert env.agent_views()["agent_2"].centroid[0] == view.centroid[0]  # cached per step
    env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
    np.testing.assert_allclose(env.agent_views()["agent_2"].centroid, fresh, rtol=1e-12)
    with pytest.raises(AttributeError):
        _ = view.not_a_field
