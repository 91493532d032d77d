"""Egocentric knowledge maps (``observation="maps"`` / ``"maps_flat"``): closed-form windows,
the boundary and neighbour channels, spaces, the two front-ends, the SB3 bridges and bad
options."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from coverage_env import ConvexPolygon, densities, voronoi_coverage_v0
from coverage_env.observations import (
    MAP_CHANNELS,
    MapConfig,
    map_observation_layout,
    map_observation_size,
    split_map_observations,
    split_observations,
)
from coverage_env.vector import VectorCoverageEnv

ENV_DEFAULTS = {"scenario": "lpac-small"}

SIDE = 512.0
BOX = ConvexPolygon.box(0.0, 0.0, SIDE, SIDE)
PHI = densities.GaussianMixture(
    [(150.0, 200.0), (300.0, 350.0)], covs=[60.0**2, 50.0**2], weights=[8.0, 6.0]
)
DENS, KNOWN, OUT, NX, NY = range(5)


def _env(positions, **kw):
    args = dict(
        scenario="lpac-small",
        n_agents=len(positions),
        density=PHI,
        initial_positions=np.asarray(positions, dtype=float),
        observation="maps",
    )
    args.update(kw)
    return voronoi_coverage_v0.parallel_env(**args)


def _padded(a, r0, c0, n, fill):
    """a[r0 : r0 + n, c0 : c0 + n] with ``fill`` where the window leaves ``a``."""
    H, W = a.shape
    out = np.full((n, n), fill, dtype=a.dtype)
    rr, cc = np.arange(r0, r0 + n), np.arange(c0, c0 + n)
    okr, okc = (rr >= 0) & (rr < H), (cc >= 0) & (cc < W)
    out[np.ix_(okr, okc)] = a[np.ix_(rr[okr], cc[okc])]
    return out


def _block_mean(a, q):
    K = a.shape[0] // q
    return a.reshape(K, q, K, q).mean(axis=(1, 3))


@pytest.mark.parametrize(("K", "window", "q"), [(16, 64.0, 1), (16, 128.0, 2), (8, 128.0, 4)])
def test_a_window_on_raster_pixels_reproduces_the_knowledge_map_exactly(K, window, q):
    # raster of lpac-small: 128 pixels of side 4 on [0, 512]^2; agents at (multiples of 4) +
    # window / 2, so every map cell is q x q whole pixels; agent 2 near a corner (outside Q)
    pos = [(200.0, 200.0), (232.0, 180.0), (8.0, 500.0)]
    env = _env(pos, map_size=K, map_window=window, share_maps=True)
    obs, _ = env.reset(seed=0)
    kv = env.knowledge()
    r = kv.raster
    assert r.pixel == 4.0 and r.shape == (128, 128)
    scale = kv.phi.max()
    n_px = K * q
    for i, a in enumerate(env.agents):
        m = obs[a]["maps"]
        assert m.shape == (5, K, K) and m.dtype == np.float32
        r0 = round((pos[i][1] - window / 2) / r.pixel)
        c0 = round((pos[i][0] - window / 2) / r.pixel)
        known = _padded(kv.maps[i], r0, c0, n_px, False)
        phi = _padded(kv.phi, r0, c0, n_px, 0.0)
        outside = ~_padded(r.inside, r0, c0, n_px, False)
        dens = np.where(known, phi, 0.0) / scale
        np.testing.assert_allclose(m[DENS], _block_mean(dens, q), rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(m[KNOWN], _block_mean(known.astype(float), q))
        np.testing.assert_array_equal(m[OUT], _block_mean(outside.astype(float), q))
        assert m[KNOWN].sum() > 0
    # the corner agent's window leaves Q on two sides; agents 0 and 1 share their maps
    assert obs["agent_2"]["maps"][OUT].max() == 1.0 and obs["agent_0"]["maps"][OUT].max() == 0
    assert obs["agent_0"]["maps"][KNOWN].sum() > obs["agent_2"]["maps"][KNOWN].sum()


def test_boundary_channel_marks_exactly_the_pixels_outside_a_polygon():
    hexagon = ConvexPolygon([(100, 0), (400, 0), (500, 250), (400, 500), (100, 500), (0, 250)])
    # bounding box [0, 500]^2, 125 pixels of side 4; the window has 32 cells of side 4
    pos = [(64.0, 96.0), (420.0, 400.0), (252.0, 252.0)]
    env = _env(pos, domain=hexagon, map_resolution=125, map_window=128.0, map_size=32)
    obs, _ = env.reset(seed=0)
    r = env.knowledge().raster
    assert r.pixel == 4.0
    for i, a in enumerate(env.agents):
        r0 = round((pos[i][1] - 64) / 4)
        c0 = round((pos[i][0] - 64) / 4)
        outside = ~_padded(r.inside, r0, c0, 32, False)
        got = obs[a]["maps"][OUT]
        np.testing.assert_array_equal(got, outside.astype(np.float32))
        # pixel centres of the window, tested against Q's edges directly
        xs = pos[i][0] - 64 + (np.arange(32) + 0.5) * 4
        ys = pos[i][1] - 64 + (np.arange(32) + 0.5) * 4
        gx, gy = np.meshgrid(xs, ys)
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        assert (got.ravel() == 1).tolist() == (~hexagon.contains(pts)).tolist()
    assert obs["agent_0"]["maps"][OUT].sum() > 0 and obs["agent_2"]["maps"][OUT].sum() == 0


def test_neighbour_channels_mark_exactly_the_neighbours_within_range():
    R = 128.0
    offsets = [(10.0, 0.0), (0.0, -50.0), (100.0, 60.0), (90.0, 90.0), (130.0, 0.0),
               (91.0, 91.0), (-127.0, -3.0), (-127.5, -2.0)]  # fmt: skip
    p0 = np.array([256.0, 256.0])
    pos = [p0, *(p0 + np.array(o) for o in offsets)]
    env = _env(pos, communication_range=R, map_size=32)  # window 2 R: cells of side 8
    obs, _ = env.reset(seed=0)
    m = obs["agent_0"]["maps"]
    expect_x = np.zeros((32, 32))
    expect_y = np.zeros((32, 32))
    count = np.zeros((32, 32))
    for dx, dy in offsets:
        if dx * dx + dy * dy > R * R:
            continue
        r, c = int(np.floor((dy + R) / 8)), int(np.floor((dx + R) / 8))
        expect_x[r, c] += dx / R
        expect_y[r, c] += dy / R
        count[r, c] += 1
    assert count.sum() == 6  # (130, 0) and (91, 91) are beyond R
    assert count.max() == 2  # (-127, -3) and (-127.5, -2) share a cell: their mean
    np.testing.assert_allclose(m[NX], expect_x / np.maximum(count, 1), atol=1e-7)
    np.testing.assert_allclose(m[NY], expect_y / np.maximum(count, 1), atol=1e-7)
    assert ((m[NX] != 0) | (m[NY] != 0)).sum() == 5
    # no communication range: no neighbours drawn (the window is then 4 sensor sides)
    env2 = _env(pos, scenario="uniform", domain=BOX, knowledge="sensed", sensor_size=64.0)
    assert env2.task.maps.window == 256.0 and env2.task.maps.communication_range is None
    o2, _ = env2.reset(seed=0)
    assert not o2["agent_0"]["maps"][NX:].any()


def _reference_maps(p, theta, known, phi, inside, origin, h, S, K, rotates, scale, pos_all, R):
    """Numpy twin: each cell averages q x q points of the (rotated) window."""
    q = max(1, int(np.ceil(S / K / h - 1e-9)))
    g = -S / 2 + (np.arange(K * q) + 0.5) * (S / K / q)
    u, v = np.meshgrid(g, g)
    c, s = (np.cos(theta), np.sin(theta)) if rotates else (1.0, 0.0)
    x, y = p[0] + c * u - s * v, p[1] + s * u + c * v
    col, row = np.floor((x - origin[0]) / h).astype(int), np.floor((y - origin[1]) / h).astype(int)
    H, W = inside.shape
    ok = (row >= 0) & (row < H) & (col >= 0) & (col < W)
    rc, cc = np.clip(row, 0, H - 1), np.clip(col, 0, W - 1)
    ok &= inside[rc, cc]
    kn = ok & known[rc, cc]
    out = np.zeros((5, K, K))
    out[DENS] = _block_mean(np.where(kn, phi[rc, cc], 0.0) / scale, q)
    out[KNOWN] = _block_mean(kn.astype(float), q)
    out[OUT] = _block_mean((~ok).astype(float), q)
    d = pos_all - p
    near = (d**2).sum(axis=1) <= R * R
    near &= (d**2).sum(axis=1) > 0
    cnt = np.zeros((K, K))
    for dx, dy in d[near]:
        uu, vv = c * dx + s * dy, -s * dx + c * dy
        k, r = int(np.floor((uu + S / 2) / (S / K))), int(np.floor((vv + S / 2) / (S / K)))
        if 0 <= r < K and 0 <= k < K:
            out[NX, r, k] += uu / R
            out[NY, r, k] += vv / R
            cnt[r, k] += 1
    out[NX:] /= np.maximum(cnt, 1)
    return out


@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_maps_equal_a_numpy_twin_along_an_episode(dynamics, make_env):
    env = make_env(
        observation="maps", dynamics=dynamics, share_maps=True,
        map_size=24, map_window=200.0,
    )  # fmt: skip
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    R = env.task.knowledge.communication_range
    for _step in range(6):
        kv = env.knowledge()
        r = kv.raster
        for i, a in enumerate(env.agents):
            ref = _reference_maps(
                env.positions[i], env.headings[i], kv.maps[i], kv.phi, r.inside, r.origin,
                r.pixel, 200.0, 24, dynamics == "unicycle", kv.phi.max(), env.positions, R,
            )  # fmt: skip
            np.testing.assert_allclose(obs[a]["maps"], ref, atol=2e-6)
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})


def test_spaces_contain_the_observations_and_the_flat_form_splits(make_env):
    envd = make_env(observation="maps")
    envf = make_env(observation="maps_flat")
    od, _ = envd.reset(seed=1)
    of, _ = envf.reset(seed=1)
    mc = envf.task.maps
    assert isinstance(mc, MapConfig) and mc.shape == (len(MAP_CHANNELS), 32, 32)
    assert mc.window == 256.0  # twice the communication range of 128
    ocfg = envf.config.observation
    D = map_observation_size(ocfg, mc)
    assert envf.observation_space("agent_0").shape == (D,)
    lay = map_observation_layout(ocfg, mc)
    assert lay["maps"] == slice(0, 5 * 32 * 32) and lay["position"].start == 5 * 32 * 32
    rng = np.random.default_rng(0)
    for _ in range(4):
        for a in envd.agents:
            assert envd.observation_space(a).contains(od[a])
            assert envf.observation_space(a).contains(of[a])
            cut = split_map_observations(of[a], ocfg, mc)
            np.testing.assert_array_equal(cut["maps"], od[a]["maps"])
            np.testing.assert_array_equal(cut["vector"], od[a]["vector"])
            np.testing.assert_array_equal(of[a][lay["density_patch"]],
                                          split_observations(od[a]["vector"], ocfg)
                                          ["density_patch"].ravel())  # fmt: skip
        act = {a: rng.uniform(-1, 1, 2) for a in envd.agents}
        od, *_ = envd.step(act)
        of, *_ = envf.step(act)


def test_parallel_and_vector_env_give_identical_maps_and_are_deterministic(make_env):
    kw = dict(scenario="lpac-small", observation="maps", share_maps=True, max_cycles=4)
    venv = VectorCoverageEnv(2, **kw)
    vo, _ = venv.reset(seed=5)
    envs = [make_env(**kw) for _ in range(2)]
    pos = [e.reset(seed=5 + b)[0] for b, e in enumerate(envs)]
    twin = make_env(**kw)
    tw, _ = twin.reset(seed=5)
    assert venv.observation_space.contains(vo)
    rng = np.random.default_rng(2)
    for _step in range(6):  # past an auto-reset at step 4
        for b in range(2):
            for i, a in enumerate(envs[b].possible_agents):
                np.testing.assert_array_equal(vo["maps"][b, i], pos[b][a]["maps"])
                np.testing.assert_array_equal(vo["vector"][b, i], pos[b][a]["vector"])
        for a in tw:
            np.testing.assert_array_equal(tw[a]["maps"], pos[0][a]["maps"])
        act = rng.uniform(-1, 1, (2, 8, 2))
        vo, _, term, trunc, _ = venv.step(act)
        new = []
        for b, e in enumerate(envs):
            o, *_ = e.step({a: act[b, i] for i, a in enumerate(e.possible_agents)})
            if not e.agents:
                o, _ = e.reset()
            new.append(o)
        pos = new
        tw, *_ = twin.step({a: act[0, i] for i, a in enumerate(twin.possible_agents)})
        if not twin.agents:
            tw, _ = twin.reset()


def test_maps_pass_the_pettingzoo_parallel_api_test(make_env):
    from pettingzoo.test import api_test, parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for mode in ("maps", "maps_flat"):
            parallel_api_test(
                make_env(observation=mode, max_cycles=12),
                num_cycles=12,
            )
        api_test(
            voronoi_coverage_v0.env(scenario="lpac-small", observation="maps", max_cycles=8),
            num_cycles=8,
        )


def test_failed_agents_keep_fixed_shape_maps(make_env):
    env = make_env(observation="maps_flat", failure_schedule={2: [1, 5]})
    env.reset(seed=0)
    D = env.observation_space("agent_0").shape[0]
    for _ in range(3):
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
        assert all(o.shape == (D,) for o in obs.values())
    assert len(env.agents) == 6


def test_sb3_bridges_take_the_flat_form_and_refuse_the_dict(make_env):
    pytest.importorskip("stable_baselines3", reason="pip install stable-baselines3")
    from coverage_env.wrappers.sb3 import SharedPolicyVecEnv
    from coverage_env.wrappers.sb3_vector import make_vec_env

    kw = dict(scenario="lpac-small", observation="maps_flat")
    venv = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**kw)] * 2)
    venv.seed(0)
    obs = venv.reset()
    D = map_observation_size(venv.envs[0].config.observation, venv.envs[0].task.maps)
    assert obs.shape == (16, D)
    obs2, rew, done, infos = venv.step(np.zeros((16, 2), dtype=np.float32))
    assert obs2.shape == (16, D) and np.isfinite(rew).all()
    bat = make_vec_env(2, **kw)
    bat.seed(0)
    ob = bat.reset()
    np.testing.assert_array_equal(ob, obs)  # same seeds, same maps through both bridges
    for bridge in (
        lambda: SharedPolicyVecEnv([lambda: make_env(observation="maps")]),
        lambda: make_vec_env(1, scenario="lpac-small", observation="maps"),
    ):
        with pytest.raises(ValueError, match="maps_flat"):
            bridge()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"scenario": "uniform", "observation": "maps"}, "knowledge='sensed'"),
        ({"scenario": "lpac-small", "observation": "map"}, "observation must be one of"),
        ({"scenario": "lpac-small", "observation": "maps", "map_size": 1}, "map_size"),
        ({"scenario": "lpac-small", "observation": "maps", "map_size": 2.5}, "map_size"),
        ({"scenario": "lpac-small", "observation": "maps", "map_size": True}, "map_size"),
        ({"scenario": "lpac-small", "observation": "maps", "map_size": 10**4}, "map_size"),
        ({"scenario": "lpac-small", "observation": "maps", "map_window": -1.0}, "map_window"),
        ({"scenario": "lpac-small", "observation": "maps", "map_window": np.nan}, "map_window"),
        ({"scenario": "lpac-small", "observation": "flat", "map_size": 16}, "map_size=16"),
        ({"scenario": "lpac-small", "map_window": 64.0}, "map_window=64.0"),
    ],
)
def test_bad_map_options_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        voronoi_coverage_v0.parallel_env(**kw)
    with pytest.raises(ValueError, match=match):
        VectorCoverageEnv(2, **kw)


def test_a_step_that_fails_leaves_maps_and_state_unchanged(make_env):
    env = make_env(observation="maps")
    obs, _ = env.reset(seed=0)
    env.step({a: np.full(2, 0.5) for a in env.agents})
    before = (env._core.obs.copy(), env._core.known.copy(), env.positions)
    bad = {a: np.zeros(2) for a in env.agents}
    bad["agent_3"] = np.array([np.nan, 0.0])
    with pytest.raises(ValueError, match="agent_3"):
        env.step(bad)
    np.testing.assert_array_equal(env._core.obs, before[0])
    np.testing.assert_array_equal(env._core.known, before[1])
    np.testing.assert_array_equal(env.positions, before[2])


def test_an_arriving_agent_gets_maps_of_what_it_has_sensed_itself(make_env):
    env = make_env(observation="maps", arrival_schedule={2: {"agent_7": (60.0, 60.0)}})
    obs, _ = env.reset(seed=0)
    assert "agent_7" not in obs
    for _ in range(2):
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    assert "agent_7" in obs and env.observation_space("agent_7").contains(obs["agent_7"])
    # one footprint of side 64 sensed, inside a window of side 256: 1/16 of the cells
    assert obs["agent_7"]["maps"][KNOWN].sum() == pytest.approx(32 * 32 / 16)
