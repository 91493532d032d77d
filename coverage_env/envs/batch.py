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
The core is a composer of parts that each own their arrays and declare them
(:mod:`coverage_env.envs.state`): the teams (:mod:`coverage_env.envs.team_state`), the
evaluation paths (:mod:`coverage_env.envs.evaluation`) and the knowledge maps
(:mod:`coverage_env.envs.knowledge_state`); :meth:`BatchCore.snapshot` and
:meth:`BatchCore.restore` save and put back exactly what the core and its parts declare.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.evaluation import Evaluator, merge
from coverage_env.envs.knowledge_state import KnowledgeState
from coverage_env.envs.spec import TaskSpec, check_positions
from coverage_env.envs.state import Declared
from coverage_env.envs.team_state import (
    TeamState,
    arrivals,
    compose_rows,
    failures,
    source_rows,
)
from coverage_env.geometry.batched import BatchedPartition, _wrap_one
from coverage_env.geometry.types import Partition
from coverage_env.knowledge import Raster
from coverage_env.rewards import RewardContext

__all__ = ["BatchCore", "StepResult", "draw_start"]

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


class BatchCore(Declared):
    """State and step of B coverage environments (see the module docstring): the composer
    of the evaluation paths (:class:`~coverage_env.envs.evaluation.Evaluator`), the teams
    (:class:`~coverage_env.envs.team_state.TeamState`) and, under partial knowledge, the
    knowledge maps (:class:`~coverage_env.envs.knowledge_state.KnowledgeState`), each
    owning and declaring its arrays; :meth:`snapshot` and :meth:`restore` follow those
    declarations (:mod:`coverage_env.envs.state`).

    Parameters
    ----------
    config : the step's constants. task : the episode rules.
    num_envs : B >= 1 (failures need B = 1).
    parallel : threads over envs: None (from
        :data:`~coverage_env.geometry.batched.PARALLEL_MIN_AGENTS` agents per batch), True
        or False.
    """

    STATE = ("rngs", "seeds", "ready", "state", "_part", "single", "_cost", "obs", "steps",
             "env_configs", "cost0")  # fmt: skip
    SETTINGS = ("config", "task", "num_envs", "maps", "map_dim", "obs_dim", "_reward",
                "_needs_context", "_area", "_no_termination", "_one_fixed", "_dt",
                "_max_cycles", "_tol", "_diameter")  # fmt: skip
    PARTS = ("team", "evaluator", "know")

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
        self.num_envs = B = int(num_envs)
        self.team = TeamState(task, B)
        self.evaluator = Evaluator(config, task, parallel)
        self.rngs: list[np.random.Generator | None] = [None] * B
        self.seeds: list[int | None] = [None] * B
        self.ready = False
        self.state: AgentState = AgentState.at(np.zeros((B, task.n_agents, 2)))
        self._part: BatchedPartition | None = None
        self.single: Partition | None = None  # B = 1: env 0's partition itself
        self._cost: Any = np.zeros(B)  # H_V after the last step (a float at B = 1)
        self._no_termination = np.zeros(B, dtype=bool)
        self._no_termination.flags.writeable = False
        self._reward = config.reward_fn  # type: ignore[attr-defined]
        self._needs_context = bool(self._reward.needs_context)
        self._area = float(config.domain.area)
        self.obs_dim = self.evaluator.obs_dim
        # egocentric maps (observation="maps"/"maps_flat"): the first map_dim entries of obs
        self.maps = task.maps
        self.map_dim = 0 if task.maps is None else task.maps.flat_size
        m0 = self.team.initial.size
        self.obs = np.zeros((B, task.n_agents, self.map_dim + self.obs_dim), dtype=np.float32)
        self.steps = np.zeros(B, dtype=np.int64)
        # each env's constants: the shared config, or with a density drawn for its episode
        self.env_configs: list[core.CoverageConfig] = [config] * B
        self.cost0 = np.ones(B)  # H_V at the start of each env's episode
        # partial knowledge: each agent's map of where it has sensed the density
        self.know: KnowledgeState | None = (
            KnowledgeState(config, task.knowledge, task.maps, B, m0)
            if task.knowledge.sensed
            else None
        )
        # one env, a fixed team, full knowledge: step() takes the short path (_step_one)
        team_changes = task.has_failures or task.has_arrivals
        self._one_fixed = B == 1 and not team_changes and self.know is None
        # the step's constants, read once here
        self._dt = float(config.dt)
        self._max_cycles = task.max_cycles
        self._tol = task.terminate_on_convergence
        self._diameter = config.domain.diameter

    @property
    def one_fixed(self) -> bool:
        """Whether :meth:`step_fixed` applies: one env, a fixed team, full knowledge."""
        return self._one_fixed

    # ------------------------------------------------------------------ views of the parts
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

    @property
    def cells(self) -> BatchedPartition | None:
        """What the infos read of the partitions (:attr:`part` itself)."""
        return self.part

    @property
    def live(self) -> _I:
        """(B, m) int64: each env's live agents (indices into the n possible agents)."""
        return self.team.live

    @property
    def alive(self) -> NDArray[np.bool_]:
        """(B, n) bool: which possible agents are alive."""
        return self.team.alive

    @property
    def n_live(self) -> int:
        return int(self.state.positions.shape[1])

    @property
    def known(self) -> NDArray[np.bool_] | None:
        """(B, m, H, W) each agent's knowledge map (None with full knowledge)."""
        return None if self.know is None else self.know.known

    @property
    def team_known(self) -> NDArray[np.bool_]:
        """(B, H, W) the union of each team's maps ((B, 0, 0) with full knowledge)."""
        if self.know is None:
            return np.zeros((self.num_envs, 0, 0), dtype=bool)
        return self.know.team_known

    @property
    def phi_px(self) -> _F:
        """(B, H, W) each episode's phi on the raster ((B, 0, 0) with full knowledge)."""
        return np.zeros((self.num_envs, 0, 0)) if self.know is None else self.know.phi_px

    @property
    def raster(self) -> Raster | None:
        return None if self.know is None else self.know.raster

    @property
    def full_partition(self) -> bool:
        """Whether one-env partitions carry minimum enclosing circles and rates (what agent
        views read)."""
        return self.evaluator.full_partition

    @full_partition.setter
    def full_partition(self, value: bool) -> None:
        self.evaluator.full_partition = bool(value)

    @property
    def single_full(self) -> bool:
        return self.evaluator.single_full

    @property
    def last_sensed(self) -> tuple[Any, float, Any] | None:
        """(positions array, t, SensedCells) of the last one-env evaluation."""
        return self.evaluator.last_sensed

    def believed_integrals(
        self, b: int, positions: _F, verts: _F, offsets: _I
    ) -> tuple[_F, _F, _F]:
        """:meth:`KnowledgeState.believed_integrals` of env ``b``."""
        assert self.know is not None
        return self.know.believed_integrals(b, positions, verts, offsets)

    def exploration_ratio(self) -> _F:
        """(B,) share of each env's mass that its team has sensed (1 with full knowledge)."""
        if self.know is None:
            return np.ones(self.num_envs)
        return self.know.exploration_ratio()

    def evaluate(
        self,
        state: AgentState,
        t: _F,
        envs: NDArray[np.intp] | None = None,
        live: _I | None = None,
    ) -> tuple[BatchedPartition | None, Partition | None, NDArray[np.float32]]:
        """:meth:`Evaluator.evaluate` with each env's constants."""
        return self.evaluator.evaluate(state, t, self.env_configs, envs, live)

    def threaded(self, B: int) -> bool:
        """The one threading rule (:meth:`Evaluator.threaded`)."""
        return self.evaluator.threaded(B)

    def _costs(self, part: BatchedPartition | None, single: Partition | None) -> tuple:
        """(cost, cost_per_agent, total_mass, points, centroid) of a step's partitions:
        (B,), (B, m), (B,), (B, m, 2), (B, m, 2) arrays, or for one env (``part`` None) the
        same without the B axis (floats for the scalars): the rewards and the convergence
        rule take either, and no batch of one is built at B = 1."""
        if part is None:
            assert single is not None
            summed, mass = self.evaluator.single_mass
            return (
                single.cost,
                single.cost_per_agent,
                mass if summed is single else float(single.mass.sum()),
                single.points,
                single.centroid,
            )
        return part.cost, part.cost_per_agent, part.total_mass, part.points, part.centroid

    def time(self) -> _F:
        return np.multiply(self.steps, self.config.dt, dtype=np.float64)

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
        return draw_start(self.config, self.task, self.rngs[b], b, given)

    def reset(self, idx: NDArray[np.intp] | None = None, given: Any = None) -> None:
        """Start new episodes in envs ``idx`` (all when None). ``given``: None or, per env
        in the whole batch, (B, n, 2) starting positions (rows of other envs unused)."""
        B, n = self.num_envs, self.team.initial.size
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
        if self.know is not None:
            self.know.reset(idx, configs, n)
            self.know.sense(fresh.positions, idx)
            obs = self.know.observe(
                obs, fresh, idx, part, single, self.evaluator.last_sensed, self.threaded
            )
        if not self.ready or idx.size == B:
            self._cost = cost0 if part is None else part.cost
            self.state, self.part, self.single, self.obs = fresh, part, single, obs
            self.team.reset()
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
        self.part = merge(self.part, part, idx)
        self._cost = self.part.cost
        steps = self.steps.copy()
        steps[idx] = 0
        self.steps = steps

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
            raise self._not_finite(bad, actions, names)
        steps = self.steps + 1
        if self._one_fixed:
            return self._step_one(new, steps)
        t = np.multiply(steps, cfg.dt, dtype=np.float64)
        prev_cost = self._cost
        rng = self.rngs[0]
        rng_state = None
        fail = keep = None
        src: _I | None = None  # row of each agent after the step in the state before it
        live = self.live
        if (task.has_failures or task.has_arrivals) and rng is not None:  # B = 1
            rng_state = rng.bit_generator.state
        try:
            if task.has_failures:
                fail = failures(task, int(steps[0]), live[0], rng)
                if fail.any():
                    keep = np.flatnonzero(~fail)
                    new, src, live = new.take(keep), keep, live[:, keep]
            if task.has_arrivals:
                joined = arrivals(task, cfg, int(steps[0]), live[0], new, rng)
                if joined is not None:
                    new, rows, live = joined
                    src = rows if src is None else compose_rows(src, rows)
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
            self.team.live = live
            if self.know is not None:  # survivors keep their maps, newcomers start empty
                self.know.follow_team(src)
            if rew.ndim == 1:  # every agent gets the common value (an (1, m) array)
                rew = np.repeat(rew[:, None], src.size, axis=1)
        if self.know is not None:  # the maps change in place
            envs = np.arange(B)
            self.know.sense(new.positions, envs)
            obs = self.know.observe(
                obs, new, envs, part, single, self.evaluator.last_sensed, self.threaded
            )
        self.state, self._part, self.single, self.obs, self.steps = new, part, single, obs, steps
        self._cost = cost
        done = self._terminated(points, centroid)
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
        rew, part, _ = self._commit_one(new, steps)
        return StepResult(
            rew[None] if isinstance(rew, np.ndarray) else np.array([rew]),
            self._terminated(part.points, part.centroid),
            steps >= self.task.max_cycles,
        )

    def step_fixed(self, actions: _F, names: list[str] | None = None) -> tuple[Any, bool, bool]:
        """:meth:`step` where :attr:`one_fixed` (one env, a fixed team, full knowledge),
        ``actions`` (m, 2) float64: ``(reward, terminated, truncated)``, the reward a float
        (``"team"``, ``"improvement"``) or (m,) per agent, the flags Python bools; the
        same state afterwards as :meth:`step`, without its batch arrays."""
        if not self.ready:
            raise ValueError("step() called before reset()")
        new, bad = core.advance_batch(self.config, self.state, actions[None])
        if bad >= 0:
            raise self._not_finite(bad, actions[None], names)
        rew, part, k = self._commit_one(new, self.steps + 1)
        tol = self._tol
        done = tol is not None and bool(
            core.converged_batch(part.points, part.centroid, tol, self._diameter)
        )
        return rew, done, k >= self._max_cycles

    def _commit_one(self, new: AgentState, steps: _I) -> tuple[Any, Partition, int]:
        """Evaluate env 0 at ``new`` after step ``steps`` and commit it: (the rewards, a
        float or (m,); the partition; the step count)."""
        k = int(steps[0])
        t = k * self._dt
        ev = self.evaluator
        _, part, obs = ev.evaluate_one(new, t, self.env_configs[0], ev.initial)
        cost = part.cost
        mass = ev.single_mass[1]
        if self._needs_context:  # core.batch_rewards with the core's own Reward object
            ctx = self._context(new.positions, None, True)
            rew = self._reward(cost, part.cost_per_agent, mass, self._area, self._cost, ctx)
        else:
            rew = self._reward(cost, part.cost_per_agent, mass, self._area, self._cost)
        self.state, self._part, self.single, self.obs, self.steps = new, None, part, obs, steps
        self._cost = cost
        return rew, part, k

    def _not_finite(self, bad: int, actions: _F, names: list[str] | None) -> ValueError:
        """The error for the first non-finite action, ``bad`` = b * m + i (env b, agent i)."""
        b, i = divmod(bad, self.n_live)
        who = names[i] if names is not None else f"agent_{int(self.live[b][i])}"
        return ValueError(
            f"action of {'' if self.num_envs == 1 else f'env {b}, agent '}{who!r} is not "
            f"finite: {actions[b, i].tolist()}"
        )

    def _context(self, points: _F, src: _I | None, one: bool) -> RewardContext | None:
        """What a reward that needs it reads: positions before/after and the gradient of
        H_V before the step (``src``: the row before the step of each agent after it, -1
        for an arrival, which counts as not having moved, gradient 0); without the B axis
        when ``one`` (the rewards then get one env's values)."""
        if not self._needs_context:
            return None
        if one:
            assert self.single is not None
            prev_p, grad, pts = self.state.positions[0], self.single.gradient, points[0]
            if src is not None:
                prev_p = source_rows(prev_p, src, pts)
                grad = source_rows(grad, src, np.zeros_like(pts))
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

    def _all_failed(self, new: AgentState, fail: Any, steps: _I) -> StepResult:
        """The step in which the last agents of env 0 fail: nothing is partitioned any
        more (``part`` None, no observations)."""
        failed_obs, prev_live = self.obs[0][fail], self.live[0]
        self.state, self.obs, self.steps = new, self.obs[:, :0], steps
        self.team.live = prev_live[:0][None]
        if self.know is not None:
            self.know.drop_team()
        self.part, self.single = None, None
        return StepResult(
            rewards=np.zeros((1, 0)),
            terminated=np.zeros(1, dtype=bool),
            truncated=steps >= self.task.max_cycles,
            failed=fail,
            failed_obs=failed_obs,
            prev_live=prev_live,
        )

    # ------------------------------------------------------------------ copies
    def env_partition(self, b: int) -> Partition | None:
        """Env b's true partition (the engine's own object at B = 1)."""
        if self.part is None:
            return None
        if self.num_envs == 1:
            return self.single
        return self.part.env(b)


def draw_start(
    cfg: core.CoverageConfig,
    task: TaskSpec,
    rng: np.random.Generator | None,
    b: int,
    given: _F | None,
) -> tuple[_F, _F | None]:
    """The one reset draw: starting positions (m, 2) and headings (None but for the
    unicycle) of env b's team at reset (m agents: n without the scheduled arrivals), from
    its generator ``rng``, or the positions ``given`` (checked)."""
    n = task.initial_agents.size
    if rng is None:  # pragma: no cover - seed() gives every env a generator
        raise RuntimeError(f"env {b} has no generator")
    if given is not None:
        p = check_positions(cfg.domain, given, n, cfg.min_separation)
    else:
        p = task.start.sample(cfg.domain, n, rng, cfg.min_separation)
        if not isinstance(task.start, (core.UniformStart, core.ClusteredStart, core.FixedStart)):
            p = check_positions(cfg.domain, p, n, cfg.min_separation)
    heads = cfg.dynamics.draw_headings(rng, n)
    return p, heads


# ---------------------------------------------------------------------- helpers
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
