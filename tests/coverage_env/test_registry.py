"""pettingzoo.make of the registered names builds the same env as the direct constructors."""

from __future__ import annotations

import numpy as np
import pettingzoo
import pytest

from coverage_env import voronoi_coverage_v0
from coverage_env.scenarios import scenario_names

pytestmark = pytest.mark.skipif(
    not hasattr(pettingzoo, "parallel_registry"), reason="pettingzoo.make needs pettingzoo 1.27"
)
NAME = "coverage_env/voronoi_coverage-v0"


@pytest.mark.parametrize("scenario", scenario_names())
def test_registry_env_equals_the_direct_env(scenario):
    made = pettingzoo.make("parallel", NAME, scenario=scenario)
    aec = pettingzoo.make("aec", NAME, scenario=scenario)
    direct = voronoi_coverage_v0.parallel_env(scenario=scenario)
    assert made.unwrapped.max_cycles == direct.max_cycles == aec.unwrapped.max_cycles
    o1, _ = made.reset(seed=4)
    o2, _ = direct.reset(seed=4)
    assert list(o1) == list(o2)
    for a in o1:
        np.testing.assert_array_equal(np.asarray(o1[a]), np.asarray(o2[a]))


def test_registry_passes_an_explicit_episode_length():
    assert (
        pettingzoo.make("parallel", NAME, scenario="lpac", max_cycles=7).unwrapped.max_cycles == 7
    )
