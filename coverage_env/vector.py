"""B coverage environments stepped together on arrays (the training fast path).

:class:`VectorCoverageEnv` runs ``num_envs`` copies of ``voronoi_coverage_v0`` with the same
configuration in lock-step. Everything is an array with a leading env axis B and an agent
axis n: actions ``(B, n, 2)``, positions ``(B, n, 2)``, observations ``(B, n, D)``
(float32), rewards, terminations and truncations ``(B, n)``. No per-agent dicts and no
per-agent Python loops: one step runs the env's own pure functions
(:mod:`coverage_env.envs.core`: dynamics, observations, rewards) on all B n agents at once
and the partitions of all B environments with :func:`coverage_env.geometry.batched.
batched_partition` (one compiled call for the whole batch). With ``parallel`` (by default
for batches of at least 1024 agents) each thread of a pool (one per CPU) takes a range of
envs through the partition and the observations; the numbers are the same either way.

Same env, same numbers
----------------------
Env b of a ``VectorCoverageEnv(num_envs=B, **kwargs)`` reset with ``seed=s`` follows the
trajectory of ``voronoi_coverage_v0.parallel_env(**kwargs)`` reset with ``seed=s + b`` and
given the same actions: positions and observations agree to the last bit, rewards to
within 1e-15 relative (H_V is a sum of the H_i, whose order the geometry engine may change;
today they are equal too); the test suite checks it over full episodes with auto-resets. The seeding rule is the one of
Gymnasium's vector envs: ``reset(seed=s)`` seeds env b with ``s + b``; ``reset(seed=[s_0,
..., s_{B-1}])`` gives each env its own seed; ``reset()`` without a seed (and every
automatic reset) continues each env's own generator, as the parallel env's ``reset()`` does.

Auto-reset (Gymnasium's ``AutoresetMode.SAME_STEP``)
----------------------------------------------------
When env b's episode ends in a step (truncation at ``max_cycles``, or convergence with
``terminate_on_convergence``), the step returns ``terminations[b]`` / ``truncations[b]``
set for all its agents, the reward of that last transition, and as ``obs[b]`` the first
observation of its *next* episode (the env is reset at once, with its own generator). The
last observation of the finished episode is ``infos["final_obs"][b]`` (an ``(n, D)`` array;
``infos["final_obs"]`` is an object array of length B with None for envs that did not
finish, ``infos["_final_obs"]`` the (B,) mask), and the infos of that last step are in
``infos["final_info"]`` (same keys as below, with ``_key`` masks).

Infos
-----
``infos`` is a dict of arrays with a leading env axis: ``"cost"`` (B,) raw H_V,
``"cost_lower_bound"`` (B,) H_V,1, ``"covering_radius"`` (B,), ``"mass"`` (B, n) M_i,
``"centroid"`` (B, n, 2) C_i, ``"cost_i"`` (B, n) H_i, ``"t"`` (B,) time, ``"step"`` (B,)
steps into the episode. The parallel env's per-agent ``neighbors`` lists are ragged and not
copied out; :attr:`partition` (a :class:`~coverage_env.geometry.batched.BatchedPartition`)
holds them, ``partition.env(b)`` gives env b as a plain ``Partition``.

Not supported here
------------------
Agent failures (``failure_schedule``, ``failure_prob``) change the number of agents per env,
which a fixed ``(B, n)`` layout cannot hold: they raise ``ValueError`` (use
:class:`coverage_env.wrappers.sb3.SharedPolicyVecEnv` over parallel envs for them).
``render_mode="human"`` is not supported; ``"rgb_array"`` draws one env
(:meth:`render`).

Example
-------
>>> import numpy as np
>>> from coverage_env.vector import VectorCoverageEnv
>>> venv = VectorCoverageEnv(num_envs=4, scenario="uniform", n_agents=8)
>>> obs, infos = venv.reset(seed=0)
>>> obs.shape, infos["cost"].shape
((4, 8, 87), (4,))
>>> obs, rew, term, trunc, infos = venv.step(np.zeros((4, 8, 2)))
>>> rew.shape, term.dtype
((4, 8), dtype('bool'))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState, separate_coincident
from coverage_env.envs import core
from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv
from coverage_env.geometry.batched import (
    PARALLEL_MIN_AGENTS,
    BatchedPartition,
    batched_partition,
    concat_batches,
    num_threads,
    run_on_threads,
)
from coverage_env.observations import split_observations
from coverage_env.rewards import REWARD_KINDS

__all__ = ["VectorCoverageEnv"]

_F = NDArray[np.float64]
_FAST_SEPARATION_MAX = 64  # teams up to this size check separation with one O(B n^2) pass


class VectorCoverageEnv:
    """``num_envs`` copies of ``voronoi_coverage_v0`` stepped together on arrays.

    Parameters
    ----------
    num_envs : int
        B >= 1.
    parallel : bool, optional
        Step the envs on several threads (one per CPU this process may use,
        :func:`coverage_env.geometry.batched.num_threads`), each taking a range of envs
        through the partition and the observations (the compiled kernels release the
        GIL). Default None: threaded for batches of at least
        :data:`coverage_env.geometry.batched.PARALLEL_MIN_AGENTS` agents. Results are
        identical either way; threads pay off when the other cores are idle.
    **kwargs
        The keyword arguments of ``voronoi_coverage_v0.parallel_env`` (scenario, n_agents,
        domain, density, dynamics, sensing_radius, reward, ...), validated by the same code.
        ``failure_schedule``/``failure_prob`` and ``render_mode="human"`` are rejected;
        ``info_level`` is accepted but has no effect (the infos here are a few arrays,
        always complete: see the module docstring).

    Attributes
    ----------
    num_envs : B. num_agents : n. possible_agents : the agent names of one env.
    config : the shared :class:`~coverage_env.envs.core.CoverageConfig`.
    single_observation_space : one agent's observation space (the parallel env's).
    single_action_space : one agent's action space, ``Box(-1, 1, (2,), float32)``.
    observation_space : ``Box`` of shape (B, n, D) (a ``Dict`` of (B, n, ...) blocks with
        ``observation="dict"``). action_space : ``Box(-1, 1, (B, n, 2), float32)``.
    max_cycles : episode length.

    Notes
    -----
    See the module docstring for seeding, auto-reset and infos.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int, *, parallel: bool | None = None, **kwargs: Any) -> None:
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or num_envs < 1
        ):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if parallel is not None and not isinstance(parallel, bool):
            raise ValueError(f"parallel must be True, False or None, got {parallel!r}")
        self.parallel = parallel
        if kwargs.get("failure_schedule"):
            raise ValueError(
                "failure_schedule is not supported by VectorCoverageEnv (a fixed (B, n) "
                "layout cannot lose agents); use SharedPolicyVecEnv over parallel envs"
            )
        if kwargs.get("failure_prob", 0.0) not in (0, 0.0):
            raise ValueError(
                f"failure_prob={kwargs['failure_prob']!r} is not supported by "
                "VectorCoverageEnv; use SharedPolicyVecEnv over parallel envs"
            )
        if kwargs.get("render_mode") not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode must be None or 'rgb_array' for VectorCoverageEnv, got "
                f"{kwargs['render_mode']!r}"
            )
        # The parallel env validates every argument and resolves scenario defaults.
        self._template = VoronoiCoverageEnv(**kwargs)
        tpl = self._template
        self.kwargs = dict(kwargs)
        self.num_envs = int(num_envs)
        self.config: core.CoverageConfig = tpl.config
        self.possible_agents = list(tpl.possible_agents)
        self.num_agents = len(self.possible_agents)
        self.max_cycles = tpl.max_cycles
        self.terminate_on_convergence = tpl.terminate_on_convergence
        self.observation_mode = tpl.observation_mode
        self.render_mode = tpl.render_mode
        self._init_positions = tpl._init_positions
        self._cluster_corner = tpl._cluster_corner
        B, n = self.num_envs, self.num_agents
        agent0 = self.possible_agents[0]
        self.single_observation_space = tpl.observation_space(agent0)
        self.single_action_space = tpl.action_space(agent0)
        flat = self.single_observation_space
        if isinstance(flat, spaces.Box):
            self.obs_dim = int(flat.shape[0])
            self.observation_space: spaces.Space = spaces.Box(
                np.broadcast_to(flat.low, (B, n, self.obs_dim)),
                np.broadcast_to(flat.high, (B, n, self.obs_dim)),
                dtype=np.float32,
            )
        else:
            from coverage_env.observations import flat_observation_space

            self.obs_dim = int(flat_observation_space(self.config.observation).shape[0])
            blocks = {k: cast(spaces.Box, b) for k, b in cast(spaces.Dict, flat).spaces.items()}
            self.observation_space = spaces.Dict(
                {
                    k: spaces.Box(
                        np.broadcast_to(b.low, (B, n, *b.shape)),
                        np.broadcast_to(b.high, (B, n, *b.shape)),
                        dtype=np.float32,
                    )
                    for k, b in blocks.items()
                }
            )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(B, n, 2), dtype=np.float32)
        self.np_randoms: list[np.random.Generator | None] = [None] * B
        self._ready = False  # True once reset() ran; _state and _part are valid then
        self._state: AgentState = None  # type: ignore[assignment]
        self._part: BatchedPartition = None  # type: ignore[assignment]
        self._obs = np.zeros((B, n, self.obs_dim), dtype=np.float32)  # (B, n, D)
        self._steps = np.zeros(B, dtype=np.int64)  # (B,)
        self._renderer: Any = None

    # ------------------------------------------------------------------ read-only views
    @property
    def positions(self) -> _F:
        """Positions (B, n, 2) (a copy)."""
        self._require_reset()
        return self._state.positions.copy()

    @property
    def state(self) -> AgentState:
        """The agents' physical state (batch shape (B, n)); do not modify its arrays."""
        self._require_reset()
        return self._state

    @property
    def partition(self) -> BatchedPartition:
        """The true partitions of all envs after the last reset/step."""
        self._require_reset()
        return self._part

    @property
    def steps(self) -> NDArray[np.int64]:
        """(B,) steps into the current episode of each env."""
        return self._steps.copy()

    @property
    def time(self) -> _F:
        """(B,) time of each env."""
        return np.multiply(self._steps, self.config.dt, dtype=np.float64)

    def _require_reset(self) -> None:
        if not self._ready:
            raise ValueError("call reset() first")

    # ------------------------------------------------------------------ reset
    def _seeds(self, seed: Any) -> list[int | None]:
        B = self.num_envs
        if seed is None:
            return [None] * B
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            if seed < 0:
                raise ValueError(f"seed must be non-negative, got {seed!r}")
            return [int(seed) + b for b in range(B)]
        seeds = list(seed)
        if len(seeds) != B:
            raise ValueError(f"seed list has {len(seeds)} entries, expected num_envs={B}")
        for b, s in enumerate(seeds):
            if s is not None and (
                isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0
            ):
                raise ValueError(f"seed[{b}] must be a non-negative int or None, got {s!r}")
        return [None if s is None else int(s) for s in seeds]

    def _initial_state(self, b: int, given: _F | None) -> tuple[_F, _F | None]:
        """Starting positions (n, 2) and headings of env b (as the parallel env's reset)."""
        cfg = self.config
        n = self.num_agents
        rng = self.np_randoms[b]
        if rng is None:  # pragma: no cover - reset() seeds every env it resets
            raise RuntimeError(f"env {b} has no generator")
        if given is not None:
            p = self._template._check_positions(given, n)
        elif isinstance(self._init_positions, str):
            p = core.initial_positions(
                cfg.domain,
                n,
                rng,
                self._init_positions,
                corner=self._cluster_corner,
                min_separation=cfg.min_separation,
            )
        else:
            p = self._init_positions.copy()
        heads = None
        if cfg.dynamics.name == "unicycle":
            heads = rng.uniform(-np.pi, np.pi, n)
        return p, heads

    def reset(
        self, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset all envs (or those in ``options["reset_mask"]``, a (B,) bool array).

        Parameters
        ----------
        seed : int s (env b gets s + b), a list of B ints/None, or None (continue each env's
            generator; a never-seeded env draws fresh entropy).
        options : ``{"initial_positions": (n, 2) or (B, n, 2) array}`` places the agents
            for this episode; ``{"reset_mask": (B,) bool}`` resets only those envs.

        Returns
        -------
        obs : (B, n, D) float32 (dict of blocks with ``observation="dict"``); infos : dict.
        """
        B, n = self.num_envs, self.num_agents
        options = options or {}
        mask = options.get("reset_mask")
        if mask is None:
            idx = np.arange(B)
        else:
            m = np.asarray(mask)
            if m.shape != (B,) or m.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a ({B},) bool array, got {m!r}")
            if not self._ready and not m.all():
                raise ValueError("the first reset must reset every env (reset_mask all True)")
            idx = np.flatnonzero(m)
        seeds = self._seeds(seed)
        given = options.get("initial_positions")
        if given is not None:
            g = np.asarray(given, dtype=np.float64)
            if g.shape == (n, 2):
                g = np.broadcast_to(g, (B, n, 2))
            elif g.shape != (B, n, 2):
                raise ValueError(
                    f"initial_positions must have shape ({n}, 2) or ({B}, {n}, 2), got {g.shape}"
                )
        for b in idx:
            if seeds[b] is not None or self.np_randoms[b] is None:
                self.np_randoms[b] = seeding.np_random(seeds[b])[0]
        self._reset_envs(idx, None if given is None else g)
        return self._out_obs(self._obs), self._infos(slice(None))

    def _reset_envs(self, idx: NDArray[np.intp], given: _F | None) -> None:
        """Draw new episodes for envs ``idx`` and compute their partitions/observations."""
        B, n = self.num_envs, self.num_agents
        pos = np.empty((idx.size, n, 2))
        heads = np.zeros((idx.size, n))
        for k, b in enumerate(idx):
            try:
                p, h = self._initial_state(int(b), None if given is None else given[b])
            except ValueError as err:
                raise ValueError(f"env {int(b)}: {err}") from None
            pos[k] = p
            if h is not None:
                heads[k] = h
        fresh = AgentState.at(pos, headings=heads)
        t0 = np.zeros(idx.size)
        part, obs = self._evaluate(fresh, t0)
        if not self._ready or idx.size == B:
            self._state, self._part, self._obs = fresh, part, obs
            self._steps = np.zeros(B, dtype=np.int64)
            self._ready = True
            return
        s = self._state
        p2, v2, h2 = s.positions.copy(), s.velocities.copy(), s.headings.copy()
        p2[idx], v2[idx], h2[idx] = fresh.positions, fresh.velocities, fresh.headings
        self._state = AgentState(p2, v2, h2)
        self._obs[idx] = obs
        self._part = _merge(self._part, part, idx)
        self._steps[idx] = 0

    # ------------------------------------------------------------------ step
    def _check_actions(self, actions: Any) -> _F:
        B, n = self.num_envs, self.num_agents
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"actions must be a numeric array of shape ({B}, {n}, 2), got {actions!r}"
            ) from None
        if a.shape != (B, n, 2):
            raise ValueError(f"actions must have shape ({B}, {n}, 2), got {a.shape}")
        bad = core.check_actions(a.reshape(B * n, 2))
        if bad.size:
            b, i = divmod(int(bad[0]), n)
            raise ValueError(
                f"action of env {b}, agent {self.possible_agents[i]!r} is not finite: "
                f"{a[b, i].tolist()}"
            )
        return a

    def step(self, actions: Any) -> tuple[Any, _F, NDArray[np.bool_], NDArray[np.bool_], dict]:
        """Advance every env one step (auto-resetting those whose episode ends).

        Parameters
        ----------
        actions : (B, n, 2) array; finite out-of-range values are clipped (as in the
            parallel env). NaN/inf or a wrong shape raise ``ValueError`` naming the env and
            the agent; the state is then unchanged.

        Returns
        -------
        obs : (B, n, D) float32, rewards : (B, n) float64, terminations, truncations :
        (B, n) bool, infos : dict (see the module docstring).
        """
        self._require_reset()
        a = self._check_actions(actions)  # validated before any state changes
        cfg = self.config
        B, n = self.num_envs, self.num_agents
        new = self._advance(self._state, a)
        steps = self._steps + 1
        t = np.multiply(steps, cfg.dt, dtype=np.float64)
        prev_cost = self._part.cost
        part, obs = self._evaluate(new, t)
        rew = _rewards(cfg.reward, part, prev_cost, cfg.domain.area)
        self._state, self._part, self._obs, self._steps = new, part, obs, steps
        truncated = steps >= self.max_cycles  # (B,)
        if self.terminate_on_convergence is not None:
            d = part.points - part.centroid
            dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
            terminated = dist.max(axis=1) <= self.terminate_on_convergence * cfg.domain.diameter
        else:
            terminated = np.zeros(B, dtype=bool)
        infos = self._infos(slice(None))
        done = truncated | terminated
        if done.any():
            idx = np.flatnonzero(done)
            final_obs = np.full(B, None, dtype=object)
            out = self._out_obs(obs)
            for b in idx:
                final_obs[b] = (
                    out[b].copy()
                    if isinstance(out, np.ndarray)
                    else {k: v[b].copy() for k, v in out.items()}
                )
            final_info = {k: v.copy() for k, v in infos.items()}
            for k in list(final_info):
                final_info["_" + k] = done.copy()
            self._reset_envs(idx, None)
            infos = self._infos(slice(None))
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
        term = np.repeat(terminated[:, None], n, axis=1)
        trunc = np.repeat(truncated[:, None], n, axis=1)
        return self._out_obs(self._obs), rew, term, trunc, infos

    def _advance(self, state: AgentState, actions: _F) -> AgentState:
        """:func:`core.advance` for all envs.

        ``core.advance`` ends with :func:`coverage_env.dynamics.separate_coincident`, env by
        env (agents that would end within ``min_separation`` of another stay put, with zero
        velocity). For small teams the batch is advanced without that rule, every env is
        checked in one (B, n, n) pass for a pair closer than ``2 min_separation`` (a
        superset of the pairs the rule acts on), and the rule is applied to the flagged envs
        only; the other envs are untouched by it, so the result is identical."""
        cfg = self.config
        B, n = self.num_envs, self.num_agents
        if n == 1 or n > _FAST_SEPARATION_MAX or B == 1:
            return core.advance(cfg, state, actions)
        new = cfg.dynamics.step(state, actions, cfg.dt, cfg.domain, 0.0)
        close = _close_pairs()(new.positions, 4.0 * cfg.min_separation**2)  # (B,) bool
        if not close.any():
            return new
        pos, vel = new.positions.copy(), new.velocities.copy()
        for b in np.flatnonzero(close):
            held = separate_coincident(pos[b], state.positions[b], cfg.min_separation)
            vel[b][held] = 0.0
        return AgentState(pos, vel, new.headings)

    # ------------------------------------------------------------------ evaluation
    def _evaluate(self, state: AgentState, t: _F) -> tuple[BatchedPartition, NDArray[np.float32]]:
        """Partitions and observations of the envs in ``state`` (batch (Bs, n)) at times t."""
        cfg = self.config
        Bs, n = state.positions.shape[:2]
        if (
            self._threaded(Bs)
            and cfg.geometry_method == "fast"
            and not cfg.needs_sensed_cells
            and not cfg.observation.include_mass_centroid
            and (cfg.density.is_static or np.all(t == t[0]))
        ):
            return self._evaluate_on_threads(state, t)
        part = batched_partition(
            state.positions,
            cfg.domain,
            cfg.density,
            t,
            subdivisions=cfg.subdivisions,
            method=cfg.geometry_method,
            parallel=self.parallel,
        )
        if cfg.density.is_static or np.all(t == t[0]):
            obs = self._observe(state, part, np.arange(Bs), float(t[0]))
        else:  # a time-varying density seen at different times: one call per time
            obs = np.empty((Bs, n, self.obs_dim), dtype=np.float32)
            for tv in np.unique(t):
                sel = np.flatnonzero(t == tv)
                sub = _take_partition(part, sel)
                obs[sel] = self._observe(state_take(state, sel), sub, np.arange(sel.size), tv)
        return part, obs

    def _evaluate_on_threads(
        self, state: AgentState, t: _F
    ) -> tuple[BatchedPartition, NDArray[np.float32]]:
        """:meth:`_evaluate` with each thread taking a range of envs through the partition
        and the observations (one hand-off per step; a thread's Python glue overlaps the
        other's compiled work), then the range partitions joined. Every env is computed
        exactly as on one thread."""
        cfg = self.config
        Bs, n = state.positions.shape[:2]
        obs = np.empty((Bs, n, self.obs_dim), dtype=np.float32)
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
                )
            except ValueError:  # name the bad env by its index in the whole batch
                for b in range(b0, b1):
                    try:
                        cfg.domain.validate_points(state.positions[b])
                    except ValueError as err:
                        raise ValueError(f"env {b}: {err}") from None
                raise
            obs[b0:b1] = self._observe(state_take(state, np.s_[b0:b1]), sub, np.arange(b1 - b0), tv)
            parts[b0] = sub

        run_on_threads(chunk, Bs)
        return concat_batches([parts[b] for b in sorted(parts)]), obs

    def _observe(
        self, state: AgentState, part: BatchedPartition, envs: NDArray[np.intp], t: float
    ) -> NDArray[np.float32]:
        """Observations (Bs, n, D) of all agents of the envs of ``state``/``part`` at one
        time t: :func:`core.observe` on the Bs n stacked agents in one call.

        With ``include_mass_centroid`` the observation normalises masses by each env's total
        mass, which one stacked call cannot express: then core.observe runs per env."""
        cfg = self.config
        Bs, n = state.positions.shape[:2]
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
            out = np.empty((Bs, n, self.obs_dim), dtype=np.float32)
            for b in range(Bs):
                out[b] = core.observe(
                    cfg, state_take(state, b), part.env(b), None if sensed is None else sensed[b], t
                )
            return out
        N = Bs * n
        flat_state = AgentState(
            state.positions.reshape(N, 2),
            state.velocities.reshape(N, 2),
            state.headings.reshape(N),
        )
        stacked = _stacked_range(part, 0, Bs)
        stacked_sensed = None if sensed is None else _stack_sensed(sensed, n)
        # core.observe reads only the fields _StackedPartition has
        out = core.observe(cfg, flat_state, cast(Any, stacked), stacked_sensed, t)
        return out.reshape(Bs, n, -1)

    def _threaded(self, B: int) -> bool:
        """Whether work over B envs is split over threads (the rule of batched_partition)."""
        if self.parallel is None:
            return B * self.num_agents >= PARALLEL_MIN_AGENTS and B > 1 and num_threads() > 1
        return bool(self.parallel) and B > 1 and num_threads() > 1

    def _out_obs(self, obs: NDArray[np.float32]) -> Any:
        if self.observation_mode == "flat":
            return obs.copy()
        return {k: v.copy() for k, v in split_observations(obs, self.config.observation).items()}

    def _infos(self, sel: Any) -> dict[str, Any]:
        part = self._part
        return {
            "cost": part.cost[sel].copy(),
            "cost_lower_bound": part.cost_lower_bound[sel].copy(),
            "covering_radius": part.covering_radius[sel].copy(),
            "mass": part.mass[sel].copy(),
            "centroid": part.centroid[sel].copy(),
            "cost_i": part.cost_per_agent[sel].copy(),
            "t": (self._steps[sel] * self.config.dt),
            "step": self._steps[sel].copy(),
        }

    # ------------------------------------------------------------------ rendering
    def render(self, env_index: int = 0) -> NDArray[np.uint8] | None:
        """Frame (H, W, 3) uint8 of env ``env_index`` (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; returning None")
            return None
        self._require_reset()
        B = self.num_envs
        if (
            isinstance(env_index, bool)
            or not isinstance(env_index, (int, np.integer))
            or not (0 <= env_index < B)
        ):
            raise ValueError(f"env_index must be an integer in [0, {B}), got {env_index!r}")
        if self._renderer is None:
            from coverage_env.rendering import Renderer

            self._renderer = Renderer(
                self.config.domain,
                self.config.density,
                size=self._template.render_size,
                mode="rgb_array",
                fps=VoronoiCoverageEnv.metadata["render_fps"],
            )
        s = self._state
        return self._renderer.draw(
            positions=s.positions[env_index],
            partition=self._part.env(int(env_index)),
            t=float(self.time[env_index]),
            trails=None,
            headings=s.headings[env_index] if self.config.dynamics.name == "unicycle" else None,
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        return f"VectorCoverageEnv(num_envs={self.num_envs}, n_agents={self.num_agents})"


# ---------------------------------------------------------------------- helpers
_close_kernel: Any = None


def _close_pairs() -> Any:
    """Compiled check (cached on disk; it calls no other compiled code): for positions
    (B, n, 2) and a squared threshold, a (B,) bool array, True where env b has two agents
    closer than the threshold."""
    global _close_kernel
    if _close_kernel is None:
        from numba import njit

        @njit(cache=True)
        def close_pairs(p, thr2):
            B, n = p.shape[0], p.shape[1]
            out = np.zeros(B, dtype=np.bool_)
            for b in range(B):
                for i in range(n):
                    xi = p[b, i, 0]
                    yi = p[b, i, 1]
                    for j in range(i + 1, n):
                        dx = p[b, j, 0] - xi
                        dy = p[b, j, 1] - yi
                        if dx * dx + dy * dy < thr2:
                            out[b] = True
                            break
                    if out[b]:
                        break
            return out

        _close_kernel = close_pairs
    return _close_kernel


def state_take(state: AgentState, idx: int | slice | NDArray[np.intp]) -> AgentState:
    """The envs ``idx`` of a batched state."""
    return AgentState(state.positions[idx], state.velocities[idx], state.headings[idx])


@dataclass(frozen=True)
class _StackedPartition:
    """The fields of a Partition that :func:`core.observe` reads, over B n stacked agents
    (neighbour indices are stacked indices)."""

    vertices: _F
    offsets: NDArray[np.int64]
    neighbor_index: NDArray[np.int64]
    neighbor_offsets: NDArray[np.int64]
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


def _rewards(kind: str, part: BatchedPartition, prev_cost: _F, area: float) -> _F:
    """Rewards (B, n): :func:`coverage_env.rewards.compute_rewards` for every env at once
    (same formulas and scale ``s = n / (M_total * area)``, 0 without mass)."""
    B, n = part.mass.shape
    denom = part.total_mass * float(area)
    ok = np.isfinite(denom) & (denom > 0)
    s = np.where(ok, float(n) / np.where(ok, denom, 1.0), 0.0)  # (B,)
    if kind == "team":
        return np.repeat((-part.cost * s)[:, None], n, axis=1)
    if kind == "local":
        return -part.cost_per_agent * s[:, None]
    if kind == "improvement":
        return np.repeat(((prev_cost - part.cost) * s)[:, None], n, axis=1)
    raise ValueError(f"unknown reward {kind!r}; expected one of {REWARD_KINDS}")


def _take_partition(part: BatchedPartition, idx: NDArray[np.intp]) -> BatchedPartition:
    """The envs ``idx`` of a batched partition (stacked indices renumbered)."""
    from coverage_env.geometry.batched import _from_partitions

    return _from_partitions([part.env(int(b)) for b in idx], part.t[idx])


def _merge(old: BatchedPartition, new: BatchedPartition, idx: NDArray[np.intp]) -> BatchedPartition:
    """``old`` with envs ``idx`` replaced by the envs of ``new`` (in order)."""
    from coverage_env.geometry.batched import _from_partitions

    B = old.num_envs
    pos = {int(b): k for k, b in enumerate(idx)}
    parts = [new.env(pos[b]) if b in pos else old.env(b) for b in range(B)]
    t = old.t.copy()
    t[idx] = new.t
    return _from_partitions(parts, t)
