"""The scenario registry (:mod:`coverage_env.scenarios`): every scenario builds an env that
keeps the scenario's values, its defaults are arguments the env reads, the lpac family keeps
agents and features per area, and the density draws are seeded by the env's generator and
lie in the declared ranges."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from coverage_env import densities, voronoi_coverage_v0
from coverage_env.envs.spec import make_task
from coverage_env.scenarios import (
    SCENARIOS,
    GaussianFeatures,
    NormalFeatureDraw,
    get_scenario,
    scenario_names,
)

DRAWN = [name for name in scenario_names() if get_scenario(name).sample_density is not None]


def _env_argument_names() -> set[str]:
    return set(inspect.signature(make_task).parameters) - {"scenario"}


def test_scenarios__names_are_the_registry_keys_and_every_lookup_returns_its_own():
    assert scenario_names() == tuple(SCENARIOS)
    assert len(set(scenario_names())) == len(scenario_names()) >= 12
    for name in scenario_names():
        assert get_scenario(name).name == name


@pytest.mark.parametrize("bad", ["paper-fig9", "", None, 3])
def test_get_scenario__unknown_name_is_a_value_error_naming_it(bad):
    with pytest.raises(ValueError, match="unknown scenario") as err:
        get_scenario(bad)
    assert repr(bad) in str(err.value)
    assert "paper-fig1" in str(err.value)  # the choices are listed


@pytest.mark.parametrize("name", scenario_names())
def test_scenario__defaults_are_env_arguments(name):
    """A scenario key the env does not read would be silently ignored."""
    unknown = set(get_scenario(name).defaults) - _env_argument_names()
    assert not unknown, f"{name}: {sorted(unknown)} are not env arguments"


@pytest.mark.parametrize("name", scenario_names())
def test_scenario__the_task_keeps_the_scenarios_values(name):
    sc = get_scenario(name)
    d = sc.defaults
    cfg, spec = make_task(scenario=name)
    assert spec.scenario == name
    assert spec.n_agents == d["n_agents"]
    assert spec.max_cycles == d["max_cycles"]
    assert cfg.dt == d["dt"]
    assert cfg.dynamics.max_speed == d["max_speed"]
    assert spec.initial_positions == d["initial_positions"]
    np.testing.assert_array_equal(cfg.domain.vertices, sc.make_domain().vertices)
    assert cfg.integration_tol == d.get("integration_tol", cfg.integration_tol)
    assert cfg.subdivisions == d.get("subdivisions", cfg.subdivisions)
    assert spec.knowledge.mode == d.get("knowledge", "full")
    assert (spec.density_sampler is not None) == (sc.sample_density is not None)
    # an explicit argument wins over the scenario's value
    cfg2, spec2 = make_task(scenario=name, n_agents=3, max_cycles=7, dt=0.05)
    assert (spec2.n_agents, spec2.max_cycles, cfg2.dt) == (3, 7, 0.05)


@pytest.mark.parametrize("name", scenario_names())
def test_scenario__env_resets_inside_q_with_the_scenarios_team(name):
    env = voronoi_coverage_v0.parallel_env(scenario=name, max_cycles=2)
    obs, _ = env.reset(seed=0)
    n = get_scenario(name).defaults["n_agents"]
    assert len(obs) == n == len(env.agents)
    assert env.max_cycles == 2
    p = env.positions
    assert p.shape == (n, 2) and np.all(env.config.domain.contains(p))
    assert all(np.all(np.isfinite(o if isinstance(o, np.ndarray) else 0.0)) for o in obs.values())


def test_scenarios__values_are_fresh_objects_per_call():
    sc = get_scenario("paper-fig1")
    a, b = sc.values(), sc.values()
    assert a["domain"] is not b["domain"] and a["density"] is not b["density"]
    np.testing.assert_array_equal(a["domain"].vertices, b["domain"].vertices)
    assert {k: a[k] for k in sc.defaults} == sc.defaults


def test_scenarios__paper_fig1_is_the_papers_figure_1():
    """Cortes et al., Figure 1: the Gaussian exp(-5 |q - (0.35, 0.25)|^2) (cov 0.1 per axis)
    on the heptagon, 16 agents started clustered at vertex 0."""
    sc = get_scenario("paper-fig1")
    g = sc.make_density()
    assert isinstance(g, densities.Gaussian)
    np.testing.assert_allclose(g.mean, [0.35, 0.25])
    np.testing.assert_allclose(g.cov, 0.1 * np.eye(2))
    q = np.array([[0.35, 0.25], [0.85, 0.25], [0.35, -0.75]])
    ratio = g(q) / g(q[:1])
    np.testing.assert_allclose(ratio, np.exp(-5.0 * np.array([0.0, 0.25, 1.0])), rtol=1e-12)
    assert sc.defaults["initial_positions"] == "clustered" and sc.defaults["cluster_corner"] == 0
    assert sc.make_domain().n_vertices == 7


@pytest.mark.parametrize("family", [("lpac", "lpac-small", "lpac-large")])
def test_scenarios__lpac_sizes_keep_agents_and_features_per_area(family):
    """lpac-small and lpac-large keep lpac's agents and features per unit area (0.1 %), and
    the knowledge raster's pixel (side / map_resolution) is the same 4 units."""
    per_area, features, pixel = [], [], []
    for name in family:
        sc = get_scenario(name)
        area = sc.make_domain().area
        per_area.append(sc.defaults["n_agents"] / area)
        features.append(sc.sample_density.n / area)
        side = float(np.sqrt(area))
        assert sc.sample_density.side == side
        pixel.append(side / sc.defaults["map_resolution"])
    np.testing.assert_allclose(per_area, per_area[0], rtol=1e-3)
    np.testing.assert_allclose(features, features[0], rtol=1e-3)
    np.testing.assert_allclose(pixel, 4.0, rtol=1e-3)


