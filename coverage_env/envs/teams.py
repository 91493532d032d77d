"""B environments whose teams change size (agent failures, arrivals), as padded arrays.

A compiled batch holds B envs of the same m agents: a fixed (B, m) layout. When agents fail
(``failure_schedule``, ``failure_prob``) or join (``arrival_schedule``), each env's team
follows its own course (envs reset at different steps, ``failure_prob`` draws differ).
:class:`TeamBatch` keeps all n possible agents of every env in padded (B, n) arrays with an
``alive`` mask and, in each step, groups the envs by the size of their team: the envs of one
size go through the move (:func:`~coverage_env.envs.core.advance_batch`), the partition and
the observations (:class:`~coverage_env.envs.evaluation.Evaluator`: the batched partition
for a group of several envs, the engine itself for a group of one), the rewards and the
convergence rule together, as a fixed team does. Failures and arrivals are drawn env by env
from each env's own generator (:mod:`coverage_env.envs.team_state`), so env b draws and
computes what the parallel env seeded alike does, bit for bit:

- ``alive`` (B, n) bool: which agents are in each env's team after the last reset/step;
- ``obs`` (B, n, D): the observations of the live agents, zeros elsewhere; in the step in
  which an agent fails, its row holds its last observation (what the parallel env returns
  for it) and ``failed`` marks it;
- ``state`` (batch shape (B, n)) and ``part`` (a
  :class:`~coverage_env.geometry.batched.BatchedPartition` of n cells per env): an absent
  agent sits at the origin at rest with an empty cell (no vertices, no neighbours, mass,
  centroid, H_i and gradient 0); neighbour indices are possible-agent indices;
- the rewards of a step are (B, n), 0 for absent agents and for an agent in the step it
  fails (as in the parallel env).

A step is atomic over the batch: nothing is written before every group has been evaluated,
and the generators drawn from are put back if one raises (a density that returns NaN), so
the batch is unchanged; the error names the env. A reset of several envs is atomic alike.
Actions of absent agents are ignored (not even checked).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.batch import StepResult, _check_reward_scale, draw_start
from coverage_env.envs.evaluation import Evaluator
from coverage_env.envs.knowledge_state import KnowledgeState
from coverage_env.envs.spec import TaskSpec
from coverage_env.envs.state import Declared
from coverage_env.envs.team_state import arrivals, failures
from coverage_env.geometry.batched import BatchedPartition, _from_partitions, _wrap_one
from coverage_env.geometry.types import Partition
from coverage_env.rewards import RewardContext

__all__ = ["Cells", "TeamBatch", "pad_groups"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]


class Cells(NamedTuple):
    """The per-env and per-agent values of the padded partitions (what the infos and the
    rewards read every step), without the cells' vertices and neighbours: (B,) ``t``,
    ``cost``, ``cost_lower_bound``, ``covering_radius``, ``total_mass``; (B, n) ``mass``,
    ``cost_per_agent``; (B, n, 2) ``points``, ``centroid``, ``gradient`` (zeros for
    absent agents; +inf covering radius where a whole team failed)."""

    t: _F
    cost: _F
    cost_lower_bound: _F
    covering_radius: _F
    total_mass: _F
    mass: _F
    cost_per_agent: _F
    points: _F
    centroid: _F
    gradient: _F

    @classmethod
    def empty(cls, B: int, n: int) -> Cells:
        z = np.zeros
        return cls(z(B), z(B), z(B), np.full(B, np.inf), z(B), z((B, n)), z((B, n)),
                   z((B, n, 2)), z((B, n, 2)), z((B, n, 2)))  # fmt: skip

    def written(self, idx: _I, groups: list[_Group], t: _F) -> Cells:
        """A copy with envs ``idx`` emptied, then the envs of ``groups`` written."""
        out = Cells(*(a.copy() for a in self))
        for a in out[1:]:
            a[idx] = 0.0
        out.covering_radius[idx] = np.inf
        out.t[:] = t
        for g in groups:
            p = g.batch(t)
            E, rows = g.envs, (g.envs[:, None], g.live)
            out.cost[E], out.cost_lower_bound[E] = p.cost, p.cost_lower_bound
            out.covering_radius[E], out.total_mass[E] = p.covering_radius, p.total_mass
            out.mass[rows], out.cost_per_agent[rows] = p.mass, p.cost_per_agent
            out.points[rows], out.centroid[rows], out.gradient[rows] = (
                p.points, p.centroid, p.gradient,
            )  # fmt: skip
        return out


class _Group:
    """The envs ``envs`` (Es,) whose teams have m agents, ``live`` (Es, m) ascending
    possible-agent indices, and their partition: ``part`` (a batch of Es envs) or, for one
    env, the engine's ``single`` Partition."""

    __slots__ = ("envs", "live", "part", "single")

    def __init__(
        self, envs: _I, live: _I, part: BatchedPartition | None, single: Partition | None
    ) -> None:
        self.envs, self.live, self.part, self.single = envs, live, part, single

    def batch(self, t: _F) -> BatchedPartition:
        if self.part is not None:
            return self.part
        assert self.single is not None
        return _wrap_one(self.single, t[self.envs])

    def costs(self) -> tuple[Any, _F, Any, _F, _F]:
        """(cost, cost_per_agent, total_mass, points, centroid): (Es,)-shaped for a batch,
        one env's floats and arrays for a single partition (as the one-env core)."""
        if self.part is None:
            s = self.single
            assert s is not None
            return s.cost, s.cost_per_agent, float(s.mass.sum()), s.points, s.centroid
        p = self.part
        return p.cost, p.cost_per_agent, p.total_mass, p.points, p.centroid

    def env(self, k: int) -> Partition:
        if self.part is None:
            assert self.single is not None
            return self.single
        return self.part.env(k)


