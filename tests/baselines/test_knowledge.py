"""The partial-knowledge baselines (:mod:`baselines.knowledge`): ``clairvoyant`` is the Lloyd
step on the true density; ``centralized_cvt`` with the whole density known moves every agent
toward its cell's centroid as Lloyd does; ``decentralized_cvt`` and ``centralized_cvt`` read
the density only where the agent (the team) has sensed it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from baselines import make_controller
from baselines.controllers import Lloyd
from coverage_env import geometry
from coverage_env.densities import NormalFeatures

# a small gain: no action saturates, so an action is -k (p - C) / action_scale exactly
K = 0.01
ENV_DEFAULTS = {"scenario": "lpac-small", "n_agents": 4, "max_cycles": 5}
# a smooth density on lpac-small's [0, 512]^2 (untruncated features) and a tight tolerance:
# the env's partition is then a reference for the raster integrals
SMOOTH = {
    "density": NormalFeatures(
        [[150.0, 180.0], [380.0, 300.0], [260.0, 420.0]],
        [60.0, 80.0, 50.0],
        [3e4, 5e4, 2e4],
        truncation=None,
    ),
    "integration_tol": 1e-9,
}


def _lloyd_actions(env, centroids):
    """-k (p - C) / action_scale per agent, from centroids (n, 2) in ``env.agents`` order."""
    views = env.agent_views()
    out = {}
    for i, a in enumerate(env.agents):
        v = views[a]
        out[a] = -K * (v.position - centroids[i]) / v.action_scale
    return out


def _goals(env, actions):
    """The goal C = p + a * action_scale / k of each (unsaturated) action."""
    views = env.agent_views()
    return np.array(
        [views[a].position + actions[a] * views[a].action_scale / K for a in env.agents]
    )


def _bound(env, name, **kw):
    c = make_controller(name, k=K, **kw)
    c.bind(env)
    return c


def test_clairvoyant_is_the_lloyd_step_on_the_true_density(make_env):
    env = make_env(**SMOOTH)
    env.reset(seed=3)
    pos = np.array([env.agent_views()[a].position for a in env.agents])
    ref = geometry.partition(pos, env.config.domain, SMOOTH["density"], tol=1e-10)
    want = _lloyd_actions(env, ref.centroid)
    got = _bound(env, "clairvoyant").act(env.agent_views())
    assert max(np.abs(want[a]).max() for a in env.agents) < 1.0  # no saturation
    for a in env.agents:
        np.testing.assert_allclose(got[a], want[a], rtol=1e-5, atol=1e-6)


def test_clairvoyant_equals_lloyd_where_the_views_know_everything(make_env):
    # full knowledge, unlimited sensing: a view's centroid is its exact Voronoi centroid
    env = make_env(knowledge="full", n_agents=5, **SMOOTH)
    env.reset(seed=1)
    views = env.agent_views()
    got = _bound(env, "clairvoyant").act(views)
    want = Lloyd(k=K).act(views)
    for a in env.agents:
        np.testing.assert_allclose(got[a], want[a], rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("resolution", [64, 256])
def test_centralized_cvt_with_everything_sensed_is_lloyd_on_the_true_density(make_env, resolution):
    # a footprint larger than Q: the team knows phi on every pixel from the first step
    env = make_env(sensor_size=1e4, map_resolution=resolution, **SMOOTH)
    env.reset(seed=2)
    kv = env.knowledge()
    assert kv.team[env.knowledge_raster.inside].all()
    exact = env.partition.centroid
    got = _goals(env, _bound(env, "centralized_cvt").act(env.agent_views()))
    # the midpoint rule on pixels of side h: goals within a fraction of a pixel
    h = env.knowledge_raster.pixel
    err = np.linalg.norm(got - exact, axis=1)
    assert err.max() < 0.5 * h, (err, h)


def test_centralized_cvt_converges_to_the_lloyd_centroid_as_the_raster_refines(make_env):
    errs = []
    for resolution in (32, 128, 512):
        env = make_env(sensor_size=1e4, map_resolution=resolution, **SMOOTH)
        env.reset(seed=2)
        got = _goals(env, _bound(env, "centralized_cvt").act(env.agent_views()))
        errs.append(np.linalg.norm(got - env.partition.centroid, axis=1).max())
    assert errs[2] < errs[1] < errs[0], errs
    # 16 times finer pixels: the error falls by more than 16^1.5 (second order: 256)
    assert errs[2] < errs[0] / 64, errs


def _with_phi(kv, phi):
    """``env.knowledge`` returning ``kv`` with phi replaced (maps and team unchanged)."""
    changed = dataclasses.replace(kv, phi=phi)
    return lambda: changed


@pytest.mark.parametrize("unknown_importance", [0.0, 0.5])
def test_decentralized_cvt_reads_phi_only_on_the_agents_own_map(
    make_env, monkeypatch, unknown_importance
):
    env = make_env()
    env.reset(seed=4)
    for _ in range(3):  # a few steps: the maps grow along the agents' paths
        env.step({a: np.array([0.5, 0.3], dtype=np.float32) for a in env.agents})
    ctrl = _bound(env, "decentralized_cvt", unknown_importance=unknown_importance)
    kv = env.knowledge()
    mine = kv.maps[0]
    assert 0 < mine.sum() < env.knowledge_raster.inside.sum()  # part of Q is unknown to it
    base = ctrl.act(env.agent_views())
    rng = np.random.default_rng(0)
    other = rng.uniform(0.0, 3.0 * kv.phi.max(), kv.phi.shape)
    changed = np.where(mine, kv.phi, other)  # phi changed everywhere agent 0 has not sensed
    monkeypatch.setattr(env, "knowledge", _with_phi(kv, changed))
    moved = ctrl.act(env.agent_views())
    np.testing.assert_array_equal(moved["agent_0"], base["agent_0"])
    # the others' maps hold pixels agent 0 has not sensed: their actions do change
    assert any(not np.array_equal(moved[a], base[a]) for a in env.agents[1:])
    # and phi on agent 0's own map does move agent 0
    inside = np.where(mine, kv.phi * (1.0 + rng.random(kv.phi.shape)), kv.phi)
    monkeypatch.setattr(env, "knowledge", _with_phi(kv, inside))
    assert not np.array_equal(ctrl.act(env.agent_views())["agent_0"], base["agent_0"])


def test_centralized_cvt_reads_phi_only_where_the_team_has_sensed(make_env, monkeypatch):
    env = make_env()
    env.reset(seed=4)
    ctrl = _bound(env, "centralized_cvt", unknown_importance=0.5)
    kv = env.knowledge()
    assert 0 < kv.team.sum() < env.knowledge_raster.inside.sum()
    base = ctrl.act(env.agent_views())
    other = np.where(kv.team, kv.phi, 7.0 * kv.phi.max())
    monkeypatch.setattr(env, "knowledge", _with_phi(kv, other))
    moved = ctrl.act(env.agent_views())
    for a in env.agents:
        np.testing.assert_array_equal(moved[a], base[a])


def test_the_cvt_baselines_name_what_they_need(make_env):
    views_env = make_env(scenario="uniform")
    views_env.reset(seed=0)
    for name in ("centralized_cvt", "decentralized_cvt"):
        c = make_controller(name)
        with pytest.raises(ValueError, match=f"controller '{name}' is not bound to an env"):
            c.act(views_env.agent_views())
        c.bind(views_env)
        with pytest.raises(ValueError, match="needs an env with knowledge='sensed'"):
            c.act(views_env.agent_views())
        with pytest.raises(ValueError, match="acts on all agents at once"):
            c(views_env.agent_views()["agent_0"])
    with pytest.raises(ValueError, match="controller 'clairvoyant' is not bound"):
        make_controller("clairvoyant").act(views_env.agent_views())
    with pytest.raises(ValueError, match=r"unknown_importance must be a number in \[0, 1\]"):
        make_controller("centralized_cvt", unknown_importance=-0.1)
