"""Partitions and observations of a step: the evaluation paths of the simulation core.

:class:`Evaluator` takes the agents of Bs envs (an :class:`~coverage_env.dynamics.AgentState`
of batch shape (Bs, m)) at their times to their true partitions and observations, by the
cheapest path that gives each env the numbers of the one-env path:

- one env (:meth:`Evaluator.evaluate_one`): the engine's own partition (with the minimum
  enclosing circles and rates when agent views read them), the sensed cells under limited
  sensing, :func:`~coverage_env.envs.core.observe`;
- one env at a time, where the batched partition does not apply (a density drawn per
  episode, f other than d^2, power weights);
- the batched partition (:func:`~coverage_env.geometry.batched.batched_partition`, one
  compiled call) and the observations of the Bs m stacked agents in one call
  (:meth:`Evaluator.observe`);
- ranges of envs on threads, each through both (:meth:`Evaluator.evaluate_on_threads`).

The threading rule (:meth:`Evaluator.threaded`) is the core's one rule. The last one-env
evaluation's total mass, sensed cells and whether it computed the minimum enclosing circles
are kept (``single_mass``, ``last_sensed``, ``single_full``) for the rewards and the agent
views of the same step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.spec import TaskSpec
from coverage_env.envs.state import Declared
from coverage_env.geometry.batched import (
    PARALLEL_MIN_AGENTS,
    BatchedPartition,
    _from_partitions,
    batched_partition,
    concat_batches,
    num_threads,
    run_on_threads,
)
from coverage_env.geometry.types import Partition

__all__ = ["Evaluator", "merge", "take"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]


class Evaluator(Declared):
    """The evaluation paths of B envs of one task (see the module docstring).

    Parameters
    ----------
    config : the shared constants. task : the episode rules.
    parallel : threads over envs: None (from :data:`PARALLEL_MIN_AGENTS` agents per
        batch), True or False.
    """

    STATE = ("single_mass", "single_full", "last_sensed")
    SETTINGS = ("config", "task", "parallel", "initial", "obs_dim", "one_at_a_time",
                "full_partition")  # fmt: skip

    def __init__(
        self, config: core.CoverageConfig, task: TaskSpec, parallel: bool | None = None
    ) -> None:
        self.config = config
        self.task = task
        self.parallel = parallel
        self.initial: _I = task.initial_agents
        self.obs_dim = int(core.observation_size(config.observation))
        # the batched partition serves f = d^2 and one density for all envs
        # ... and no weights (a power partition is computed per env)
        self.one_at_a_time = (
            task.density_sampler is not None
            or not config.performance.is_d2
            or config.weights is not None
        )
        # compute minimum enclosing circles and rates too (what agent views read; B = 1)
        self.full_partition = False
        self.single_full = False  # whether the last one-env partition has them
        # (partition, its total mass) of the last one-env evaluation: summed once per step
        self.single_mass: tuple[Any, float] = (None, 0.0)
        # (positions array, t, SensedCells) of the last one-env evaluation
        self.last_sensed: tuple[Any, float, Any] | None = None

    def threaded(self, B: int) -> bool:
        """The one threading rule: split work over B envs on threads?"""
        if B <= 1 or num_threads() <= 1:
            return False
        if self.parallel is None:
            return B * self.task.n_agents >= PARALLEL_MIN_AGENTS
        return bool(self.parallel)

    def evaluate(
        self,
        state: AgentState,
        t: _F,
        configs: list[core.CoverageConfig],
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
            agents = self.initial if live is None else live[0]
            return self.evaluate_one(state, float(t[0]), configs[b0], agents)
        envs = np.arange(Bs) if envs is None else envs
        if self.one_at_a_time:  # a density per env, or f != d^2: one env at a time
            parts, obs = [], np.empty((Bs, m, self.obs_dim), dtype=np.float32)
            for k, b in enumerate(envs):
                try:
                    one, p1, o1 = self.evaluate_one(
                        take(state, slice(k, k + 1)), float(t[k]), configs[int(b)],
                        self.initial if live is None else live[k],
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
            try:
                part, obs = self.evaluate_on_threads(state, t)
            except ValueError as err:
                raise _renamed(err, envs) from None
            return part, None, obs
        try:
            part = self.partition(state.positions, t, threads)
        except ValueError as err:
            raise _renamed(err, envs) from None
        if static_t:
            obs = self.observe(state, part, float(t[0]))
        else:  # a time-varying density seen at different times: one call per time
            obs = np.empty((Bs, m, self.obs_dim), dtype=np.float32)
            for tv in np.unique(t):
                sel = np.flatnonzero(t == tv)
                sub = _from_partitions([part.env(int(b)) for b in sel], part.t[sel])
                obs[sel] = self.observe(take(state, sel), sub, float(tv))
        return part, None, obs

    def evaluate_one(
        self, state: AgentState, t: float, cfg: core.CoverageConfig, agents: _I
    ) -> tuple[None, Partition, NDArray[np.float32]]:
        full = self.full_partition and cfg.sensing_radius is None
        p = state.positions[0]
        direct = cfg._direct  # type: ignore[attr-defined]
        if direct is not None and not full:  # core.evaluate's prepared entry, called as is
            part = direct.partition(p, t)
        else:
            part = core.evaluate(
                cfg, p, t, compute_mec=full, compute_rates=full and not cfg.density.is_static,
                agents=agents,
            )  # fmt: skip
        self.single_full = full
        one = AgentState(p, state.velocities[0], state.headings[0])
        total_mass = float(np.add.reduce(part.mass))  # part.mass.sum(), one call less
        self.single_mass = (part, total_mass)  # read by _costs: summed once per step
        sensed = None
        if cfg.sensing_radius is not None:
            sensed = core.sense(cfg, p, t, integrals=cfg.observation.include_mass_centroid)
        obs = core.observe(cfg, one, part, sensed, t, total_mass=total_mass)
        # the sensed cells of these positions, for agent views (matched by identity)
        self.last_sensed = (state.positions, t, sensed)
        return None, part, obs[None]

    def partition(self, positions: _F, t: _F, threads: bool) -> BatchedPartition:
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

    def evaluate_on_threads(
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
            obs[b0:b1] = self.observe(take(state, np.s_[b0:b1]), sub, tv)
            parts[b0] = sub

        run_on_threads(chunk, Bs)
        return concat_batches([parts[b] for b in sorted(parts)]), obs

    def observe(self, state: AgentState, part: BatchedPartition, t: float) -> NDArray[np.float32]:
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
                    cfg, take(state, b), part.env(b), None if sensed is None else sensed[b], t
                )
            return out
        N = Bs * m
        flat_state = AgentState(
            state.positions.reshape(N, 2),
            state.velocities.reshape(N, 2),
            state.headings.reshape(N),
        )
        stacked = stacked_range(part, 0, Bs)
        stacked_sensed = None if sensed is None else stack_sensed(sensed, m)
        # core.observe reads only the fields _StackedPartition has
        out = core.observe(cfg, flat_state, cast(Any, stacked), stacked_sensed, t)
        return out.reshape(Bs, m, -1)


# ---------------------------------------------------------------------- helpers
def _renamed(err: ValueError, envs: NDArray[np.intp]) -> ValueError:
    """``err`` naming env ``envs[k]`` where it names row k of the evaluated batch."""
    msg = str(err)
    if not msg.startswith("env "):
        return err
    head, _, rest = msg.partition(":")
    try:
        k = int(head[4:])
    except ValueError:
        return err
    return ValueError(f"env {int(envs[k])}:{rest}") if 0 <= k < len(envs) else err


def take(state: AgentState, idx: int | slice | NDArray[np.intp]) -> AgentState:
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


def stacked_range(part: BatchedPartition, b0: int, b1: int) -> _StackedPartition:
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


def stack_sensed(sensed: list[core.SensedCells], n: int) -> core.SensedCells:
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


def merge(old: BatchedPartition, new: BatchedPartition, idx: NDArray[np.intp]) -> BatchedPartition:
    """``old`` with envs ``idx`` replaced by the envs of ``new`` (in order)."""
    B = old.num_envs
    pos = {int(b): k for k, b in enumerate(idx)}
    parts = [new.env(pos[b]) if b in pos else old.env(b) for b in range(B)]
    t = old.t.copy()
    t[idx] = new.t
    return _from_partitions(parts, t)