def _groups(alive: NDArray[np.bool_]) -> list[tuple[_I, _I]]:
    """The envs (Es,) of each team size m >= 1, ascending, and their live agents (Es, m)."""
    counts = alive.sum(axis=1)
    out = []
    for m in np.unique(counts):
        if m == 0:
            continue
        envs = np.flatnonzero(counts == m)
        out.append((envs, np.nonzero(alive[envs])[1].reshape(envs.size, int(m))))
    return out


def pad_groups(groups: list[_Group], t: _F, B: int, n: int) -> BatchedPartition:
    """The partitions of ``groups`` as one batch of B envs with n cells each: agent
    ``live[k, j]`` of env ``envs[k]`` has cell j of its group's env k, every other agent an
    empty one (see the module docstring); neighbour indices become possible-agent indices.
    An env in no group (its whole team failed) has n empty cells, H_V = 0 and a covering
    radius of +inf."""
    points = np.zeros((B, n, 2))
    centroid = np.zeros((B, n, 2))
    gradient = np.zeros((B, n, 2))
    mass = np.zeros((B, n))
    cost_i = np.zeros((B, n))
    polar = np.zeros((B, n))
    err: _F | None = np.zeros((B, n))
    cost = np.zeros(B)
    lower = np.zeros(B)
    cover = np.full(B, np.inf)
    total = np.zeros(B)
    vcount = np.zeros(B * n, dtype=np.int64)
    vstart = np.zeros(B * n, dtype=np.int64)
    ncount = np.zeros(B * n, dtype=np.int64)
    nstart = np.zeros(B * n, dtype=np.int64)
    verts, nbrs = [], []
    v0 = e0 = 0
    for g in groups:
        p = g.batch(t)
        E, L = g.envs, g.live
        rows = (E[:, None], L)
        points[rows], centroid[rows], gradient[rows] = p.points, p.centroid, p.gradient
        mass[rows], cost_i[rows], polar[rows] = p.mass, p.cost_per_agent, p.polar_moment
        if err is not None and p.integration_error is not None:
            err[rows] = p.integration_error
        else:
            err = None
        cost[E], lower[E], cover[E], total[E] = (
            p.cost, p.cost_lower_bound, p.covering_radius, p.total_mass,
        )  # fmt: skip
        cells = (E[:, None] * n + L).reshape(-1)  # each group cell's padded stacked index
        vcount[cells] = np.diff(p.offsets)
        vstart[cells] = p.offsets[:-1] + v0
        ncount[cells] = np.diff(p.neighbor_offsets)
        nstart[cells] = p.neighbor_offsets[:-1] + e0
        verts.append(p.vertices)
        nbrs.append(cells[p.neighbor_index])
        v0 += p.vertices.shape[0]
        e0 += p.neighbor_index.shape[0]
    offsets = np.concatenate([[0], np.cumsum(vcount)]).astype(np.int64)
    noffsets = np.concatenate([[0], np.cumsum(ncount)]).astype(np.int64)
    vsel = np.repeat(vstart - offsets[:-1], vcount) + np.arange(offsets[-1])
    nsel = np.repeat(nstart - noffsets[:-1], ncount) + np.arange(noffsets[-1])
    all_v = np.concatenate(verts) if verts else np.zeros((0, 2))
    all_n = np.concatenate(nbrs) if nbrs else np.zeros(0, dtype=np.int64)
    return BatchedPartition(
        points=points, t=np.asarray(t, dtype=np.float64).copy(), vertices=all_v[vsel],
        offsets=offsets, mass=mass, centroid=centroid, cost_per_agent=cost_i, cost=cost,
        polar_moment=polar, cost_lower_bound=lower, gradient=gradient, covering_radius=cover,
        total_mass=total, neighbor_index=all_n[nsel].astype(np.int64),
        neighbor_offsets=noffsets, integration_error=err,
    )  # fmt: skip


