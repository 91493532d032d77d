"""Declared step state (coverage_env.envs.state): every attribute of every part of the core
is declared (state, setting or part), settings are never written by reset or step, and a
snapshot restores the core so exactly that the next step repeats bit for bit."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from coverage_env import voronoi_coverage_v0
from coverage_env.envs.state import Declared, undeclared
from coverage_env.vector import VectorCoverageEnv

TEAMS = dict(
    scenario="uniform",
    n_agents=6,
    arrival_schedule={2: [4], 3: {"agent_5": (0.5, 0.5)}},
    failure_schedule={4: [0]},
    failure_prob=0.05,
    max_cycles=8,
)
SENSED = dict(scenario="lpac-small", max_cycles=6, observation="maps_flat")

CASES: dict[str, tuple[int, dict[str, Any]]] = {
    "parallel": (0, dict(scenario="uniform", n_agents=4, max_cycles=8)),
    "parallel-teams": (0, TEAMS),
    "parallel-sensed": (0, dict(SENSED, arrival_schedule={2: [7]}, failure_schedule={3: [1]})),
    "parallel-views": (0, dict(scenario="uniform", n_agents=4, max_cycles=8, sensing_radius=0.3)),
    "vector": (3, dict(scenario="paper-fig1", n_agents=5, max_cycles=4, reward="difference")),
    "vector-sensed": (2, SENSED),
    "vector-teams": (3, TEAMS),
    "vector-teams-sensed": (2, dict(SENSED, arrival_schedule={2: [7]}, failure_schedule={3: [1]})),
}


def _named_parts(obj: Any, path: str = "core") -> Iterator[tuple[str, Declared]]:
    """Every declared part of ``obj`` with its attribute path."""
    yield path, obj
    for k in type(obj).PARTS:
        p = getattr(obj, k)
        if isinstance(p, list):
            for i, q in enumerate(p):
                if q is not None:
                    yield from _named_parts(q, f"{path}.{k}[{i}]")
        elif p is not None:
            yield from _named_parts(p, f"{path}.{k}")


def _parts(obj: Any) -> Iterator[Declared]:
    for _, p in _named_parts(obj):
        yield p


class _Driver:
    """A parallel env (B = 0 in CASES) or a vector env, its core and random actions."""

    def __init__(self, B: int, kw: dict[str, Any], views: bool = False) -> None:
        self.B = B
        self.views = views  # read the agent views after every reset and step
        if B == 0:
            self.env: Any = voronoi_coverage_v0.parallel_env(**kw)
            self.core = self.env.unwrapped._core
        else:
            self.env = VectorCoverageEnv(B, **kw)
            self.core = self.env._core
        self.rng = np.random.default_rng(0)

    def reset(self, **kw: Any) -> Any:
        return self._seen(self.env.reset(**kw))

    def step(self) -> Any:
        if self.B == 0:
            acts = {a: self.rng.uniform(-1, 1, 2) for a in self.env.agents}
            if not acts:
                return self._seen(self.env.reset())
            return self._seen(self.env.step(acts))
        return self.env.step(self.rng.uniform(-1, 1, (self.B, self.env.num_agents, 2)))

    def _seen(self, out: Any) -> Any:
        if self.views:
            views = self.env.unwrapped.agent_views()
            return out, {a: (v.cell, v.mass, v.centroid, v.mec_radius) for a, v in views.items()}
        return out


def _settings(obj: Declared) -> dict[tuple[str, str], Any]:
    out = {}
    for path, p in _named_parts(obj):
        for k in type(p).SETTINGS:
            v = getattr(p, k)
            out[(path, k)] = v.copy() if isinstance(v, np.ndarray) else v
    return out


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and np.array_equal(a, b)
        )
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return (
            isinstance(b, (list, tuple))
            and len(a) == len(b)
            and all(_equal(x, y) for x, y in zip(a, b))
        )
    if isinstance(a, np.random.Generator):
        return a is b
    return a is b or a == b


@pytest.mark.parametrize("case", list(CASES))
def test_every_attribute_of_every_part_is_declared_and_settings_stay(case):
    B, kw = CASES[case]
    d = _Driver(B, kw, views=case.endswith("views"))
    d.reset(seed=1)
    d.reset(seed=1)  # a front-end sets its settings (agent views read) at reset
    before = _settings(d.core)
    for _ in range(9):  # through failures, arrivals and automatic resets
        d.step()
        for p in _parts(d.core):
            assert undeclared(p) == [], (type(p).__name__, undeclared(p))
    if B:
        d.reset(options={"reset_mask": np.arange(B) == 0})
    else:
        d.reset()
    after = _settings(d.core)
    assert before.keys() == after.keys()
    for k in before:
        assert _equal(before[k], after[k]), k


def _core_steps(core: Any, rng: np.random.Generator, k: int) -> list[Any]:
    """k steps of the core itself under random actions: each step's result and the state
    after it."""
    out = []
    for _ in range(k):
        B, m = core.state.positions.shape[:2]
        res = core.step(rng.uniform(-1, 1, (B, m, 2)))
        out.append((tuple(res), core.obs.copy(), core.state.positions.copy(), core.steps.copy()))
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_a_restored_snapshot_repeats_the_next_steps_bit_for_bit(case):
    B, kw = CASES[case]
    d = _Driver(B, kw, views=case.endswith("views"))
    d.reset(seed=2)
    for _ in range(2):
        d.step()
    core = d.core
    snap = core.snapshot()
    rng_state = d.rng.bit_generator.state
    first = _core_steps(core, d.rng, 4)  # through the failures, arrivals and max_cycles
    for _ in range(2):  # a snapshot serves more than once
        core.restore(snap)
        d.rng.bit_generator.state = rng_state
        assert _equal(first, _core_steps(core, d.rng, 4))


def test_an_undeclared_array_is_named():
    d = _Driver(0, CASES["parallel"][1])
    d.reset(seed=0)
    core = d.core
    core.team.spare = np.zeros(3)  # an array no list declares
    assert undeclared(core.team) == ["spare"]
    del core.team.spare
    assert undeclared(core.team) == []


def test_restore_keeps_the_generator_objects():
    d = _Driver(0, CASES["parallel-teams"][1])
    d.reset(seed=0)
    rng = d.env.unwrapped.np_random
    snap = d.core.snapshot()
    state = rng.bit_generator.state
    for _ in range(3):
        d.step()
    d.core.restore(snap)
    assert d.env.unwrapped.np_random is rng
    assert rng.bit_generator.state == state
