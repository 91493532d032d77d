"""The simulation core: B coverage environments of n agents each, as arrays.

Every env front-end is this core plus its own I/O: the PettingZoo parallel env
(:class:`~coverage_env.envs.voronoi_coverage.VoronoiCoverageEnv`) is the core at B = 1 plus
per-agent dicts, the vector env (:class:`~coverage_env.vector.VectorCoverageEnv`) is the
core plus auto-reset, and the centralized Gymnasium twin and the SB3 bridges sit on those.
One step of the core does, for all B envs at once::

    actions (B, m, 2)  -> check + move        (core.advance_batch: one compiled call)
                       -> failures            (alive mask; B = 1)
                       -> partition           (geometry.batched.batched_partition, or the
                                               engine itself at B = 1)
                       -> sensing             (core.sense; limited-range cells)
                       -> observations        (core.observe on the stacked agents)
                       -> rewards             (core.batch_rewards: the one formula)
                       -> convergence         (core.converged_batch: the one rule)

and commits the new state only once everything has succeeded, so a step that raises (a
non-finite action, a density that returns NaN) leaves every array, the step counters and the
generators exactly as they were. Resets draw starting positions with
:func:`coverage_env.envs.core.initial_positions` from each env's own generator (the one
reset draw), seeded by the rule of :func:`coverage_env.envs.spec.check_seed`. Threads: the
core alone decides (:meth:`BatchCore.threaded`) and tells the geometry.

State
-----
``state`` is the :class:`~coverage_env.dynamics.AgentState` of the live agents, batch shape
(B, m); ``live`` (B, m) int64 their indices into the n possible agents (with failures, B = 1,
m shrinks as agents fail: failures are the mask ``alive``, ``alive[b, live[b]] = True``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, NamedTuple, cast

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.spec import TaskSpec
from coverage_env.geometry.batched import (
    PARALLEL_MIN_AGENTS,
    BatchedPartition,
    _from_partitions,
    _wrap_one,
    batched_partition,
    concat_batches,
    num_threads,
    run_on_threads,
)
from coverage_env.geometry.types import Partition
from coverage_env.knowledge import (
    Raster,
    communication_graph,
    mask_patch,
    merge_maps,
    raster_centroids,
    sense,
)
from coverage_env.observations import build_maps, observation_layout
from coverage_env.rewards import RewardContext

__all__ = ["BatchCore", "StepResult"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]


class StepResult(NamedTuple):
    """What one core step produced (the new state is in the core): ``rewards`` (B,), the
    common reward of each env (``"team"``, ``"improvement"``), or (B, m) per agent
    (``"local"``, ``"difference"``), m the agents alive after the step; ``terminated`` and
    ``truncated`` (B,) bool; ``failed``, the (m_before,) bool mask of the agents of env 0
    that failed in this step (None when none did); ``failed_obs``, their last
    observations; ``prev_live``, the live indices before the step (None when the team did
    not change); ``arrived``, the indices of the agents that joined in it (None: none)."""

    rewards: _F
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    failed: NDArray[np.bool_] | None = None
    failed_obs: NDArray[np.float32] | None = None
    prev_live: _I | None = None
    arrived: _I | None = None


class BatchCore:
    """State and step of B coverage environments (see the module docstring).

    Parameters
    ----------
    config : the step's constants. task : the episode rules.
    num_envs : B >= 1 (failures need B = 1).
    parallel : threads over envs: None (from :data:`PARALLEL_MIN_AGENTS` agents per
        batch), True or False.
    """

    def __init__(
        self,
        config: core.CoverageConfig,
        task: TaskSpec,
        num_envs: int = 1,
        *,
        parallel: bool | None = None,
    ) -> None:
        if (task.has_failures or task.has_arrivals) and num_envs != 1:
            raise ValueError(
                "agent failures and arrivals (failure_schedule, failure_prob, "
                "arrival_schedule) need num_envs = 1: a fixed (B, n) layout cannot lose or "
                "gain agents"
            )
        self.config = config
        self.task = task
        self.num_envs = int(num_envs)
        self.parallel = parallel
        self.rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self.seeds: list[int | None] = [None] * self.num_envs
        self.ready = False
        n = task.n_agents
        self.state: AgentState = AgentState.at(np.zeros((self.num_envs, n, 2)))
        self._initial = task.initial_agents  # present at reset (all but the arrivals)
        self.live: _I = np.broadcast_to(self._initial, (self.num_envs, self._initial.size))
        self._part: BatchedPartition | None = None
        self.single: Partition | None = None  # B = 1: env 0's partition itself
        self._cost: Any = np.zeros(self.num_envs)  # H_V after the last step (a float at B = 1)
        self._no_termination = np.zeros(self.num_envs, dtype=bool)
        self._no_termination.flags.writeable = False
        self._failures_possible = task.has_failures
        self._team_changes = task.has_failures or task.has_arrivals  # B = 1
        self._single_mass: tuple[Any, float] = (None, 0.0)
        self._reward = config.reward_fn  # type: ignore[attr-defined]
        self._needs_context = bool(self._reward.needs_context)
        # the batched partition serves f = d^2 and one density for all envs
        # ... and no weights (a power partition is computed per env)
        self._one_at_a_time = (
            task.density_sampler is not None
            or not config.performance.is_d2
            or config.weights is not None
        )
        self._area = float(config.domain.area)
        self._tol_converged = task.terminate_on_convergence
        self.obs_dim = int(core.observation_size(config.observation))
        # egocentric maps (observation="maps"/"maps_flat"): the first map_dim entries of obs
        self.maps = task.maps
        self.map_dim = 0 if task.maps is None else task.maps.flat_size
        self.obs = np.zeros((self.num_envs, n, self.map_dim + self.obs_dim), dtype=np.float32)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        # compute minimum enclosing circles and rates too (what agent views read; B = 1)
        self.full_partition = False
        self.single_full = False  # whether self.single has them
        # B = 1: (positions array, t, SensedCells) of the last evaluation
        self.last_sensed: tuple[Any, float, Any] | None = None
        # each env's constants: the shared config, or with a density drawn for its episode
        self.env_configs: list[core.CoverageConfig] = [config] * self.num_envs
        self.cost0 = np.ones(self.num_envs)  # H_V at the start of each env's episode
        # partial knowledge: each agent's map of where it has sensed the density
        self.knowledge = task.knowledge
        self.raster: Raster | None = None
        self.known: NDArray[np.bool_] | None = None
        self.phi_px = np.zeros((self.num_envs, 0, 0))
        if self.knowledge.sensed:
            self.raster = Raster.of(config.domain, self.knowledge.resolution)
            H, W = self.raster.shape
            self.known = np.zeros((self.num_envs, self._initial.size, H, W), dtype=bool)
            self.team_known = np.zeros((self.num_envs, H, W), dtype=bool)
            self.phi_px = np.zeros((self.num_envs, H, W))
            self.explored = np.zeros(self.num_envs)  # mass the team has sensed
            self.total_px = np.ones(self.num_envs)  # mass on the raster
            self.phi_max = np.ones(self.num_envs)  # largest phi on the raster (maps' scale)
        # one env, a fixed team, full knowledge: step() takes the short path (_step_one)
        self._one_fixed = self.num_envs == 1 and not self._team_changes and self.known is None

    # ------------------------------------------------------------------ properties
    @property
    def part(self) -> BatchedPartition | None:
        """The true partitions of all envs (at B = 1 a batch of one wrapped around
        :attr:`single` on first access)."""
        if self._part is None and self.single is not None:
            s = self.single
            self._part = _wrap_one(s, np.array([s.t]))
        return self._part

    @part.setter
    def part(self, value: BatchedPartition | None) -> None:
        self._part = value

    def _costs(self, part: BatchedPartition | None, single: Partition | None) -> tuple:
        """(cost, cost_per_agent, total_mass, points, centroid) of a step's partitions:
        (B,), (B, m), (B,), (B, m, 2), (B, m, 2) arrays, or for one env (``part`` None) the
        same without the B axis (floats for the scalars): the rewards and the convergence
        rule take either, and no batch of one is built at B = 1."""
        if part is None:
            assert single is not None
            summed, mass = self._single_mass
            return (
                single.cost,
                single.cost_per_agent,
                mass if summed is single else float(single.mass.sum()),
                single.points,
                single.centroid,
            )
        return part.cost, part.cost_per_agent, part.total_mass, part.points, part.centroid

    @property
    def n_live(self) -> int:
        return int(self.state.positions.shape[1])

    @property
    def alive(self) -> NDArray[np.bool_]:
        """(B, n) bool: which possible agents are alive."""
        out = np.zeros((self.num_envs, self.task.n_agents), dtype=bool)
        for b in range(self.num_envs):
            out[b, self.live[b]] = True
        return out

    def time(self) -> _F:
        return np.multiply(self.steps, self.config.dt, dtype=np.float64)

    def threaded(self, B: int) -> bool:
        """The one threading rule: split work over B envs on threads?"""
        if B <= 1 or num_threads() <= 1:
            return False
        if self.parallel is None:
            return B * self.task.n_agents >= PARALLEL_MIN_AGENTS
        return bool(self.parallel)

    def where(self, b: int) -> str:
        """How messages name env b ("" for a single env)."""
        return "" if self.num_envs == 1 else f"env {b}: "

    # ------------------------------------------------------------------ reset
    def seed(self, seeds: list[int | None]) -> None:
        """Seed env b's generator with ``seeds[b]`` (None: keep an existing generator,
        else fresh entropy): Gymnasium's rule."""
        for b, s in enumerate(seeds):
            if s is not None or self.rngs[b] is None:
                self.rngs[b], seed_used = seeding.np_random(s)
                self.seeds[b] = seed_used

    def draw(self, b: int, given: _F | None) -> tuple[_F, _F | None]:
        """The one reset draw: starting positions (m, 2) and headings of env b (m agents
        present at reset: n without the scheduled arrivals)."""
        cfg, task = self.config, self.task
        n = self._initial.size
        rng = self.rngs[b]
        if rng is None:  # pragma: no cover - seed() gives every env a generator
            raise RuntimeError(f"env {b} has no generator")
        if given is not None:
            from coverage_env.envs.spec import check_positions

            p = check_positions(cfg.domain, given, n, cfg.min_separation)
        else:
            p = task.start.sample(cfg.domain, n, rng, cfg.min_separation)
            if not isinstance(
                task.start, (core.UniformStart, core.ClusteredStart, core.FixedStart)
            ):
                from coverage_env.envs.spec import check_positions

                p = check_positions(cfg.domain, p, n, cfg.min_separation)
        heads = rng.uniform(-np.pi, np.pi, n) if cfg.dynamics.name == "unicycle" else None
        return p, heads

    def reset(self, idx: NDArray[np.intp] | None = None, given: Any = None) -> None:
        """Start new episodes in envs ``idx`` (all when None). ``given``: None or, per env
        in the whole batch, (B, n, 2) starting positions (rows of other envs unused)."""
        B, n = self.num_envs, self._initial.size
        idx = np.arange(B) if idx is None else np.asarray(idx, dtype=np.intp)
        if idx.size == 0:
            return
        if not self.ready and idx.size != B:
            raise ValueError("the first reset must reset every env")
        pos = np.empty((idx.size, n, 2))
        heads = np.zeros((idx.size, n))
        configs = list(self.env_configs)
        for k, b in enumerate(idx):
            try:
                if self.task.density_sampler is not None:
                    rng = self.rngs[int(b)]
                    assert rng is not None
                    configs[b] = replace(
                        self.config, density=self.task.density_sampler(rng), phi_scale=-1.0
                    )
                p, h = self.draw(int(b), None if given is None else given[b])
            except ValueError as err:
                raise ValueError(f"{self.where(int(b))}{err}") from None
            pos[k] = p
            if h is not None:
                heads[k] = h
        fresh = AgentState.at(pos, headings=heads)
        old_configs, self.env_configs = self.env_configs, configs
        try:
            part, single, obs = self.evaluate(fresh, np.zeros(idx.size), idx)
        except Exception:
            self.env_configs = old_configs
            raise
        costs = self._costs(part, single)
        try:
            _check_reward_scale(
                costs[1].shape[-1], costs[2], self.config.domain.area,
                lambda k: self.where(int(idx[k])),
            )  # fmt: skip
        except ValueError:
            self.env_configs = old_configs
            raise
        cost0 = costs[0]
        self.cost0[idx] = cost0
        if part is None and (self.ready and idx.size != B):
            assert single is not None
            part = _wrap_one(single, np.zeros(1))
        if self.known is not None:
            if self.known.shape[1] != n:  # the team changed size in the last episode (B = 1)
                self.known = np.zeros((B, n, *self.known.shape[2:]), dtype=bool)
            self.known[idx] = False
            self.team_known[idx] = False
            self.explored[idx] = 0.0
            for b in idx:
                self.phi_px[b] = self._phi_pixels(configs[b])
                self.total_px[b] = float(self.phi_px[b].sum())
                self.phi_max[b] = float(self.phi_px[b].max())
            self._sense(fresh.positions, idx)
            self._mask_patch(obs, fresh, idx)
            self._mask_mass_centroid(obs, fresh, idx, part, single)
            obs = self._with_maps(obs, fresh, idx)
        if not self.ready or idx.size == B:
            self._cost = cost0 if part is None else part.cost
            self.state, self.part, self.single, self.obs = fresh, part, single, obs
            self.live = np.broadcast_to(self._initial, (B, n))
            self.steps = np.zeros(B, dtype=np.int64)
            self.ready = True
            return
        s = self.state
        p2, v2, h2 = s.positions.copy(), s.velocities.copy(), s.headings.copy()
        p2[idx], v2[idx], h2[idx] = fresh.positions, fresh.velocities, fresh.headings
        self.state = AgentState(p2, v2, h2)
        obs2 = self.obs.copy()
        obs2[idx] = obs
        self.obs = obs2
        assert self.part is not None and part is not None
        self.part = _merge(self.part, part, idx)
        self._cost = self.part.cost
        steps = self.steps.copy()
        steps[idx] = 0
        self.steps = steps

    # ------------------------------------------------------------------ snapshots
    # the arrays that reset and step write in place (everything else they replace)
    _IN_PLACE = ("cost0", "known", "team_known", "explored", "phi_px", "total_px", "phi_max")

    def snapshot(self) -> tuple[dict[str, Any], list[Any]]:
        """Everything :meth:`restore` needs to put the core back as it is now, generators
        included (copies of the arrays written in place; the rest is replaced, not
        written, by reset and step)."""
        d = dict(self.__dict__)
        d["rngs"] = list(self.rngs)
        for k in self._IN_PLACE:
            if isinstance(d.get(k), np.ndarray):
                d[k] = d[k].copy()
        return d, [None if r is None else r.bit_generator.state for r in self.rngs]

    def restore(self, snap: tuple[dict[str, Any], list[Any]]) -> None:
        """Back to the state of :meth:`snapshot`."""
        d, rng_states = snap
        self.__dict__.clear()
        self.__dict__.update(d)
        self.rngs = list(d["rngs"])
        for r, st in zip(self.rngs, rng_states):
            if r is not None:
                r.bit_generator.state = st

    # ------------------------------------------------------------------ step
    def step(self, actions: _F, names: list[str] | None = None) -> StepResult:
        """Advance every env one step under ``actions`` (B, m, 2) float64; the state is
        replaced only when everything succeeded. ``names``: the live agents' names of env
        0 (B = 1), for messages."""
        if not self.ready:
            raise ValueError("step() called before reset()")
        cfg, task = self.config, self.task
        B = self.num_envs
        new, bad = core.advance_batch(cfg, self.state, actions)
        if bad >= 0:
            b, i = divmod(bad, self.n_live)
            who = names[i] if names is not None else f"agent_{int(self.live[b][i])}"
            raise ValueError(
                f"action of {'' if B == 1 else f'env {b}, agent '}{who!r} is not finite: "
                f"{actions[b, i].tolist()}"
            )
        steps = self.steps + 1
        if self._one_fixed:
            return self._step_one(new, steps)
        t = np.multiply(steps, cfg.dt, dtype=np.float64)
        prev_cost = self._cost
        rng_state = None
        fail = keep = None
        src: _I | None = None  # row of each agent after the step in the state before it
        live = self.live
        if self._team_changes:  # B = 1
            rng = self.rngs[0]
            assert rng is not None
            rng_state = rng.bit_generator.state
        try:
            if self._failures_possible:
                fail = self._failures(int(steps[0]))
                if fail.any():
                    keep = np.flatnonzero(~fail)
                    new, src, live = new.take(keep), keep, live[:, keep]
            if self.task.has_arrivals:
                joined = self._arrivals(int(steps[0]), live[0], new)
                if joined is not None:
                    new, rows, live = joined
                    src = rows if src is None else _compose_rows(src, rows)
            if live.shape[1] == 0:  # the whole team is gone
                return self._all_failed(new, fail, steps)
            part, single, obs = self.evaluate(new, t, live=live)
        except Exception:
            if rng_state is not None:
                self.rngs[0].bit_generator.state = rng_state  # type: ignore[union-attr]
            raise
        # nothing below can fail
        cost, cost_i, mass, points, centroid = self._costs(part, single)
        ctx = self._context(new.positions, src, part is None)
        rew = core.batch_rewards(self._reward, cost, cost_i, mass, self._area, prev_cost, ctx)
        if part is None:  # one env: back to the batch shapes of StepResult
            rew = rew[None] if isinstance(rew, np.ndarray) else np.array([rew])
        failed_obs = prev_live = arrived = None
        if src is not None:  # the team changed (B = 1)
            prev_live = self.live[0]
            if fail is not None and fail.any():
                failed_obs = self.obs[0][fail]
            arrived = np.setdiff1d(live[0], prev_live)
            self.live = live
            if self.known is not None:
                # survivors keep their maps, newcomers start with empty ones
                blank = np.zeros((src.size, *self.known.shape[2:]), dtype=bool)
                self.known = _rows(self.known[0], src, blank)[None]
            if rew.ndim == 1:  # every agent gets the common value (an (1, m) array)
                rew = np.repeat(rew[:, None], src.size, axis=1)
        if self.known is not None:  # the maps change in place
            envs = np.arange(B)
            self._sense(new.positions, envs)
            self._mask_patch(obs, new, envs)
            self._mask_mass_centroid(obs, new, envs, part, single)
            obs = self._with_maps(obs, new, envs)
        self.state, self._part, self.single, self.obs, self.steps = new, part, single, obs, steps
        self._cost = cost
        done = (
            self._no_termination
            if self._tol_converged is None
            else self._terminated(points, centroid)
        )
        return StepResult(
            rew,
            done,
            steps >= task.max_cycles,
            None if keep is None else fail,
            failed_obs,
            prev_live,
            None if arrived is None or arrived.size == 0 else arrived,
        )

    def _step_one(self, new: AgentState, steps: _I) -> StepResult:
        """:meth:`step` for one env whose team does not change, under full knowledge (the
        parallel env's usual case): the same calls without the batch bookkeeping."""
        t = float(steps[0]) * self.config.dt
        _, part, obs = self._evaluate_one(new, t, self.env_configs[0], self._initial)
        cost = part.cost
        ctx = self._context(new.positions, None, True) if self._needs_context else None
        rew = core.batch_rewards(
            self._reward, cost, part.cost_per_agent, self._single_mass[1], self._area,
            self._cost, ctx,
        )  # fmt: skip
        self.state, self._part, self.single, self.obs, self.steps = new, None, part, obs, steps
        self._cost = cost
        done = (
            self._no_termination
            if self._tol_converged is None
            else self._terminated(part.points, part.centroid)
        )
        return StepResult(
            rew[None] if isinstance(rew, np.ndarray) else np.array([rew]),
            done,
            steps >= self.task.max_cycles,
        )

    def _context(self, points: _F, src: _I | None, one: bool) -> RewardContext | None:
        """What a reward that needs it reads: positions before/after and the gradient of
        H_V before the step (``src``: the row before the step of each agent after it, -1
        for an arrival, which counts as not having moved, gradient 0); without the B axis
        when ``one`` (the rewards then get one env's values)."""
        if not self.config.reward_fn.needs_context:  # type: ignore[attr-defined]
            return None
        if one:
            assert self.single is not None
            prev_p, grad, pts = self.state.positions[0], self.single.gradient, points[0]
            if src is not None:
                prev_p, grad = _rows(prev_p, src, pts), _rows(grad, src, np.zeros_like(pts))
            return RewardContext(prev_points=prev_p, points=pts, prev_gradient=grad)
        part = self.part
        assert part is not None  # B > 1: the team never changes
        prev_p, grad = self.state.positions, part.gradient
        return RewardContext(prev_points=prev_p, points=points, prev_gradient=grad)

    def _terminated(self, points: _F, centroid: _F) -> NDArray[np.bool_]:
        tol = self.task.terminate_on_convergence
        if tol is None:
            return self._no_termination
        done = core.converged_batch(points, centroid, tol, self.config.domain.diameter)
        return done if done.ndim else done[None]

    def _failures(self, step: int) -> NDArray[np.bool_]:
        """Mask (m,) of env 0's live agents that fail in the step numbered ``step``."""
        task = self.task
        live = self.live[0]
        fail = np.zeros(live.size, dtype=bool)
        sched = task.failure_schedule.get(step)
        if sched:
            fail |= np.isin(live, sched)
        if task.failure_prob > 0:
            rng = self.rngs[0]
            assert rng is not None
            fail |= rng.random(live.size) < task.failure_prob
        return fail

    def _arrivals(self, step: int, live: _I, state: AgentState) -> tuple[AgentState, _I, _I] | None:
        """The agents of env 0 that join in the step numbered ``step``: None if none, else
        the new state (B = 1, rows in ascending agent index), ``src`` (each row's row in
        ``state``, -1 for a newcomer) and the new live indices (1, m). Newcomers start at
        their scheduled position (None: uniform in Q, from env 0's generator) at rest, a
        unicycle with a uniform heading."""
        group = self.task.arrival_schedule.get(step)
        if not group:
            return None
        cfg = self.config
        rng = self.rngs[0]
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
        heads = (
            rng.uniform(-np.pi, np.pi, idx.size)
            if cfg.dynamics.name == "unicycle"
            else np.zeros(idx.size)
        )
        all_live = np.concatenate([live, idx])
        order = np.argsort(all_live, kind="stable")
        src = np.concatenate([np.arange(live.size), np.full(idx.size, -1)])[order]
        cat = AgentState(
            np.concatenate([state.positions[0], pos])[order][None],
            np.concatenate([state.velocities[0], np.zeros((idx.size, 2))])[order][None],
            np.concatenate([state.headings[0], heads])[order][None],
        )
        return cat, src, all_live[order][None]

    def _all_failed(self, new: AgentState, fail: Any, steps: _I) -> StepResult:
        """The step in which the last agents of env 0 fail: nothing is partitioned any
        more (``part`` None, no observations)."""
        failed_obs, prev_live = self.obs[0][fail], self.live[0]
        self.state, self.obs, self.steps = new, self.obs[:, :0], steps
        self.live = prev_live[:0][None]
        if self.known is not None:
            self.known = self.known[:, :0]
        self.part, self.single = None, None
        return StepResult(
            rewards=np.zeros((1, 0)),
            terminated=np.zeros(1, dtype=bool),
            truncated=steps >= self.task.max_cycles,
            failed=fail,
            failed_obs=failed_obs,
            prev_live=prev_live,
        )

    # ------------------------------------------------------------------ evaluation
    def evaluate(
        self,
        state: AgentState,
        t: _F,
        envs: NDArray[np.intp] | None = None,
        live: _I | None = None,
    ) -> tuple[BatchedPartition | None, Partition | None, NDArray[np.float32]]:
        """Partitions and observations of the envs of ``state`` (batch (Bs, m)) at times
        ``t`` (Bs,): ``(batched partition, None, observations)``, or, for Bs = 1,
        ``(None, the Partition, observations)``. ``envs`` (Bs,): which envs the rows are
        (all, in order, when None); ``live`` (Bs, m): which agents (None: the team at
        reset)."""
        cfg = self.config
        Bs, m = state.positions.shape[:2]
        if Bs == 1:
            b0 = 0 if envs is None else int(envs[0])
            agents = self._initial if live is None else live[0]
            return self._evaluate_one(state, float(t[0]), self.env_configs[b0], agents)
        envs = np.arange(Bs) if envs is None else envs
        if self._one_at_a_time:  # a density per env, or f != d^2: one env at a time
            parts, obs = [], np.empty((Bs, m, self.obs_dim), dtype=np.float32)
            for k, b in enumerate(envs):
                try:
                    one, p1, o1 = self._evaluate_one(
                        _take(state, slice(k, k + 1)), float(t[k]), self.env_configs[int(b)],
                        self._initial,
                    )  # fmt: skip
                except ValueError as err:
                    raise ValueError(f"env {int(b)}: {err}") from None
                assert p1 is not None
                parts.append(p1)
                obs[k] = o1[0]
            return _from_partitions(parts, t), None, obs
        static_t = cfg.density.is_static or bool(np.all(t == t[0]))
        threads = self.threaded(Bs)
        if (
            threads
            and cfg.geometry_method == "fast"
            and not cfg.needs_sensed_cells
            and not cfg.observation.include_mass_centroid
            and static_t
        ):
            part, obs = self._evaluate_on_threads(state, t)
            return part, None, obs
        part = self._partition(state.positions, t, threads)
        if static_t:
            obs = self._observe(state, part, float(t[0]))
        else:  # a time-varying density seen at different times: one call per time
            obs = np.empty((Bs, m, self.obs_dim), dtype=np.float32)
            for tv in np.unique(t):
                sel = np.flatnonzero(t == tv)
                sub = _from_partitions([part.env(int(b)) for b in sel], part.t[sel])
                obs[sel] = self._observe(_take(state, sel), sub, float(tv))
        return part, None, obs

    def _evaluate_one(
        self, state: AgentState, t: float, cfg: core.CoverageConfig, agents: _I
    ) -> tuple[None, Partition, NDArray[np.float32]]:
        full = self.full_partition and cfg.sensing_radius is None
        p = state.positions[0]
        part = core.evaluate(
            cfg, p, t, compute_mec=full, compute_rates=full and not cfg.density.is_static,
            agents=agents,
        )  # fmt: skip
        self.single_full = full
        one = AgentState(p, state.velocities[0], state.headings[0])
        total_mass = float(part.mass.sum())
        self._single_mass = (part, total_mass)  # read by _costs: summed once per step
        sensed = None
        if cfg.sensing_radius is not None:
            sensed = core.sense(cfg, p, t, integrals=cfg.observation.include_mass_centroid)
        obs = core.observe(cfg, one, part, sensed, t, total_mass=total_mass)
        # the sensed cells of these positions, for agent views (matched by identity)
        self.last_sensed = (state.positions, t, sensed)
        return None, part, obs[None]

    def _partition(self, positions: _F, t: _F, threads: bool) -> BatchedPartition:
        cfg = self.config
        try:
            return batched_partition(
                positions,
                cfg.domain,
                cfg.density,
                t,
                subdivisions=cfg.subdivisions,
                method=cfg.geometry_method,
                parallel=threads,
                **cfg.tol_kwargs,
            )
        except ValueError as err:
            raise self._named(err, positions, 0) from None

    def _named(self, err: ValueError, positions: _F, b0: int) -> ValueError:
        """``err`` with the env of the bad point named by its index in the whole batch (the
        one place that names envs in errors of the geometry)."""
        msg = str(err)
        if msg.startswith("env "):
            head, _, rest = msg.partition(":")
            try:
                b = int(head[4:]) + b0
            except ValueError:
                return err
            return ValueError(f"env {b}:{rest}")
        for b in range(positions.shape[0]):
            try:
                self.config.domain.validate_points(positions[b])
            except ValueError as inner:
                return ValueError(f"env {b + b0}: {inner}")
        return err

    def _evaluate_on_threads(
        self, state: AgentState, t: _F
    ) -> tuple[BatchedPartition, NDArray[np.float32]]:
        """Each thread takes a range of envs through the partition and the observations
        (one hand-off per step); the ranges' partitions are then joined. Every env is
        computed exactly as on one thread."""
        cfg = self.config
        Bs, m = state.positions.shape[:2]
        obs = np.empty((Bs, m, self.obs_dim), dtype=np.float32)
        parts: dict[int, BatchedPartition] = {}
        tv = float(t[0])

        def chunk(b0: int, b1: int) -> None:
            try:
                sub = batched_partition(
                    state.positions[b0:b1],
                    cfg.domain,
                    cfg.density,
                    t[b0:b1],
                    subdivisions=cfg.subdivisions,
                    parallel=False,
                    **cfg.tol_kwargs,
                )
            except ValueError as err:
                raise self._named(err, state.positions[b0:b1], b0) from None
            obs[b0:b1] = self._observe(_take(state, np.s_[b0:b1]), sub, tv)
            parts[b0] = sub

        run_on_threads(chunk, Bs)
        return concat_batches([parts[b] for b in sorted(parts)]), obs

    def _observe(self, state: AgentState, part: BatchedPartition, t: float) -> NDArray[np.float32]:
        """Observations (Bs, m, D) of all agents of ``state``/``part`` at one time t:
        :func:`core.observe` on the Bs m stacked agents in one call (per env when masses
        are normalised by each env's total mass, ``include_mass_centroid``)."""
        cfg = self.config
        Bs, m = state.positions.shape[:2]
        sensed: list[core.SensedCells] | None = None
        if cfg.needs_sensed_cells:
            sensed = []
            for b in range(Bs):
                sc = core.sense(
                    cfg, state.positions[b], t, integrals=cfg.observation.include_mass_centroid
                )
                if sc is None:  # pragma: no cover - needs_sensed_cells guarantees cells
                    raise RuntimeError("core.sense returned no cells under limited sensing")
                sensed.append(sc)
        if cfg.observation.include_mass_centroid:
            out = np.empty((Bs, m, self.obs_dim), dtype=np.float32)
            for b in range(Bs):
                out[b] = core.observe(
                    cfg, _take(state, b), part.env(b), None if sensed is None else sensed[b], t
                )
            return out
        N = Bs * m
        flat_state = AgentState(
            state.positions.reshape(N, 2),
            state.velocities.reshape(N, 2),
            state.headings.reshape(N),
        )
        stacked = _stacked_range(part, 0, Bs)
        stacked_sensed = None if sensed is None else _stack_sensed(sensed, m)
        # core.observe reads only the fields _StackedPartition has
        out = core.observe(cfg, flat_state, cast(Any, stacked), stacked_sensed, t)
        return out.reshape(Bs, m, -1)

    # ------------------------------------------------------------------ knowledge
    def _phi_pixels(self, cfg: core.CoverageConfig) -> _F:
        """phi at the raster's pixel centres (0 outside Q)."""
        assert self.raster is not None
        r = self.raster
        vals = np.asarray(cfg.density(r.centers.reshape(-1, 2), 0.0), dtype=np.float64)
        return np.where(r.inside, vals.reshape(r.shape), 0.0)

    def _sense(self, positions: _F, envs: NDArray[np.intp]) -> None:
        """Every agent of the envs ``envs`` (rows of ``positions``) senses its footprint;
        with ``share_maps`` the maps are then merged along the communication graph."""
        assert self.known is not None and self.raster is not None
        kn = self.knowledge
        for k, b in enumerate(envs):
            maps = self.known[b]
            self.explored[b] += sense(
                maps, positions[k], self.raster, kn, self.team_known[b], self.phi_px[b]
            )
            if kn.share_maps:
                adj = communication_graph(positions[k], kn.communication_range)
                self.known[b] = merge_maps(maps, adj)

    def _mask_patch(self, obs: NDArray[np.float32], state: AgentState, envs: _I) -> None:
        """Hide, in the density patch, the sample points the agent has not sensed (value 0,
        ``density_known`` 0); points outside Q keep their -1."""
        lay = observation_layout(self.config.observation)
        if "density_known" not in lay or self.known is None or self.raster is None:
            return
        grid = self.config.patch_grid  # (k2, 2) in the agent frame
        rot = self.config.observation.rotates
        for k, b in enumerate(envs):
            mask_patch(obs[k], lay["density_patch"], lay["density_known"], self.known[b],
                       state.positions[k], state.headings[k] if rot else None, grid,
                       self.raster)  # fmt: skip

    def believed_integrals(
        self, b: int, positions: _F, verts: _F, offsets: _I
    ) -> tuple[_F, _F, _F]:
        """What each agent of env ``b`` believes of its cell (``verts``/``offsets``, one
        per row of ``positions``) under partial knowledge: the density of its own knowledge
        map (phi where it has sensed, 0 elsewhere) integrated by the midpoint rule on the
        raster. Returns masses (m,), centroids (m, 2) (p_i where the mass is 0) and the
        mass (m,) of that density over all of Q."""
        assert self.known is not None and self.raster is not None
        m = positions.shape[0]
        known, phi = self.known[b], self.phi_px[b]
        mass, cen = raster_centroids(
            verts, offsets, known, np.arange(m, dtype=np.intp), phi, self.raster
        )
        cen = np.where(np.isfinite(cen), cen, positions)
        h2 = self.raster.pixel * self.raster.pixel
        total = np.array([float(phi[known[i]].sum()) * h2 for i in range(m)])
        return mass, cen, total

    def _mask_mass_centroid(
        self,
        obs: NDArray[np.float32],
        state: AgentState,
        envs: _I,
        part: BatchedPartition | None,
        single: Partition | None,
    ) -> None:
        """Under partial knowledge, the ``mass`` and ``centroid`` blocks
        (``include_mass_centroid``) from what each agent has sensed
        (:meth:`believed_integrals` over its observed cell: M_i / its known mass of Q, and
        (C_i - p_i) / L in the agent frame), never from the true density."""
        cfg = self.config
        lay = observation_layout(cfg.observation)
        if "mass" not in lay or self.known is None or self.raster is None:
            return
        inv = 1.0 / cfg.observation.scale(cfg.domain.diameter)
        for k, b in enumerate(envs):
            p = state.positions[k]
            if cfg.sensing_radius is not None:
                last = self.last_sensed
                if single is not None and last is not None and last[0] is state.positions:
                    sc = last[2]
                else:
                    sc = core.sense(cfg, p, 0.0)
                verts, offs = sc.vertices, sc.offsets
            else:
                cell = single if single is not None else cast(BatchedPartition, part).env(k)
                verts, offs = cell.vertices, cell.offsets
            mass, cen, total = self.believed_integrals(int(b), p, verts, offs)
            with np.errstate(invalid="ignore", divide="ignore"):
                fm = np.where(total > 0, mass / np.where(total > 0, total, 1.0), 0.0)
            d = (cen - p) * inv
            if cfg.observation.rotates:
                c, sn = np.cos(state.headings[k]), np.sin(state.headings[k])
                d = np.stack([c * d[:, 0] + sn * d[:, 1], c * d[:, 1] - sn * d[:, 0]], axis=1)
            obs[k][:, lay["mass"]] = np.clip(np.nan_to_num(fm), 0.0, 1.0)[:, None]
            obs[k][:, lay["centroid"]] = np.clip(d, -1.0, 1.0)

    def _with_maps(
        self, obs: NDArray[np.float32], state: AgentState, envs: NDArray[np.intp]
    ) -> NDArray[np.float32]:
        """``obs`` (Bs, m, D) with the egocentric maps of the agents of ``state`` (rows:
        the envs ``envs``) in front, (Bs, m, C K K + D), from the maps as sensed after this
        step (``observation="maps"``/``"maps_flat"``; ``obs`` itself otherwise)."""
        if self.maps is None or self.known is None or self.raster is None:
            return obs
        Bs, m = obs.shape[:2]
        full = np.empty((Bs, m, self.map_dim + obs.shape[2]), dtype=np.float32)
        full[..., self.map_dim :] = obs
        r = self.raster
        inv = 1.0 / np.where(self.phi_max > 0, self.phi_max, 1.0)
        rows = np.asarray(envs, dtype=np.int64)
        known, phi, maps = self.known, self.phi_px, self.maps

        def chunk(b0: int, b1: int) -> None:
            build_maps(
                full[b0:b1], maps, state.positions[b0:b1], state.headings[b0:b1], known, phi,
                r.inside, r.origin, r.pixel, inv, rows[b0:b1],
            )  # fmt: skip

        if self.threaded(Bs):  # the kernel releases the GIL
            run_on_threads(chunk, Bs)
        else:
            chunk(0, Bs)
        return full

    def exploration_ratio(self) -> _F:
        """(B,) share of each env's mass that its team has sensed (1 with full knowledge)."""
        if self.known is None:
            return np.ones(self.num_envs)
        ok = self.total_px > 0
        return np.where(ok, self.explored / np.where(ok, self.total_px, 1.0), 0.0)

    # ------------------------------------------------------------------ copies
    def env_partition(self, b: int) -> Partition | None:
        """Env b's true partition (the engine's own object at B = 1)."""
        if self.part is None:
            return None
        if self.num_envs == 1:
            return self.single
        return self.part.env(b)