class TeamBatch(Declared):
    """B envs with changing teams as padded (B, n) arrays, stepped in groups of equal team
    size (see the module docstring). The attributes and methods the vector env reads are
    those of :class:`~coverage_env.envs.batch.BatchCore`: ``rngs``, ``seeds``, ``ready``,
    ``steps``, ``time()``, ``state``, ``part``, ``obs``, ``alive``, ``known``, ``cost0``,
    ``env_configs``, ``exploration_ratio()``, ``env_partition(b)``, ``seed``, ``reset``,
    ``step``."""

    STATE = ("rngs", "seeds", "ready", "steps", "state", "alive", "obs", "cells", "groups",
             "_part", "_cost", "cost0", "env_configs")  # fmt: skip
    SETTINGS = ("config", "task", "num_envs", "obs_dim", "map_dim", "_reward", "_area")
    PARTS = ("evaluator", "knows")

    def __init__(
        self,
        config: core.CoverageConfig,
        task: TaskSpec,
        num_envs: int,
        parallel: bool | None = False,
    ) -> None:
        self.config = config
        self.task = task
        self.num_envs = B = int(num_envs)
        n = task.n_agents
        self.evaluator = Evaluator(config, task, parallel)
        self.obs_dim = self.evaluator.obs_dim
        self.map_dim = 0 if task.maps is None else int(task.maps.flat_size)
        self._reward = config.reward_fn  # type: ignore[attr-defined]
        self._area = float(config.domain.area)
        self.rngs: list[np.random.Generator | None] = [None] * B
        self.seeds: list[int | None] = [None] * B
        self.ready = False
        self.steps = np.zeros(B, dtype=np.int64)
        self.state: AgentState = AgentState.at(np.zeros((B, n, 2)))
        self.alive = np.zeros((B, n), dtype=bool)
        self.obs = np.zeros((B, n, self.map_dim + self.obs_dim), dtype=np.float32)
        self.cells = Cells.empty(B, n)
        self._part: BatchedPartition | None = None  # the padded partitions, when asked for
        self.groups: list[_Group | None] = [None] * B  # env b's group in the last step
        self._cost = np.zeros(B)  # H_V after the last reset/step
        self.cost0 = np.ones(B)  # H_V at the start of each env's episode
        self.env_configs: list[core.CoverageConfig] = [config] * B
        m0 = task.initial_agents.size
        # partial knowledge: one env's maps each (the teams differ in size)
        self.knows: list[KnowledgeState | None] = [
            KnowledgeState(config, task.knowledge, task.maps, 1, m0)
            if task.knowledge.sensed
            else None
            for _ in range(B)
        ]

    # ------------------------------------------------------------------ per-env values
    def time(self) -> _F:
        return np.multiply(self.steps, self.config.dt, dtype=np.float64)

    @property
    def part(self) -> BatchedPartition | None:
        """The padded partitions of all envs (built on first access after a reset/step)."""
        if self._part is None and self.ready:
            self._part = self._padded()
        return self._part

    @property
    def known(self) -> Any:
        """Whether the agents sense the density (None with full knowledge), as the core."""
        k = self.knows[0]
        return None if k is None else k.known

    def exploration_ratio(self) -> _F:
        return np.array([1.0 if k is None else float(k.exploration_ratio()[0]) for k in self.knows])

    def env_partition(self, b: int) -> Partition | None:
        """Env b's partition of its live agents (None when its whole team has failed)."""
        g = self.groups[b]
        if g is None:
            return None
        return g.env(int(np.searchsorted(g.envs, b)))

    def _threaded(self, B: int) -> bool:
        return self.evaluator.threaded(B)

    # ------------------------------------------------------------------ reset
    def seed(self, seeds: list[int | None]) -> None:
        """Seed env b's generator with ``seeds[b]`` (None: keep an existing generator,
        else fresh entropy)."""
        for b, s in enumerate(seeds):
            if s is not None or self.rngs[b] is None:
                self.rngs[b], self.seeds[b] = seeding.np_random(s)

    def reset(self, idx: NDArray[np.intp] | None = None, given: Any = None) -> None:
        """Start new episodes in envs ``idx`` (all when None); ``given``: None or (B, m, 2)
        starting positions of the team present at reset. Atomic over the batch."""
        B = self.num_envs
        idx = np.arange(B) if idx is None else np.asarray(idx, dtype=np.intp)
        if not self.ready and idx.size != B:
            raise ValueError("the first reset must reset every env")
        if idx.size == 0:
            return
        task, cfg = self.task, self.config
        live0 = task.initial_agents
        m = live0.size
        saved = [(b, r.bit_generator.state) for b in idx if (r := self.rngs[int(b)]) is not None]
        try:
            configs = list(self.env_configs)
            pos = np.empty((idx.size, m, 2))
            heads = np.zeros((idx.size, m))
            for k, b in enumerate(idx):
                b = int(b)
                try:
                    if task.density_sampler is not None:
                        rng = self.rngs[b]
                        assert rng is not None
                        configs[b] = replace(cfg, density=task.density_sampler(rng), phi_scale=-1.0)
                    p, h = draw_start(
                        cfg, task, self.rngs[b], b, None if given is None else given[b]
                    )
                except ValueError as err:
                    raise ValueError(f"env {b}: {err}") from None
                pos[k] = p
                if h is not None:
                    heads[k] = h
            fresh = AgentState.at(pos, headings=heads)
            live = np.broadcast_to(live0, (idx.size, m))
            group, obs = self._evaluate(fresh, np.zeros(idx.size), configs, idx, live)
            cost, cost_i, mass, _, _ = group.costs()
            _check_reward_scale(
                cost_i.shape[-1], mass, cfg.domain.area, lambda k: f"env {int(idx[k])}: "
            )
        except Exception:
            for b, st in saved:
                self.rngs[int(b)].bit_generator.state = st  # type: ignore[union-attr]
            raise
        # nothing below can fail
        knows = list(self.knows)
        obs = self._sensed(obs, fresh, group, knows, configs, None)
        self.env_configs = configs
        self.knows = knows
        self.cost0 = self.cost0.copy()
        self.cost0[idx] = cost
        self._cost = self._cost.copy()
        self._cost[idx] = cost
        self.state = self._written(self.state, idx, live, fresh)
        alive = self.alive.copy()
        alive[idx] = False
        alive[idx[:, None], live] = True
        self.alive = alive
        o = self.obs.copy()
        o[idx] = 0.0
        o[idx[:, None], live] = obs
        self.obs = o
        steps = self.steps.copy()
        steps[idx] = 0
        self.steps = steps
        groups = list(self.groups)
        for b in idx:
            groups[int(b)] = group
        self.groups = groups
        self.cells = self.cells.written(idx, [group], self.time())
        self._part = None
        self.ready = True

    # ------------------------------------------------------------------ step
    def step(self, actions: _F) -> StepResult:
        """One step of every env under ``actions`` (B, n, 2) (rows of absent agents are
        ignored): rewards (B, n), terminated and truncated (B,) (an env whose whole team
        has failed is terminated), ``failed`` (B, n) the agents that failed in this step
        (None if none did). Atomic over the batch."""
        if not self.ready:
            raise ValueError("step() called before reset()")
        task, cfg = self.task, self.config
        B, n = self.num_envs, task.n_agents
        alive = self.alive
        finite = np.isfinite(actions)
        bad = alive if finite.all() else alive & ~finite.all(axis=2)
        if not finite.all() and bad.any():  # every env's actions, before any env moves
            b, i = (int(x) for x in np.argwhere(bad)[0])
            raise ValueError(
                f"action of env {b}, agent {task.possible_agents[i]!r} is not "
                f"finite: {actions[b, i].tolist()}"
            )
        steps = self.steps + 1
        t = np.multiply(steps, cfg.dt, dtype=np.float64)
        s = self.state
        pos, vel, head = np.zeros((B, n, 2)), np.zeros((B, n, 2)), np.zeros((B, n))
        before = _groups(alive)
        for envs, live in before:  # the move, by team size
            rows = (envs[:, None], live)
            sub = AgentState(s.positions[rows], s.velocities[rows], s.headings[rows])
            moved, _ = core.advance_batch(cfg, sub, actions[rows])
            pos[rows], vel[rows], head[rows] = moved.positions, moved.velocities, moved.headings
        new_alive = alive
        draws = task.failure_prob > 0 or task.has_arrivals
        saved = [(r, r.bit_generator.state) for r in self.rngs if r is not None] if draws else []
        try:
            if task.failure_prob > 0 or any(
                int(k) in task.failure_schedule for k in np.unique(steps)
            ):
                new_alive = alive.copy()
                for b in range(B):
                    lv = np.flatnonzero(alive[b])
                    f = failures(task, int(steps[b]), lv, self.rngs[b])
                    if f.any():
                        gone = lv[f]
                        new_alive[b, gone] = False
                        pos[b, gone], vel[b, gone], head[b, gone] = 0.0, 0.0, 0.0
            if task.has_arrivals:
                for b in range(B):
                    if not task.arrival_schedule.get(int(steps[b])):
                        continue
                    lv = np.flatnonzero(new_alive[b])
                    one = AgentState(pos[b, lv][None], vel[b, lv][None], head[b, lv][None])
                    joined = arrivals(task, cfg, int(steps[b]), lv, one, self.rngs[b])
                    if joined is not None:
                        grown, _, lv2 = joined
                        if new_alive is alive:
                            new_alive = alive.copy()
                        new_alive[b, lv2[0]] = True
                        pos[b, lv2[0]] = grown.positions[0]
                        vel[b, lv2[0]] = grown.velocities[0]
                        head[b, lv2[0]] = grown.headings[0]
            new = AgentState(pos, vel, head)
            try:
                evaluated = [
                    (envs, live, *self._evaluate(_rows(new, envs, live), t[envs],
                                                 self.env_configs, envs, live))
                    for envs, live in (before if new_alive is alive else _groups(new_alive))
                ]  # fmt: skip
            except ValueError:
                self._first_error(new, new_alive, t)
                raise
        except Exception:
            for r, st in saved:
                r.bit_generator.state = st
            raise
        # nothing below can fail
        prev = self.cells
        rewards = np.zeros((B, n))
        terminated = np.asarray(~new_alive.any(axis=1))  # a team that has all failed
        cost = self._cost.copy()
        obs = np.zeros_like(self.obs)
        groups: list[_Group | None] = [None] * B
        knows = list(self.knows)
        for envs, live, group, gobs in evaluated:
            c, ci, mass, points, centroid = group.costs()
            rows = (envs[:, None], live)
            ctx = None
            if self._reward.needs_context:
                was = alive[rows]  # an arrival counts as not having moved, gradient 0
                now = pos[rows]
                prev_p = np.where(was[..., None], self.state.positions[rows], now)
                grad = np.where(was[..., None], prev.gradient[rows], 0.0)
                if group.part is None:
                    ctx = RewardContext(prev_points=prev_p[0], points=now[0], prev_gradient=grad[0])
                else:
                    ctx = RewardContext(prev_points=prev_p, points=now, prev_gradient=grad)
            prev_c = self._cost[envs]
            rew = core.batch_rewards(
                self._reward, c, ci, mass, self._area, prev_c[0] if group.part is None else prev_c,
                ctx,
            )  # fmt: skip
            rew = np.asarray(rew, dtype=np.float64)
            if group.part is None:
                rew = rew[None]
            rewards[rows] = rew if rew.ndim == 2 else rew[:, None]
            cost[envs] = c
            tol = task.terminate_on_convergence
            if tol is not None:
                done = core.converged_batch(points, centroid, tol, cfg.domain.diameter)
                terminated[envs] = done
            gobs = self._sensed(gobs, new, group, knows, self.env_configs, alive)
            obs[rows] = gobs
            for e in envs:
                groups[int(e)] = group
        for out_b in np.flatnonzero(~new_alive.any(axis=1)):
            k = knows[int(out_b)]
            if k is not None and k.known.shape[1]:
                k = knows[int(out_b)] = _copy_know(k)
                k.drop_team()
        failed = alive & ~new_alive
        if failed.any():  # an agent's row holds its last observation in the step it fails
            obs[failed] = self.obs[failed]
        self.state, self.alive, self.obs, self.steps = new, new_alive, obs, steps
        self._cost, self.groups, self.knows = cost, groups, knows
        self.cells = Cells.empty(B, n).written(
            np.zeros(0, dtype=np.intp), [e[2] for e in evaluated], t
        )
        self._part = None
        truncated = steps >= task.max_cycles
        return StepResult(rewards, terminated, truncated, failed if failed.any() else None)

    # ------------------------------------------------------------------ helpers
    def _evaluate(
        self,
        state: AgentState,
        t: _F,
        configs: list[core.CoverageConfig],
        envs: _I,
        live: _I,
    ) -> tuple[_Group, NDArray[np.float32]]:
        """The partition and observations of the envs ``envs`` (one team size)."""
        try:
            part, single, obs = self.evaluator.evaluate(state, t, configs, envs, live)
        except ValueError as err:
            msg = str(err)
            if envs.size == 1 and not msg.startswith("env "):
                raise ValueError(f"env {int(envs[0])}: {msg}") from None
            raise
        return _Group(envs, np.asarray(live), part, single), obs

    def _first_error(self, new: AgentState, alive: NDArray[np.bool_], t: _F) -> None:
        """Raise the error of the first env (in env order) whose evaluation fails, naming
        it: one env at a time, as the envs would be stepped alone (an error path only)."""
        for b in range(self.num_envs):
            live = np.flatnonzero(alive[b])[None]
            if live.size:
                envs = np.array([b])
                self._evaluate(_rows(new, envs, live), t[envs], self.env_configs, envs, live)

    def _sensed(
        self,
        obs: NDArray[np.float32],
        new: AgentState,
        group: _Group,
        knows: list[KnowledgeState | None],
        configs: list[core.CoverageConfig],
        before: NDArray[np.bool_] | None,
    ) -> NDArray[np.float32]:
        """Under partial knowledge, each env of ``group`` senses (its maps follow its team
        from ``before``, the alive mask before the step; None: a reset) and its
        observations read its maps (``knows[b]`` replaced by an updated copy); ``obs``
        itself otherwise."""
        if self.knows[0] is None:
            return obs
        out = []
        for k, b in enumerate(group.envs):
            b = int(b)
            kn = _copy_know(knows[b])  # type: ignore[arg-type]
            live = group.live[k]
            if before is None:
                kn.reset(np.zeros(1, dtype=np.intp), [configs[b]], live.size)
            else:
                old = np.flatnonzero(before[b])
                if old.size != live.size or not np.array_equal(old, live):
                    at = np.minimum(np.searchsorted(old, live), max(old.size - 1, 0))
                    hit = old[at] == live if old.size else np.zeros(live.size, dtype=bool)
                    kn.follow_team(np.where(hit, at, -1).astype(np.int64))
            if before is None:  # at a reset, new's rows are the group's rows
                one = AgentState(
                    new.positions[k : k + 1], new.velocities[k : k + 1], new.headings[k : k + 1]
                )
            else:  # after a step, new is padded (B, n): env b's live agents
                rows = (np.full((1, live.size), b), live[None])
                one = AgentState(new.positions[rows], new.velocities[rows], new.headings[rows])
            kn.sense(one.positions, np.zeros(1, dtype=np.intp))
            single = group.env(k)
            out.append(
                kn.observe(
                    obs[k : k + 1].copy(), one, np.zeros(1, dtype=np.intp), None, single, None,
                    self._threaded,
                )[0]
            )  # fmt: skip
            knows[b] = kn
        return np.stack(out)

    def _written(self, s: AgentState, idx: _I, live: _I, fresh: AgentState) -> AgentState:
        """``s`` with envs ``idx`` at rest at the origin but for agents ``live`` at
        ``fresh`` (new arrays)."""
        p, v, h = s.positions.copy(), s.velocities.copy(), s.headings.copy()
        p[idx], v[idx], h[idx] = 0.0, 0.0, 0.0
        rows = (idx[:, None], live)
        p[rows], v[rows], h[rows] = fresh.positions, fresh.velocities, fresh.headings
        return AgentState(p, v, h)

    def _padded(self) -> BatchedPartition:
        unique: dict[int, _Group] = {}
        for g in self.groups:
            if g is not None:
                unique[id(g)] = g
        # a group may hold envs that were reset since (their rows are another group's)
        groups = []
        for g in unique.values():
            keep = np.array([self.groups[int(b)] is g for b in g.envs])
            if not keep.any():
                continue
            if keep.all():
                groups.append(g)
            else:
                groups.append(_subgroup(g, np.flatnonzero(keep), self.time()))
        return pad_groups(groups, self.time(), self.num_envs, self.task.n_agents)


def _rows(s: AgentState, envs: _I, live: _I) -> AgentState:
    """The agents ``live`` (Es, m) of the envs ``envs`` of a padded state, (Es, m)."""
    r = (envs[:, None], live)
    return AgentState(s.positions[r], s.velocities[r], s.headings[r])


def _subgroup(g: _Group, rows: _I, t: _F) -> _Group:
    """The envs ``rows`` of group ``g`` as a group of their own (the others were reset)."""
    if g.part is None:
        return g
    parts = [g.part.env(int(k)) for k in rows]
    return _Group(g.envs[rows], g.live[rows], _from_partitions(parts, g.part.t[rows]), None)


def _copy_know(k: KnowledgeState) -> KnowledgeState:
    """A copy of a one-env knowledge state whose arrays the copy may write in place."""
    c = object.__new__(KnowledgeState)
    c.__dict__.update(vars(k))
    for name in KnowledgeState.STATE:
        setattr(c, name, getattr(k, name).copy())
    return c
