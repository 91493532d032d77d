"""What the two SB3 bridges share (:mod:`coverage_env.wrappers._slots`), checked on both:
actions given flat or shaped are the same step, other shapes and non-numeric arrays are
refused naming them, an ending episode reports its return and length, slots are checked."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the SB3 bridges need stable-baselines3")

from coverage_env import voronoi_coverage_v0  # noqa: E402
from coverage_env.wrappers.sb3 import SharedPolicyVecEnv  # noqa: E402
from coverage_env.wrappers.sb3_vector import make_vec_env  # noqa: E402

KW = {"scenario": "uniform", "n_agents": 3, "max_cycles": 4}


def _dict_bridge():
    return SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**KW)] * 2)


def _batched_bridge():
    return make_vec_env(2, **KW)


BRIDGES = pytest.mark.parametrize("make", [_dict_bridge, _batched_bridge], ids=["dict", "batched"])


@BRIDGES
def test_flat_actions_are_the_same_step_as_shaped_ones(make):
    a = np.random.default_rng(0).uniform(-1, 1, (6, 2)).astype(np.float32)
    shaped, flat = make(), make()
    for v in (shaped, flat):
        v.seed(3)
        v.reset()
    o1, r1, _, _ = shaped.step(a)
    o2, r2, _, _ = flat.step(a.ravel())
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)


@BRIDGES
def test_bad_actions_are_refused_naming_the_shape_or_dtype(make):
    v = make()
    v.reset()
    with pytest.raises(ValueError, match=r"actions has shape \(5, 2\), expected \(6, 2\)"):
        v.step(np.zeros((5, 2), np.float32))
    with pytest.raises(ValueError, match="actions must be a real numeric array, got dtype <U1"):
        v.step(np.full((6, 2), "a"))


@BRIDGES
def test_an_ending_episode_reports_its_return_and_length_then_restarts(make):
    v = make()
    v.seed(1)
    v.reset()
    assert v.dead_fraction == 0.0 and v.alive_mask.all()
    total = np.zeros(6)
    for _ in range(KW["max_cycles"]):
        _, r, done, infos = v.step(np.zeros((6, 2), np.float32))
        total += r
    assert done.all()
    for slot, info in enumerate(infos):
        ep = info["episode"]
        assert ep["l"] == KW["max_cycles"]
        assert ep["r"] == pytest.approx(total[slot], rel=1e-6)  # the rewards returned: float32
    _, r, _, infos = v.step(np.zeros((6, 2), np.float32))  # the next episode's first step
    assert all("episode" not in info for info in infos)
    assert v.dead_fraction == 0.0  # no failures: no slot-step was dead


@BRIDGES
def test_slot_indices_are_checked(make):
    v = make()
    assert v.env_is_wrapped(object) == [False] * 6
    assert v.env_is_wrapped(object, indices=np.int64(5)) == [False]
    with pytest.raises(ValueError, match=r"slot index 6 out of range \[0, 6\)"):
        v.env_is_wrapped(object, indices=[0, 6])
    with pytest.raises(ValueError, match=r"slot index -1 out of range"):
        v.get_attr("max_cycles", indices=[-1])