# ---------------------------------------------------------------------- helpers
def _rows(a: NDArray[Any], src: _I, fill: NDArray[Any]) -> NDArray[Any]:
    """Rows ``src`` of ``a``, with the rows of ``fill`` where ``src`` is -1 (a copy of
    ``fill`` written over)."""
    out = fill.copy()
    old = src >= 0
    out[old] = a[src[old]]
    return out


def _check_reward_scale(m: int, total_mass: Any, area: float, where: Any) -> None:
    """``ValueError`` when the rewards' scale m / (M_total area(Q)) overflows: a density
    whose integral over Q is positive but too small (such as a constant 1e-308)."""
    mass = np.atleast_1d(np.asarray(total_mass, dtype=np.float64))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        scale = m / (mass * area)
    bad = np.flatnonzero((mass > 0) & ~np.isfinite(scale))
    if bad.size:
        b = int(bad[0])
        raise ValueError(
            f"{where(b)}density: its integral over Q is "
            f"{float(mass[b]):.3g}, too small for the rewards' scale n / (M_total area(Q)) "
            f"(area {area:.3g}); scale the density up"
        )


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


def _compose_rows(src: _I, rows: _I) -> _I:
    """``src[rows]`` with -1 kept where ``rows`` is -1 (a newcomer); ``src`` may be empty
    (the whole team failed in the step in which the newcomers arrive)."""
    out = np.full(rows.size, -1, dtype=np.int64)
    old = rows >= 0
    out[old] = src[rows[old]]
    return out


