"""Observation blocks as plug-ins: the layout, the spaces, the splitting and the docs table
follow from :data:`coverage_env.observations.OBSERVATION_BLOCKS`; a new block is one class
(here in this file only) and runs through the env and PettingZoo's API test."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo.test import parallel_api_test

from coverage_env import ConvexPolygon, voronoi_coverage_v0
from coverage_env.densities import Uniform
from coverage_env.geometry import partition
from coverage_env.observations import (
    OBSERVATION_BLOCKS,
    BlockContext,
    MapChannel,
    MapContext,
    ObservationBlock,
    ObservationConfig,
    ObservationInputs,
    build_observations,
    dict_observation_space,
    flat_observation_space,
    observation_blocks_table,
    observation_layout,
    observation_size,
    register_map_channel,
    register_observation_block,
    split_observations,
    unregister_map_channel,
    unregister_observation_block,
)
from tests.twins.observations import build_observations_numpy

DOCS = Path(__file__).resolve().parents[2] / "docs" / "extending.md"


class BoundaryDistance(ObservationBlock):
    """A toy block: the distance from p_i to the boundary of Q, divided by D."""

    name = "boundary_distance"
    low, high = 0.0, 1.0
    width_doc = "1"
    doc = "distance from p_i to the boundary of Q / D"
    dims = (1,)

    def fill(self, out: NDArray[np.float32], ctx: BlockContext) -> None:
        dom, p = ctx.domain, ctx.inputs.positions
        slack = dom.edge_offsets[None, :] - p @ dom.edge_normals.T  # (m, k), >= 0 in Q
        out[:, 0] = slack.min(axis=1) / dom.diameter


@pytest.fixture
def boundary_block():
    block = register_observation_block(BoundaryDistance())
    try:
        yield block
    finally:
        unregister_observation_block(block.name)


def _inputs(p: NDArray[np.float64], dom: ConvexPolygon) -> ObservationInputs:
    part = partition(p, dom, Uniform())
    return ObservationInputs(
        positions=p,
        velocities=np.zeros_like(p),
        headings=np.zeros(len(p)),
        cell_vertices=part.vertices,
        cell_offsets=part.offsets,
        neighbor_index=part.neighbor_index,
        neighbor_offsets=part.neighbor_offsets,
    )


def test_the_layout_is_the_blocks_in_order() -> None:
    for dyn in ("single_integrator", "double_integrator", "unicycle"):
        for kw in ({}, {"include_mass_centroid": True}, {"patch_size": 0}, {"density_known": True}):
            cfg = ObservationConfig(dynamics=dyn, **kw)  # type: ignore[arg-type]
            lay = observation_layout(cfg)
            assert list(lay) == [b.name for b in cfg.blocks]
            assert [b.name for b in cfg.blocks] == [
                b.name for b in OBSERVATION_BLOCKS if b.present(cfg)
            ]
            stops = [0] + [s.stop for s in lay.values()]
            assert [s.start for s in lay.values()] == stops[:-1]  # contiguous
            assert observation_size(cfg) == stops[-1]
    # the documented ranges of the defaults
    lay = observation_layout(ObservationConfig(dynamics="unicycle", include_mass_centroid=True))
    assert (lay["velocity"], lay["density_patch"], lay["centroid"]) == (
        slice(2, 4),
        slice(64, 89),
        slice(90, 92),
    )


def test_spaces_and_splitting_follow_the_block_declarations() -> None:
    cfg = ObservationConfig(include_mass_centroid=True, density_known=True, max_neighbors=0)
    flat, d = flat_observation_space(cfg), dict_observation_space(cfg)
    lay = observation_layout(cfg)
    obs = np.random.default_rng(0).uniform(-1, 1, (3, observation_size(cfg))).astype(np.float32)
    parts = split_observations(obs, cfg)
    for b in cfg.blocks:
        assert np.all(flat.low[lay[b.name]] == b.low) and np.all(flat.high[lay[b.name]] == b.high)
        box = d[b.name]
        assert isinstance(box, spaces.Box) and box.shape == b.shape(cfg)
        assert parts[b.name].shape == (3, *b.shape(cfg))
        np.testing.assert_array_equal(parts[b.name].reshape(3, -1), obs[:, lay[b.name]])
    assert d["neighbors"].shape == (0, 2)  # an empty pair block keeps its pair axis


def test_a_registered_block_is_appended_and_filled(boundary_block: ObservationBlock) -> None:
    dom = ConvexPolygon.unit_square()
    p = np.array([[0.3, 0.6], [0.8, 0.15], [0.5, 0.5]])
    cfg = ObservationConfig(patch_size=3)
    assert cfg.blocks[-1] is boundary_block
    lay = observation_layout(cfg)
    assert lay["boundary_distance"] == slice(observation_size(cfg) - 1, observation_size(cfg))
    inp = _inputs(p, dom)
    out = build_observations(inp, cfg, dom, Uniform())
    want = np.array([0.3, 0.15, 0.5]) / np.sqrt(2.0)  # the nearest side of the square
    np.testing.assert_allclose(out[:, -1], want, rtol=1e-6)
    # the built-in blocks are those of a configuration without it, bit for bit
    unregister_observation_block("boundary_distance")
    try:
        base = ObservationConfig(patch_size=3)
        assert "boundary_distance" not in observation_layout(base)
        ref = build_observations(inp, base, dom, Uniform())
    finally:
        register_observation_block(boundary_block)
    np.testing.assert_array_equal(out[:, :-1], ref)
    # the numpy twin fills it the same way
    twin = build_observations_numpy(inp, cfg, dom, Uniform())
    np.testing.assert_allclose(twin, out, atol=2e-6)
    assert flat_observation_space(cfg).low[-1] == 0.0
    assert split_observations(out, cfg)["boundary_distance"].shape == (3, 1)
    assert "``boundary_distance``" in observation_blocks_table(cfg)


def test_configurations_keep_the_blocks_they_were_made_with() -> None:
    before = ObservationConfig()
    block = register_observation_block(BoundaryDistance())
    try:
        during = ObservationConfig()
    finally:
        unregister_observation_block(block.name)
    after = ObservationConfig()
    assert during.blocks[-1] is block and during != before
    assert observation_size(during) == observation_size(before) + 1
    assert after == before and observation_size(after) == 87


def test_the_env_runs_with_a_new_block(boundary_block: ObservationBlock) -> None:
    env = voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=5)
    obs, _ = env.reset(seed=3)
    lay = observation_layout(env.config.observation)
    sl = lay["boundary_distance"]
    dom = env.config.domain
    slack = dom.edge_offsets[None, :] - env.positions @ dom.edge_normals.T
    want = slack.min(axis=1) / dom.diameter
    got = np.array([obs[a][sl][0] for a in env.agents])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
    parallel_api_test(voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=5), 40)
    d_env = voronoi_coverage_v0.parallel_env(scenario="uniform", n_agents=4, observation="dict")
    d_obs, _ = d_env.reset(seed=0)
    assert d_obs["agent_0"]["boundary_distance"].shape == (1,)
    parallel_api_test(d_env, 20)


def test_register_rejects_bad_blocks() -> None:
    with pytest.raises(ValueError, match="ObservationBlock"):
        register_observation_block(object())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="'cell' is taken"):

        class Cell(BoundaryDistance):
            name = "cell"

        register_observation_block(Cell())
    with pytest.raises(ValueError, match="kernel_slot"):

        class Slotted(BoundaryDistance):
            kernel_slot = 3

        register_observation_block(Slotted())
    with pytest.raises(ValueError, match="built-in"):
        unregister_observation_block("position")
    with pytest.raises(ValueError, match="no observation block named 'nope'"):
        unregister_observation_block("nope")


def test_the_docs_table_is_the_generated_one() -> None:
    text = DOCS.read_text()
    assert observation_blocks_table(style="markdown") in text, (
        "docs/extending.md: paste coverage_env.observations.observation_blocks_table("
        "style='markdown')"
    )


def test_copies_and_pickles_of_a_configuration_are_equal() -> None:
    import copy
    import pickle

    cfg = ObservationConfig(dynamics="unicycle", include_mass_centroid=True)
    for other in (copy.deepcopy(cfg), pickle.loads(pickle.dumps(cfg))):
        assert other == cfg and hash(other) == hash(cfg)
        assert observation_layout(other) == observation_layout(cfg)


class ToCentre(ObservationBlock):
    """A toy pair block in the agent frame: (centroid(Q) - p_i) / D."""

    name = "to_centre"
    width_doc = "2"
    doc = "(centroid(Q) - p_i) / D in the agent frame"

    def shape(self, cfg: ObservationConfig) -> tuple[int, ...]:
        return (2,)

    def fill(self, out: NDArray[np.float32], ctx: BlockContext) -> None:
        d = (ctx.domain.centroid - ctx.inputs.positions) / ctx.domain.diameter
        out[:] = ctx.to_agent_frame(d)


def test_a_block_in_the_agent_frame_turns_with_the_heading() -> None:
    dom = ConvexPolygon.unit_square()
    p = np.array([[0.2, 0.3], [0.7, 0.8]])
    h = np.array([np.pi / 2, -np.pi / 4])
    block = register_observation_block(ToCentre())
    try:
        cfgs = {
            d: ObservationConfig(dynamics=d, patch_size=0)
            for d in ("unicycle", "double_integrator")
        }
    finally:
        unregister_observation_block(block.name)
    inp = _inputs(p, dom)
    inp = ObservationInputs(**{**inp.__dict__, "headings": h})
    d = (np.array([0.5, 0.5]) - p) / np.sqrt(2.0)
    # x axis = heading: the world vector (x, y) is (x cos h + y sin h, y cos h - x sin h)
    c, s = np.cos(h), np.sin(h)
    turned = np.stack([c * d[:, 0] + s * d[:, 1], c * d[:, 1] - s * d[:, 0]], axis=1)
    for dyn, want in (("unicycle", turned), ("double_integrator", d)):
        out = build_observations(inp, cfgs[dyn], dom, Uniform())
        np.testing.assert_allclose(
            out[:, observation_layout(cfgs[dyn])["to_centre"]], want, atol=1e-7
        )


def _column_x(out: NDArray[np.float32], ctx: MapContext) -> None:
    """A positional channel: each map cell's agent-frame x offset / (S / 2)."""
    out[:] = (ctx.cell_offsets()[..., 0] / (0.5 * ctx.maps.window))[None, None]


