"""B environments whose teams change size (agent failures, arrivals), as padded arrays.

A compiled batch holds B envs of the same m agents: a fixed (B, m) layout. When agents fail
(``failure_schedule``, ``failure_prob``) or join (``arrival_schedule``), each env's team
follows its own course (envs reset at different steps, ``failure_prob`` draws differ), so
:class:`TeamBatch` keeps one :class:`~coverage_env.envs.batch.BatchCore` of one env per env
(the parallel env's own core: same draws, same numbers) and presents them as the (B, n)
arrays of all n possible agents, padded, with an ``alive`` mask:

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

A step is atomic over the batch: if env k raises (a density that returns NaN), the envs
stepped before it are put back as they were (:meth:`BatchCore.snapshot`), so the batch is
unchanged, generators included. Actions of absent agents are ignored (not even checked).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.batch import BatchCore, StepResult
from coverage_env.envs.spec import TaskSpec
from coverage_env.geometry.batched import BatchedPartition, concat_batches
from coverage_env.geometry.types import Partition

__all__ = ["TeamBatch", "pad_partition"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]


def pad_partition(part: Partition, live: _I, n: int, t: float) -> BatchedPartition:
    """``part`` (the cells of the agents ``live``, ascending indices into n possible
    agents) as a batch of one env with n cells: agent ``live[k]`` has cell k of ``part``,
    every other agent an empty one (see the module docstring); neighbour indices become
    possible-agent indices."""
    m = live.size
    counts = np.zeros(n, dtype=np.int64)
    counts[live] = np.diff(part.offsets)
    ncounts = np.zeros(n, dtype=np.int64)
    ncounts[live] = np.diff(part.neighbor_offsets)

    def rows(a: NDArray[Any], shape: tuple[int, ...] = ()) -> NDArray[Any]:
        out = np.zeros((1, n, *shape), dtype=a.dtype)
        out[0, live] = a
        return out

    err = part.integration_error
    return BatchedPartition(
        points=rows(part.points, (2,)),
        t=np.array([t]),
        vertices=part.vertices.copy(),
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        mass=rows(part.mass),
        centroid=rows(part.centroid, (2,)),
        cost_per_agent=rows(part.cost_per_agent),
        cost=np.array([part.cost]),
        polar_moment=rows(part.polar_moment),
        cost_lower_bound=np.array([part.cost_lower_bound]),
        gradient=rows(part.gradient, (2,)),
        covering_radius=np.array([part.covering_radius]),
        total_mass=np.array([float(part.mass.sum()) if m else 0.0]),
        neighbor_index=live[part.neighbor_index].astype(np.int64),
        neighbor_offsets=np.concatenate([[0], np.cumsum(ncounts)]).astype(np.int64),
        integration_error=None if err is None else rows(err),
    )


class TeamBatch:
    """B envs with changing teams, one :class:`BatchCore` each, seen as padded (B, n)
    arrays (see the module docstring). The attributes and methods the vector env reads are
    those of :class:`BatchCore`: ``rngs``, ``seeds``, ``ready``, ``steps``, ``time()``,
    ``state``, ``part``, ``obs``, ``alive``, ``known``, ``cost0``, ``env_configs``,
    ``exploration_ratio()``, ``env_partition(b)``, ``seed``, ``reset``, ``step``."""

    def __init__(self, config: core.CoverageConfig, task: TaskSpec, num_envs: int) -> None:
        self.config = config
        self.task = task
        self.num_envs = int(num_envs)
        self.cores = [BatchCore(config, task, 1, parallel=False) for _ in range(self.num_envs)]
        n = task.n_agents
        self.obs = np.zeros((self.num_envs, n, self.cores[0].obs.shape[2]), dtype=np.float32)
        self.alive = np.zeros((self.num_envs, n), dtype=bool)
        self.part: BatchedPartition | None = None
        self._parts: list[BatchedPartition | None] = [None] * self.num_envs  # env b's, padded
        self.state: AgentState = AgentState.at(np.zeros((self.num_envs, n, 2)))

    # ------------------------------------------------------------------ per-env values
    @property
    def rngs(self) -> list[np.random.Generator | None]:
        return [c.rngs[0] for c in self.cores]

    @property
    def seeds(self) -> list[int | None]:
        return [c.seeds[0] for c in self.cores]

    @property
    def ready(self) -> bool:
        return all(c.ready for c in self.cores)

    @property
    def steps(self) -> NDArray[np.int64]:
        return np.array([int(c.steps[0]) for c in self.cores], dtype=np.int64)

    def time(self) -> _F:
        return np.multiply(self.steps, self.config.dt, dtype=np.float64)

    @property
    def known(self) -> Any:
        """Whether the agents sense the density (None with full knowledge), as the core."""
        return self.cores[0].known

    @property
    def cost0(self) -> _F:
        return np.array([float(c.cost0[0]) for c in self.cores])

    @property
    def env_configs(self) -> list[core.CoverageConfig]:
        return [c.env_configs[0] for c in self.cores]

    def exploration_ratio(self) -> _F:
        return np.array([float(c.exploration_ratio()[0]) for c in self.cores])

    def env_partition(self, b: int) -> Partition | None:
        """Env b's partition of its live agents (the core's own object)."""
        return self.cores[b].single

    # ------------------------------------------------------------------ reset and step
    def seed(self, seeds: list[int | None]) -> None:
        for c, s in zip(self.cores, seeds):
            c.seed([s])

    def reset(self, idx: NDArray[np.intp] | None = None, given: Any = None) -> None:
        """Start new episodes in envs ``idx`` (all when None); ``given``: None or (B, m, 2)
        starting positions of the team present at reset. Atomic over the batch."""
        idx = np.arange(self.num_envs) if idx is None else np.asarray(idx, dtype=np.intp)
        if not self.ready and idx.size != self.num_envs:
            raise ValueError("the first reset must reset every env")
        self._atomic(idx, lambda b, c: c.reset(None, None if given is None else given[b][None]))
        self._gather(idx)

    def step(self, actions: _F) -> StepResult:
        """One step of every env under ``actions`` (B, n, 2) (rows of absent agents are
        ignored): rewards (B, n), terminated and truncated (B,) (an env whose whole team
        has failed is terminated), ``failed`` (B, n) the agents that failed in this step
        (None if none did). Atomic over the batch."""
        if not self.ready:
            raise ValueError("step() called before reset()")
        B, n = self.num_envs, self.task.n_agents
        for b, c in enumerate(self.cores):  # every env's actions, before any env moves
            rows = actions[b, c.live[0]]
            bad = np.flatnonzero(~np.isfinite(rows).all(axis=1))
            if bad.size:
                i = int(c.live[0][bad[0]])
                raise ValueError(
                    f"action of env {b}, agent {self.task.possible_agents[i]!r} is not "
                    f"finite: {actions[b, i].tolist()}"
                )
        results: list[StepResult] = []
        self._atomic(np.arange(B), lambda b, c: results.append(c.step(actions[b, c.live[0]][None])))
        rewards = np.zeros((B, n))
        failed = np.zeros((B, n), dtype=bool)
        terminated = np.zeros(B, dtype=bool)
        truncated = np.zeros(B, dtype=bool)
        last_obs: list[tuple[_I, NDArray[np.float32]]] = []
        for b, (c, res) in enumerate(zip(self.cores, results)):
            live = c.live[0]
            r = res.rewards[0]
            rewards[b, live] = r if r.ndim else float(r)
            terminated[b] = bool(res.terminated[0]) or live.size == 0
            truncated[b] = bool(res.truncated[0])
            if res.failed is not None and res.prev_live is not None:
                gone = res.prev_live[res.failed]
                failed[b, gone] = True
                if res.failed_obs is not None:
                    last_obs.append((gone, res.failed_obs))
                else:  # pragma: no cover - the core gives the last observations
                    last_obs.append((gone, np.zeros((gone.size, self.obs.shape[2]), np.float32)))
            else:
                last_obs.append((live[:0], self.obs[b, :0]))
        self._gather(np.arange(B))
        for b, (gone, o) in enumerate(last_obs):
            if gone.size:
                self.obs[b, gone] = o
        return StepResult(rewards, terminated, truncated, failed if failed.any() else None)

    def _atomic(self, idx: NDArray[np.intp], fn: Any) -> None:
        """``fn(b, core)`` for each env b of ``idx`` in order; if one raises, the envs done
        before it are restored and the error names the env."""
        done: list[tuple[BatchCore, Any]] = []
        for b in idx:
            c = self.cores[int(b)]
            snap = c.snapshot()
            try:
                fn(int(b), c)
            except ValueError as err:
                for c2, s2 in reversed(done):
                    c2.restore(s2)
                msg = str(err)
                raise ValueError(
                    msg if msg.startswith("env ") else f"env {int(b)}: {msg}"
                ) from None
            except Exception:
                for c2, s2 in reversed(done):
                    c2.restore(s2)
                raise
            done.append((c, snap))

    def _gather(self, idx: NDArray[np.intp]) -> None:
        """Write envs ``idx`` into the padded arrays (new arrays: earlier ones handed out
        stay as they were)."""
        n = self.task.n_agents
        obs, alive = self.obs.copy(), self.alive.copy()
        s = self.state
        pos, vel, head = s.positions.copy(), s.velocities.copy(), s.headings.copy()
        for b in idx:
            b = int(b)
            c = self.cores[b]
            live = c.live[0]
            obs[b] = 0.0
            obs[b, live] = c.obs[0]
            alive[b] = False
            alive[b, live] = True
            pos[b], vel[b], head[b] = 0.0, 0.0, 0.0
            pos[b, live] = c.state.positions[0]
            vel[b, live] = c.state.velocities[0]
            head[b, live] = c.state.headings[0]
            t = float(c.time()[0])
            single = c.single
            self._parts[b] = (
                _no_cells(n, t) if single is None else pad_partition(single, live, n, t)
            )
        self.obs, self.alive = obs, alive
        self.state = AgentState(pos, vel, head)
        parts = self._parts
        assert all(p is not None for p in parts)
        self.part = concat_batches(parts)  # type: ignore[arg-type]


def _no_cells(n: int, t: float) -> BatchedPartition:
    """The partition of an env whose whole team has failed: n empty cells, H_V = 0, and a
    covering radius of +inf (no agent is near any point)."""

    def z(*shape: int) -> _F:
        return np.zeros((1, *shape))

    return BatchedPartition(
        points=z(n, 2), t=np.array([t]), vertices=np.zeros((0, 2)),
        offsets=np.zeros(n + 1, dtype=np.int64), mass=z(n), centroid=z(n, 2),
        cost_per_agent=z(n), cost=np.zeros(1), polar_moment=z(n), cost_lower_bound=np.zeros(1),
        gradient=z(n, 2), covering_radius=np.array([np.inf]), total_mass=np.zeros(1),
        neighbor_index=np.zeros(0, dtype=np.int64),
        neighbor_offsets=np.zeros(n + 1, dtype=np.int64), integration_error=z(n),
    )  # fmt: skip
