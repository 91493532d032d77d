"""The team of each env: which of the n possible agents are live, and how the team changes
(agent failures, arrivals).

:class:`TeamState` owns ``live`` (B, m) int64, the ascending indices into the n possible
agents of each env's live agents (row k of every per-agent array of the core is agent
``live[b, k]``); at reset it is the team of the task's ``initial_agents`` (all but the
scheduled arrivals). A step's failures (:func:`failures`: the schedule's agents and, with
``failure_prob``, each live agent with that probability, drawn from the env's generator)
and arrivals (:func:`arrivals`: the schedule's agents at their given positions, moved off
any agent they would sit on, or uniform in Q from the env's generator) are computed for
one env at a time from its own generator, so env b of a batch draws what a single env
seeded alike draws; :func:`source_rows` and :func:`compose_rows` carry the row mapping
(each agent after the step, its row before it, -1 for a newcomer) through both.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.spec import TaskSpec
from coverage_env.envs.state import Declared

__all__ = ["TeamState", "arrivals", "compose_rows", "failures", "source_rows"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]


class TeamState(Declared):
    """The live agents of B envs (see the module docstring)."""

    STATE = ("live",)
    SETTINGS = ("task", "initial", "num_envs")

    def __init__(self, task: TaskSpec, num_envs: int) -> None:
        self.task = task
        self.num_envs = int(num_envs)
        self.initial: _I = task.initial_agents  # present at reset (all but the arrivals)
        self.live: _I = np.broadcast_to(self.initial, (self.num_envs, self.initial.size))

    def reset(self) -> None:
        """Every env back to the team at reset."""
        self.live = np.broadcast_to(self.initial, (self.num_envs, self.initial.size))

    @property
    def alive(self) -> NDArray[np.bool_]:
        """(B, n) bool: which possible agents are alive."""
        out = np.zeros((self.num_envs, self.task.n_agents), dtype=bool)
        for b in range(self.num_envs):
            out[b, self.live[b]] = True
        return out


def failures(
    task: TaskSpec, step: int, live: _I, rng: np.random.Generator | None
) -> NDArray[np.bool_]:
    """Mask (m,) of an env's live agents ``live`` that fail in the step numbered ``step``
    (``rng``: the env's generator, drawn from with ``failure_prob`` > 0)."""
    fail = np.zeros(live.size, dtype=bool)
    sched = task.failure_schedule.get(step)
    if sched:
        fail |= np.isin(live, sched)
    if task.failure_prob > 0:
        assert rng is not None
        fail |= rng.random(live.size) < task.failure_prob
    return fail


def arrivals(
    task: TaskSpec,
    cfg: core.CoverageConfig,
    step: int,
    live: _I,
    state: AgentState,
    rng: np.random.Generator | None,
) -> tuple[AgentState, _I, _I] | None:
    """The agents of one env (``live``, ``state`` of batch shape (1, m)) that join in the
    step numbered ``step``: None if none, else the new state (1, m'), rows in ascending
    agent index, ``src`` (each row's row in ``state``, -1 for a newcomer) and the new live
    indices (1, m'). Newcomers start at their scheduled position (None: uniform in Q, from
    ``rng``) at rest, a unicycle with a uniform heading."""
    group = task.arrival_schedule.get(step)
    if not group:
        return None
    assert rng is not None
    idx = np.array(sorted(group), dtype=np.int64)
    pos = np.empty((idx.size, 2))
    placed = [state.positions[0]]
    for k, i in enumerate(idx):
        p = group[int(i)]
        if p is None:
            q = core.UniformStart().sample(cfg.domain, 1, rng, 0.0)[0]
            for _ in range(64):  # never on another agent: drawn again
                if _clear_of(q, placed, cfg.min_separation):
                    break
                q = core.UniformStart().sample(cfg.domain, 1, rng, 0.0)[0]
        else:
            q = _moved_off(np.asarray(p, dtype=np.float64), placed, cfg)
        pos[k] = q
        placed.append(q[None])
    drawn = cfg.dynamics.draw_headings(rng, idx.size)
    heads = np.zeros(idx.size) if drawn is None else drawn
    all_live = np.concatenate([live, idx])
    order = np.argsort(all_live, kind="stable")
    src = np.concatenate([np.arange(live.size), np.full(idx.size, -1)])[order]
    cat = AgentState(
        np.concatenate([state.positions[0], pos])[order][None],
        np.concatenate([state.velocities[0], np.zeros((idx.size, 2))])[order][None],
        np.concatenate([state.headings[0], heads])[order][None],
    )
    return cat, src, all_live[order][None]


def source_rows(a: NDArray[Any], src: _I, fill: NDArray[Any]) -> NDArray[Any]:
    """Rows ``src`` of ``a``, with the rows of ``fill`` where ``src`` is -1 (a copy of
    ``fill`` written over)."""
    out = fill.copy()
    old = src >= 0
    out[old] = a[src[old]]
    return out


def compose_rows(src: _I, rows: _I) -> _I:
    """``src[rows]`` with -1 kept where ``rows`` is -1 (a newcomer); ``src`` may be empty
    (the whole team failed in the step in which the newcomers arrive)."""
    out = np.full(rows.size, -1, dtype=np.int64)
    old = rows >= 0
    out[old] = src[rows[old]]
    return out


def _clear_of(q: _F, placed: list[_F], sep: float) -> bool:
    """Whether ``q`` (2,) is farther than ``sep`` from every point of ``placed``."""
    for a in placed:
        if a.shape[0] and float(((a - q) ** 2).sum(axis=1).min()) <= sep * sep:
            return False
    return True


def _moved_off(q: _F, placed: list[_F], cfg: core.CoverageConfig) -> _F:
    """``q``, or, when it lies within ``min_separation`` of an agent already placed, the
    first point of Q clear of every agent at 2, 4, 8, ... ``min_separation`` from that agent
    (away from it, then turning by 1/16 turns)."""
    sep = cfg.min_separation
    if _clear_of(q, placed, sep):
        return q
    pts = np.concatenate([a for a in placed if a.shape[0]])
    a = pts[int(np.argmin(((pts - q) ** 2).sum(axis=1)))]
    d = q - a
    base = float(np.arctan2(d[1], d[0])) if np.any(d != 0) else 0.0
    for k in range(1, 40):
        r = sep * 2.0**k
        for j in range(16):
            ang = base + 2.0 * np.pi * j / 16
            c = cfg.domain.project((a + r * np.array([np.cos(ang), np.sin(ang)]))[None])[0]
            if _clear_of(c, placed, sep):
                return c
    return q  # pragma: no cover - Q has room for one more agent
