"""The set policy: invariant to neighbour order and padding, any team size, SB3-loadable."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip(
    "torch",
    reason="torch not installed: the learning tests need the train extra (make setup installs it)",
)
pytest.importorskip(
    "stable_baselines3",
    reason="stable-baselines3 not installed: the learning tests need the train extra (make setup installs it)",
)

from coverage_env import voronoi_coverage_v0  # noqa: E402
from coverage_env.observations import (  # noqa: E402
    ObservationConfig,
    flat_observation_space,
    observation_layout,
)
from training.policies import (  # noqa: E402
    CoverageSetExtractor,
    attention_policy_kwargs,
    observation_config_kwargs,
)

ENV_DEFAULTS = {"scenario": "lpac-small"}


def _env_obs(n: int, scenario: str = "uniform", seed: int = 0, **kw):
    env = voronoi_coverage_v0.parallel_env(scenario=scenario, n_agents=n, **kw)
    obs, _ = env.reset(seed=seed)
    # a few Lloyd-like steps so cells and neighbour counts differ between agents
    for _ in range(3):
        views = env.agent_views()
        obs, *_ = env.step(
            {a: np.clip(4 * (v.centroid - v.position), -1, 1) for a, v in views.items()}
        )
    return env, np.stack([obs[a] for a in env.agents]).astype(np.float32)


def _extractor(cfg: ObservationConfig, pooling: str = "attention", seed: int = 0):
    torch.manual_seed(seed)
    kw = attention_policy_kwargs(cfg, pooling=pooling)["features_extractor_kwargs"]
    ex = CoverageSetExtractor(flat_observation_space(cfg), **kw)
    ex.eval()
    return ex


def _feat(ex, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return ex(torch.as_tensor(obs)).numpy()


@pytest.fixture(scope="module")
def obs64():
    return _env_obs(64, include_mass_centroid=True)


@pytest.mark.parametrize("n", [8, 64])
@pytest.mark.parametrize("centroid", [False, True])
def test_shapes_at_any_team_size(n, centroid):
    env, obs = _env_obs(n, scenario="paper-fig1", include_mass_centroid=centroid)
    cfg = env.config.observation
    ex = _extractor(cfg)
    f = _feat(ex, obs)
    assert f.shape == (n, ex.features_dim)
    assert np.all(np.isfinite(f))
    # the same weights read both team sizes: the extractor has no n in it
    assert observation_config_kwargs(cfg)["max_neighbors"] == 8


@pytest.mark.parametrize("pooling", ["attention", "mean"])
def test_neighbour_permutation_invariance(obs64, pooling):
    env, obs = obs64
    cfg = env.config.observation
    lay = observation_layout(cfg)
    ex = _extractor(cfg, pooling)
    rng = np.random.default_rng(1)
    perm_obs = obs.copy()
    for i in range(obs.shape[0]):
        p = rng.permutation(cfg.max_neighbors)  # padded slots move with their mask
        nb = obs[i, lay["neighbors"]].reshape(-1, 2)[p]
        perm_obs[i, lay["neighbors"]] = nb.ravel()
        perm_obs[i, lay["neighbor_mask"]] = obs[i, lay["neighbor_mask"]][p]
    assert not np.array_equal(perm_obs, obs)
    np.testing.assert_allclose(_feat(ex, perm_obs), _feat(ex, obs), rtol=1e-5, atol=1e-5)


def test_cell_vertex_cyclic_shift_invariance(obs64):
    env, obs = obs64
    cfg = env.config.observation
    lay = observation_layout(cfg)
    ex = _extractor(cfg)
    shifted = obs.copy()
    for i in range(obs.shape[0]):
        k = int(obs[i, lay["cell_mask"]].sum())
        v = obs[i, lay["cell"]].reshape(-1, 2).copy()
        v[:k] = np.roll(v[:k], 2, axis=0)  # same polygon, another first vertex
        shifted[i, lay["cell"]] = v.ravel()
    np.testing.assert_allclose(_feat(ex, shifted), _feat(ex, obs), rtol=1e-5, atol=1e-5)


def test_padded_entries_have_no_effect_but_real_ones_do(obs64):
    env, obs = obs64
    cfg = env.config.observation
    lay = observation_layout(cfg)
    ex = _extractor(cfg)
    nmask = obs[:, lay["neighbor_mask"]]
    cmask = obs[:, lay["cell_mask"]]
    assert (nmask == 0).any() and (cmask == 0).any()  # the test has padding to corrupt
    rng = np.random.default_rng(2)
    junk = obs.copy()
    nb = junk[:, lay["neighbors"]].reshape(obs.shape[0], -1, 2)
    nb[nmask == 0] = rng.uniform(-1, 1, size=(int((nmask == 0).sum()), 2))
    junk[:, lay["neighbors"]] = nb.reshape(obs.shape[0], -1)
    cv = junk[:, lay["cell"]].reshape(obs.shape[0], -1, 2)
    cv[cmask == 0] = rng.uniform(-1, 1, size=(int((cmask == 0).sum()), 2))
    junk[:, lay["cell"]] = cv.reshape(obs.shape[0], -1)
    np.testing.assert_array_equal(_feat(ex, junk), _feat(ex, obs))
    # dropping a real neighbour (mask 1 -> 0) does change the features
    dropped = obs.copy()
    i = int(np.argmax(nmask.sum(axis=1)))
    k = int(nmask[i].sum()) - 1
    dropped[i, lay["neighbor_mask"].start + k] = 0.0
    diff = np.abs(_feat(ex, dropped)[i] - _feat(ex, obs)[i]).max()
    assert diff > 1e-4


def test_no_neighbours_at_all():
    """n = 1: every neighbour slot is padding; features stay finite."""
    env, obs = _env_obs(1, include_mass_centroid=True)
    ex = _extractor(env.config.observation)
    f = _feat(ex, obs)
    assert f.shape == (1, ex.features_dim) and np.all(np.isfinite(f))


def test_local_scale_is_sqrt_cell_area_over_d(obs64):
    env, obs = obs64
    ex = _extractor(env.config.observation)
    views = env.agent_views()
    d = env.config.domain.diameter
    want = []
    for a in env.agents:
        x, y = views[a].cell[:, 0], views[a].cell[:, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        want.append(np.sqrt(area) / d)
    with torch.no_grad():
        got = ex.local_scale(torch.as_tensor(obs)).numpy().ravel()
    # cells of up to max_vertices vertices are exact; float32 observations
    np.testing.assert_allclose(got, want, rtol=1e-4)


def test_scale_equivariance(obs64):
    """Scaling every relative length by lam (masses by lam^2) scales every actor feature by
    lam: the same configuration shape with cells half as large gets commands half as
    large (before saturation)."""
    env, obs = obs64
    cfg = env.config.observation
    lay = observation_layout(cfg)
    ex = _extractor(cfg)
    lam = 0.5
    scaled = obs.copy()
    for name in ("cell", "neighbors", "centroid"):
        scaled[:, lay[name]] *= lam
    scaled[:, lay["mass"]] *= lam**2
    f0, f1 = _feat(ex, obs), _feat(ex, scaled)
    assert np.abs(f0).max() > 0.1
    np.testing.assert_allclose(f1, lam * f0, rtol=1e-4, atol=1e-4)


def test_saturate_closed_form():
    from training.policies import saturate

    m = torch.tensor([[0.3, -0.4], [3.0, 4.0], [0.0, 0.0], [-2.0, 0.0]])
    want = torch.tensor([[0.3, -0.4], [0.6, 0.8], [0.0, 0.0], [-1.0, 0.0]])
    torch.testing.assert_close(saturate(m), want)


def test_wrong_layout_and_bad_options_raise():
    cfg = ObservationConfig(include_mass_centroid=True)
    space = flat_observation_space(cfg)
    with pytest.raises(ValueError, match="shape"):
        CoverageSetExtractor(space, include_mass_centroid=False)
    with pytest.raises(ValueError, match="pooling"):
        CoverageSetExtractor(space, include_mass_centroid=True, pooling="sum")
    with pytest.raises(ValueError, match="heads"):
        CoverageSetExtractor(space, include_mass_centroid=True, embed_dim=30, heads=4)
    with pytest.raises(ValueError, match="embed_dim"):
        CoverageSetExtractor(space, include_mass_centroid=True, embed_dim=0)


def test_ppo_save_load_and_act_at_other_team_size(tmp_path):
    from stable_baselines3 import PPO

    from coverage_env.wrappers.sb3_vector import make_vec_env
    from training.policies import SetActorCriticPolicy

    kw = {"scenario": "uniform", "include_mass_centroid": True}
    venv = make_vec_env(1, n_agents=8, **kw)
    env, obs = _env_obs(64, **kw)
    model = PPO(
        SetActorCriticPolicy,
        venv,
        policy_kwargs=attention_policy_kwargs(env.config.observation),
        n_steps=16,
        batch_size=64,
        n_epochs=1,
        device="cpu",
        seed=0,
    )
    model.learn(128)
    a0, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")
    a1, _ = loaded.predict(obs, deterministic=True)
    assert a0.shape == (64, 2)
    assert np.all(np.linalg.norm(a0, axis=1) <= 1 + 1e-6)  # the mean is saturated
    np.testing.assert_allclose(a1, a0, atol=1e-6)
    venv.close()


def test_polygon_centroid_feature_is_the_uniform_density_centroid():
    """On the uniform density the cell polygon's centroid is the cell's centroid: the raw
    feature equals g times the observed centroid offset."""
    env, obs = _env_obs(16, include_mass_centroid=True)
    cfg = env.config.observation
    lay = observation_layout(cfg)
    ex = _extractor(cfg)
    f = _feat(ex, obs)
    g = ex.output_gain
    np.testing.assert_allclose(f[:, 0:2] / g, obs[:, lay["centroid"]], atol=2e-6)


def test_partial_knowledge_observations_and_their_known_block_are_read(make_env):
    """Under knowledge="sensed" the flat observation has a density_known block: the extractor
    is built for it (from the env's own config) and its output depends on it."""
    env = make_env(max_cycles=5)
    obs, _ = env.reset(seed=0)
    x = np.stack([obs[a] for a in env.agents]).astype(np.float32)
    cfg = env.config.observation
    assert cfg.density_known and observation_config_kwargs(cfg)["density_known"]
    ex = _extractor(cfg)
    f = _feat(ex, x)
    assert f.shape == (len(env.agents), ex.features_dim) and np.all(np.isfinite(f))
    flipped = x.copy()
    block = observation_layout(cfg)["density_known"]
    flipped[:, block] = 1.0 - flipped[:, block]
    assert not np.allclose(_feat(ex, flipped), f)