def _take(state: AgentState, idx: int | slice | NDArray[np.intp]) -> AgentState:
    """The envs ``idx`` of a batched state."""
    return AgentState(state.positions[idx], state.velocities[idx], state.headings[idx])


@dataclass(frozen=True)
class _StackedPartition:
    """The fields of a Partition that :func:`core.observe` reads, over B n stacked agents
    (neighbour indices are stacked indices)."""

    vertices: _F
    offsets: _I
    neighbor_index: _I
    neighbor_offsets: _I
    mass: _F
    centroid: _F


def _stacked_range(part: BatchedPartition, b0: int, b1: int) -> _StackedPartition:
    """The cells of envs b0 .. b1 - 1 of ``part`` as one flat stack (offsets and neighbour
    indices rebased to the range; views where possible)."""
    n = part.n
    lo, hi = b0 * n, b1 * n
    off = part.offsets[lo : hi + 1]
    noff = part.neighbor_offsets[lo : hi + 1]
    return _StackedPartition(
        vertices=part.vertices[off[0] : off[-1]],
        offsets=off - off[0] if off[0] else off,
        neighbor_index=part.neighbor_index[noff[0] : noff[-1]] - lo if lo else part.neighbor_index,
        neighbor_offsets=noff - noff[0] if noff[0] else noff,
        mass=part.mass[b0:b1].reshape(-1),
        centroid=part.centroid[b0:b1].reshape(-1, 2),
    )