def test_a_registered_map_channel_follows_the_built_in_ones() -> None:
    kw = {"scenario": "lpac-small", "n_agents": 3, "observation": "maps", "map_size": 8}
    base_env = voronoi_coverage_v0.parallel_env(**kw)
    ch = register_map_channel(MapChannel("column_x", -1.0, 1.0, "x offset / (S/2)", _column_x))
    try:
        env = voronoi_coverage_v0.parallel_env(**kw)
    finally:
        unregister_map_channel(ch.name)
    assert env.task.maps is not None and env.task.maps.channel_names[-1] == "column_x"
    box = env.observation_space("agent_0")["maps"]
    assert box.shape == (6, 8, 8) and box.low[5].min() == -1.0
    obs, _ = env.reset(seed=2)
    ref, _ = base_env.reset(seed=2)
    K = 8
    want = np.tile(((np.arange(K) + 0.5) * 2.0 / K - 1.0)[None, :], (K, 1))
    for a in env.agents:
        m = obs[a]["maps"]
        np.testing.assert_array_equal(m[:5], ref[a]["maps"])  # built-in channels unchanged
        np.testing.assert_allclose(m[5], want, rtol=1e-6)
        np.testing.assert_array_equal(obs[a]["vector"], ref[a]["vector"])
    parallel_api_test(env, 20)  # the env keeps the channels it was made with
    with pytest.raises(ValueError, match="needs a fill"):
        register_map_channel(MapChannel("nofill", 0.0, 1.0, "none"))
    with pytest.raises(ValueError, match="built-in"):
        unregister_map_channel("known")
