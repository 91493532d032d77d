"""The set policy reads the observation layout only: a registered block reaches its own
features without a change to training/policies.py."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

torch = pytest.importorskip("torch")

from coverage_env.observations import (  # noqa: E402
    BlockContext,
    ObservationBlock,
    ObservationConfig,
    flat_observation_space,
    observation_layout,
    register_observation_block,
    unregister_observation_block,
)
from training.policies import CoverageSetExtractor, observation_config_kwargs  # noqa: E402


class Speed(ObservationBlock):
    name, width_doc, doc, low, dims = "speed", "1", "|v_i| / v_max", 0.0, (1,)

    def fill(self, out: NDArray[np.float32], ctx: BlockContext) -> None:
        out[:, 0] = np.linalg.norm(ctx.inputs.velocities, axis=1) / ctx.max_speed


def _extractor(cfg: ObservationConfig) -> CoverageSetExtractor:
    torch.manual_seed(0)
    return CoverageSetExtractor(flat_observation_space(cfg), **observation_config_kwargs(cfg))


def test_a_registered_block_is_an_own_feature() -> None:
    base = _extractor(ObservationConfig(dynamics="double_integrator"))
    block = register_observation_block(Speed())
    try:
        cfg = ObservationConfig(dynamics="double_integrator")
        ext = _extractor(cfg)
    finally:
        unregister_observation_block(block.name)
    assert ext.own_blocks == ("velocity", "density_patch", "speed")
    assert base.own_blocks == ("velocity", "density_patch")
    assert ext.own[0].in_features == base.own[0].in_features + 1
    assert ext.features_dim == base.features_dim  # the raw features stay those of the sets
    sl = observation_layout(cfg)["speed"]
    rng = np.random.default_rng(1)
    obs = torch.as_tensor(rng.uniform(-0.2, 0.2, (4, sl.stop)).astype(np.float32))
    obs[:, observation_layout(cfg)["cell_mask"]] = 1.0
    a = ext(obs)
    obs[:, sl] += 0.5
    assert not torch.allclose(a, ext(obs))  # the block is read