@pytest.mark.parametrize("name", DRAWN)
def test_scenario__draws_are_seeded_by_the_env_generator(name, make_env):
    """The same reset seed draws the same density, another seed another one, and the
    density is redrawn at every reset."""

    def means(seed):
        env = make_env(scenario=name, max_cycles=2, n_agents=4)
        env.reset(seed=seed)
        first = _feature_means(env.config.density)
        env.reset()
        return first, _feature_means(env.config.density)

    a, a_next = means(5)
    b, _ = means(5)
    c, _ = means(6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, a_next)


def _feature_means(d: densities.Density) -> np.ndarray:
    if isinstance(d, densities.NormalFeatures):
        return d.means
    assert isinstance(d, densities.GaussianMixture)
    return np.array([g.mean for g in d.components])


def test_normal_feature_draw__parameters_lie_in_the_declared_ranges():
    draw = NormalFeatureDraw(side=512.0, n=200, sigma=(40.0, 60.0), scale=(6.0, 10.0))
    d = draw(np.random.default_rng(1))
    assert isinstance(d, densities.NormalFeatures) and d.truncation == 2.0
    assert d.means.shape == (200, 2)
    assert np.all((d.means >= 0.0) & (d.means <= 512.0))
    sig = np.sqrt(d.covariances[:, [0, 1], [0, 1]])
    assert np.all((sig >= 40.0) & (sig <= 60.0))
    np.testing.assert_array_equal(sig[:, 0], sig[:, 1])  # circular features
    np.testing.assert_array_equal(d.covariances[:, 0, 1], 0.0)
    assert np.all((d.scales >= 6.0) & (d.scales <= 10.0))
    # the draw is the generator's uniforms in order: means, sigmas, scales
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(d.means, rng.uniform(0.0, 512.0, (200, 2)))
    np.testing.assert_array_equal(sig[:, 0], rng.uniform(40.0, 60.0, 200))
    np.testing.assert_array_equal(d.scales, rng.uniform(6.0, 10.0, 200))


def test_normal_feature_draw__feature_mass_is_scale_times_the_truncated_normal_mass():
    """One drawn feature, far from any edge: its mass is scale (1 - exp(-c^2 / 2)), c = 2
    (a Riemann sum of the density's values on a 0.5-unit grid)."""
    d = NormalFeatureDraw(side=1.0, n=1)(np.random.default_rng(3))
    sigma = float(np.sqrt(d.covariances[0, 0, 0]))
    h = 0.5
    ax = np.arange(-3.0 * sigma, 3.0 * sigma, h) + h / 2
    x, y = np.meshgrid(ax + d.means[0, 0], ax + d.means[0, 1])
    mass = d(np.column_stack([x.ravel(), y.ravel()])).sum() * h * h
    np.testing.assert_allclose(mass, d.scales[0] * (1.0 - np.exp(-2.0)), rtol=5e-3)


def test_gaussian_features__peak_is_the_drawn_value():
    """The previous release's draw: the value at each (isolated) mean is its drawn peak."""
    draw = GaussianFeatures(side=1e6, n=5)
    d = draw(np.random.default_rng(2))
    rng = np.random.default_rng(2)
    means = rng.uniform(0.0, 1e6, (5, 2))
    rng.uniform(40.0, 60.0, 5)
    peaks = rng.uniform(6.0, 10.0, 5)
    np.testing.assert_allclose(d(means), peaks, rtol=1e-9)


def test_scenarios__fixed_densities_are_deterministic():
    for name in DRAWN:
        sc = get_scenario(name)
        np.testing.assert_array_equal(
            _feature_means(sc.make_density()), _feature_means(sc.make_density())
        )


def test_docs_scenario_table_is_the_generated_one() -> None:
    """docs/scenarios.md holds scenario_table() as generated from the registry (every
    scenario, lpac ones included); regenerate it with
    ``python -c "from coverage_env.scenarios import scenario_table; print(scenario_table())"``."""
    import re
    from pathlib import Path

    from coverage_env.scenarios import SCENARIOS, scenario_table

    text = (Path(__file__).resolve().parents[2] / "docs" / "scenarios.md").read_text()
    m = re.search(r"checks it -->\n(.*?)\n<!-- end scenario table -->", text, re.S)
    assert m, "docs/scenarios.md has no generated scenario table"
    assert m.group(1) == scenario_table()
    for name in SCENARIOS:
        assert f"| `{name}` |" in m.group(1)