def _stack_sensed(sensed: list[core.SensedCells], n: int) -> core.SensedCells:
    """Concatenate per-env sensed cells into one over the stacked agents."""
    vc = np.cumsum([0] + [s.vertices.shape[0] for s in sensed])
    ec = np.cumsum([0] + [s.neighbor_index.shape[0] for s in sensed])
    offs = np.concatenate([[0]] + [s.offsets[1:] + vc[b] for b, s in enumerate(sensed)])
    noffs = np.concatenate([[0]] + [s.neighbor_offsets[1:] + ec[b] for b, s in enumerate(sensed)])
    return core.SensedCells(
        vertices=np.concatenate([s.vertices for s in sensed]),
        offsets=offs.astype(np.int64),
        radii=np.concatenate([s.radii for s in sensed]),
        neighbor_index=np.concatenate(
            [s.neighbor_index + b * n for b, s in enumerate(sensed)]
        ).astype(np.int64),
        neighbor_offsets=noffs.astype(np.int64),
    )


def _merge(old: BatchedPartition, new: BatchedPartition, idx: NDArray[np.intp]) -> BatchedPartition:
    """``old`` with envs ``idx`` replaced by the envs of ``new`` (in order)."""
    B = old.num_envs
    pos = {int(b): k for k, b in enumerate(idx)}
    parts = [new.env(pos[b]) if b in pos else old.env(b) for b in range(B)]
    t = old.t.copy()
    t[idx] = new.t
    return _from_partitions(parts, t)
