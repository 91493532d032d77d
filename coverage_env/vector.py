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
with the current engine they are equal too); the test suite checks it over full episodes with auto-resets. The seeding rule is the one of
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
steps into the episode, ``"alive"`` (B, n) which agents are in the team (all True unless
agents fail or arrive: see below). The parallel env's per-agent ``neighbors`` lists are ragged and not
copied out; :attr:`partition` (a :class:`~coverage_env.geometry.batched.BatchedPartition`)
holds them, ``partition.env(b)`` gives env b as a plain ``Partition``.

Spaces
------
A :class:`gymnasium.vector.VectorEnv`: ``single_observation_space`` is one env's team
observation, ``Box`` of shape (n, D) (a ``Dict`` of (n, ...) blocks with
``observation="dict"``; ``{"maps": (n, 5, K, K), "vector": (n, D)}`` with ``"maps"``, and
``(n, 5 K K + D)`` with ``"maps_flat"``), ``single_action_space`` is ``Box(-1, 1, (n, 2), float32)``;
``observation_space`` and ``action_space`` add the leading B. ``agent_observation_space``
and ``agent_action_space`` are one agent's spaces (the parallel env's).

Architecture
------------
The env is the simulation core (:class:`coverage_env.envs.batch.BatchCore`, shared with the
parallel env) plus auto-reset and array infos; arguments are validated by
:func:`coverage_env.envs.spec.make_task`, the parallel env's own validation.

Changing teams (failures, arrivals)
-----------------------------------
With ``failure_schedule``, ``failure_prob`` or ``arrival_schedule`` each env's team follows
its own course, which one compiled (B, m) batch cannot hold: the env then runs one core per
env (:class:`coverage_env.envs.teams.TeamBatch`, the parallel env's own core, so env b
still equals ``parallel_env(**kwargs)`` reset with ``seed + b``, bit for bit) and keeps the
(B, n) arrays of all n possible agents, padded, with the mask ``infos["alive"]`` (B, n)
(also :attr:`alive`): observations, positions and rewards are 0 for absent agents (not yet
arrived, or failed), their cells in :attr:`partition` are empty, and their actions are
ignored. In the step in which an agent fails, ``terminations[b, i]`` is True and its row of
``obs`` holds its last observation (as the parallel env returns it); from the next step on
its row is zeros. An arriving agent's row comes alive in the step it arrives. An env whose
whole team has failed is terminated (and auto-reset). ``options["initial_positions"]`` then
lists the team present at reset, (m, 2) or (B, m, 2). Without team changes ``alive`` is all
True and nothing of this costs anything.

Not supported here
------------------
``render_mode="human"`` is not supported; ``"rgb_array"`` draws one env (:meth:`render`).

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

import inspect
from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.args import ARG_NAMES, check_names, signature
from coverage_env.envs.batch import BatchCore
from coverage_env.envs.spec import check_int, check_seed, make_task
from coverage_env.envs.teams import TeamBatch
from coverage_env.geometry.batched import BatchedPartition
from coverage_env.observations import (
    agent_observation_space,
    map_observation_size,
    observation_size,
    split_map_observations,
    split_observations,
)
from coverage_env.rendering import RendererFreeCopies

__all__ = ["VectorCoverageEnv"]

_F = NDArray[np.float64]


def _batched_box(box: spaces.Box, lead: tuple[int, ...]) -> spaces.Box:
    return spaces.Box(
        np.broadcast_to(box.low, (*lead, *box.shape)),
        np.broadcast_to(box.high, (*lead, *box.shape)),
        dtype=np.float32,
    )


def _batched(space: spaces.Space, lead: tuple[int, ...]) -> spaces.Space:
    if isinstance(space, spaces.Box):
        return _batched_box(space, lead)
    d = cast(spaces.Dict, space)
    return spaces.Dict({k: _batched_box(cast(spaces.Box, b), lead) for k, b in d.spaces.items()})


class VectorCoverageEnv(RendererFreeCopies, gymnasium.vector.VectorEnv):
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
        ``render_mode="human"`` is rejected; failures and arrivals are supported with
        padded arrays and an ``alive`` mask (see the module docstring); ``info_level`` is accepted but has no effect (the infos here are a few arrays,
        always complete: see the module docstring).

    Attributes
    ----------
    num_envs : B. num_agents : n. possible_agents : the agent names of one env.
    config : the shared :class:`~coverage_env.envs.core.CoverageConfig`; task : the
        :class:`~coverage_env.envs.spec.TaskSpec`.
    single_observation_space : one env's (n, D) team observation space.
    single_action_space : ``Box(-1, 1, (n, 2), float32)``.
    observation_space, action_space : the same with the leading B.
    agent_observation_space, agent_action_space : one agent's spaces.
    max_cycles : episode length.

    Notes
    -----
    See the module docstring for seeding, auto-reset and infos.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int, *, parallel: bool | None = None, **kwargs: Any) -> None:
        B = check_int("num_envs", num_envs, 1)
        if parallel is not None and not isinstance(parallel, bool):
            raise ValueError(f"parallel must be True, False or None, got {parallel!r}")
        render_mode = kwargs.pop("render_mode", None)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode must be None or 'rgb_array' for VectorCoverageEnv, got "
                f"{render_mode!r}"
            )
        render_size = check_int("render_size", kwargs.pop("render_size", 512), 64)
        kwargs.pop("trail_length", None)
        check_names(kwargs, ARG_NAMES, "VectorCoverageEnv()")
        self.kwargs = dict(kwargs, render_mode=render_mode)
        cfg, task = make_task(**kwargs)
        self.config: core.CoverageConfig = cfg
        self.task = task
        self.parallel = parallel
        self.num_envs = B
        self.possible_agents = task.possible_agents
        self.num_agents = n = task.n_agents
        self.max_cycles = task.max_cycles
        self.terminate_on_convergence = task.terminate_on_convergence
        self.observation_mode = task.observation_mode
        self.render_mode = render_mode
        self.render_size = render_size
        ocfg = cfg.observation
        self.agent_observation_space: spaces.Space = agent_observation_space(
            task.observation_mode, ocfg, task.maps
        )
        # the length of one agent's flat form (maps first with "maps"/"maps_flat")
        self.obs_dim = int(
            observation_size(ocfg) if task.maps is None else map_observation_size(ocfg, task.maps)
        )
        self.agent_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.single_observation_space = _batched(self.agent_observation_space, (n,))
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(n, 2), dtype=np.float32)
        self.observation_space = _batched(self.agent_observation_space, (B, n))
        self.action_space = spaces.Box(-1.0, 1.0, shape=(B, n, 2), dtype=np.float32)
        # a team that changes size cannot share a compiled (B, m) batch: one core per env
        self.team_changes = task.has_failures or task.has_arrivals
        self._core: BatchCore | TeamBatch = (
            TeamBatch(cfg, task, B, parallel=parallel)
            if self.team_changes
            else BatchCore(cfg, task, B, parallel=parallel)
        )
        self._renderer: Any = None

    # ------------------------------------------------------------------ read-only views
    @property
    def np_randoms(self) -> list[np.random.Generator | None]:
        """Each env's generator (None before the first reset)."""
        return list(self._core.rngs)

    @property
    def positions(self) -> _F:
        """Positions (B, n, 2) (a copy)."""
        self._require_reset()
        return self._core.state.positions.copy()

    @property
    def state(self) -> AgentState:
        """The agents' physical state (batch shape (B, n)); do not modify its arrays."""
        self._require_reset()
        return self._core.state

    @property
    def alive(self) -> NDArray[np.bool_]:
        """(B, n) bool: which agents are in each env's team (all, without failures or
        arrivals); a copy."""
        self._require_reset()
        if self.team_changes:
            return self._core.alive.copy()
        return np.ones((self.num_envs, self.num_agents), dtype=bool)

    @property
    def partition(self) -> BatchedPartition:
        """The true partitions of all envs after the last reset/step."""
        self._require_reset()
        assert self._core.part is not None
        return self._core.part

    @property
    def steps(self) -> NDArray[np.int64]:
        """(B,) steps into the current episode of each env."""
        return self._core.steps.copy()

    @property
    def time(self) -> _F:
        """(B,) time of each env."""
        return self._core.time()

    def _require_reset(self) -> None:
        if not self._core.ready:
            raise ValueError("call reset() first")

    # ------------------------------------------------------------------ reset
    def _seeds(self, seed: Any) -> list[int | None]:
        B = self.num_envs
        if seed is None:
            return [None] * B
        if isinstance(seed, (list, tuple, np.ndarray)):
            seeds = list(seed)
            if len(seeds) != B:
                raise ValueError(f"seed list has {len(seeds)} entries, expected num_envs={B}")
            return [check_seed(s, f"seed[{b}]") for b, s in enumerate(seeds)]
        s = check_seed(seed)
        assert s is not None
        return [s + b for b in range(B)]

    def reset(  # type: ignore[override]
        self,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Reset all envs (or those in ``options["reset_mask"]``, a (B,) bool array).

        Parameters
        ----------
        seed : int s (env b gets s + b), a list of B ints/None, or None (continue each env's
            generator; a never-seeded env draws fresh entropy).
        options : ``{"initial_positions": (n, 2) or (B, n, 2) array}`` places the agents
            for this episode; ``{"reset_mask": (B,) bool}`` resets only those envs (an
            all-False mask resets none).

        Returns
        -------
        obs : (B, n, D) float32 (dict of blocks with ``observation="dict"`` or ``"maps"``);
        infos : dict.
        """
        B = self.num_envs
        n = self.task.initial_agents.size  # the team at reset (all but the arrivals)
        c = self._core
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        options = options or {}
        mask = options.get("reset_mask")
        if mask is None:
            idx = np.arange(B)
        else:
            m = np.asarray(mask)
            if m.shape != (B,) or m.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a ({B},) bool array, got {m!r}")
            if not c.ready and not m.all():
                raise ValueError("the first reset must reset every env (reset_mask all True)")
            idx = np.flatnonzero(m)
        seeds = self._seeds(seed)
        given = options.get("initial_positions")
        g = None
        if given is not None:
            if isinstance(given, str):
                raise ValueError(
                    "options['initial_positions'] must be an array; the modes 'uniform' and "
                    f"'clustered' are constructor arguments, got {given!r}"
                )
            try:
                g = np.asarray(given, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(
                    f"initial_positions must be a numeric array, got {given!r}"
                ) from None
            if g.shape == (n, 2):
                g = np.broadcast_to(g, (B, n, 2))
            elif g.shape != (B, n, 2):
                raise ValueError(
                    f"initial_positions must have shape ({n}, 2) or ({B}, {n}, 2), got {g.shape}"
                )
        c.seed([seeds[b] if b in set(idx.tolist()) else None for b in range(B)])
        c.reset(idx, g)
        return self._out_obs(c.obs), self._infos()

    # ------------------------------------------------------------------ step
    def _check_actions(self, actions: Any) -> _F:
        B, n = self.num_envs, self.num_agents
        a = np.asarray(actions)
        if a.dtype.kind not in "biuf":
            raise ValueError(
                f"actions must be a real numeric array of shape ({B}, {n}, 2), got dtype {a.dtype}"
            )
        if a.shape != (B, n, 2):
            raise ValueError(f"actions must have shape ({B}, {n}, 2), got {a.shape}")
        return a.astype(np.float64, copy=False)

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
        a = self._check_actions(actions)
        B, n = self.num_envs, self.num_agents
        c = self._core
        res = c.step(a)  # raises before any state changes
        rew = res.rewards if res.rewards.ndim == 2 else np.repeat(res.rewards[:, None], n, axis=1)
        truncated, terminated = res.truncated, res.terminated
        if self.team_changes:  # per agent: the team after the step and who left in it
            alive = c.alive
            failed = np.zeros_like(alive) if res.failed is None else res.failed
            term = failed | (terminated[:, None] & alive)
            trunc = truncated[:, None] & alive
        else:
            term = np.repeat(terminated[:, None], n, axis=1)
            trunc = np.repeat(truncated[:, None], n, axis=1)
        infos = self._infos()
        done = truncated | terminated
        if done.any():
            idx = np.flatnonzero(done)
            final_obs = np.full(B, None, dtype=object)
            out = self._out_obs(c.obs)
            for b in idx:
                final_obs[b] = (
                    out[b].copy()
                    if isinstance(out, np.ndarray)
                    else {k: v[b].copy() for k, v in out.items()}
                )
            final_info = {k: v.copy() for k, v in infos.items()}
            for k in list(final_info):
                final_info["_" + k] = done.copy()
            c.reset(idx, None)
            infos = self._infos()
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
        return self._out_obs(c.obs), rew, term, trunc, infos

    def _out_obs(self, obs: NDArray[np.float32]) -> Any:
        mode = self.observation_mode
        if mode == "flat" or mode == "maps_flat":
            return obs.copy()
        if mode == "maps":
            assert self.task.maps is not None
            blocks = split_map_observations(obs, self.config.observation, self.task.maps)
        else:
            blocks = split_observations(obs, self.config.observation)
        return {k: v.copy() for k, v in blocks.items()}

    def _infos(self) -> dict[str, Any]:
        part = self._core.cells  # the partitions' per-env and per-agent values
        assert part is not None
        steps = self._core.steps
        extra: dict[str, Any] = {}
        if self._core.known is not None:
            c0 = self._core.cost0
            extra = {
                "exploration_ratio": self._core.exploration_ratio(),
                "normalized_cost": np.where(c0 > 0, part.cost / np.where(c0 > 0, c0, 1.0), 0.0),
            }
        return extra | {
            "cost": part.cost.copy(),
            "cost_lower_bound": part.cost_lower_bound.copy(),
            "covering_radius": part.covering_radius.copy(),
            "mass": part.mass.copy(),
            "centroid": part.centroid.copy(),
            "cost_i": part.cost_per_agent.copy(),
            "t": steps * self.config.dt,
            "step": steps.copy(),
            "alive": self.alive,
        }

    def env_config(self, b: int) -> core.CoverageConfig:
        """Env b's constants for its current episode (its own density where the scenario
        draws one per episode)."""
        return self._core.env_configs[b]

    # ------------------------------------------------------------------ rendering
    def render(self, env_index: int = 0) -> NDArray[np.uint8] | None:  # type: ignore[override]
        """Frame (H, W, 3) uint8 of env ``env_index`` (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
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
            from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv
            from coverage_env.rendering import Renderer

            self._renderer = Renderer(
                self.config.domain,
                self.config.density,
                size=self.render_size,
                mode="rgb_array",
                fps=VoronoiCoverageEnv.metadata["render_fps"],
            )
        s = self._core.state
        b = int(env_index)
        live = self.alive[b]
        return self._renderer.draw(
            positions=s.positions[b][live],
            partition=self._core.env_partition(b),
            t=float(self.time[b]),
            trails=None,
            headings=s.headings[b][live] if self.config.dynamics.heading else None,
        )

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        return f"VectorCoverageEnv(num_envs={self.num_envs}, n_agents={self.num_agents})"


VectorCoverageEnv.__init__.__signature__ = signature(  # type: ignore[attr-defined]
    leading=(
        inspect.Parameter("num_envs", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation="int"),
        inspect.Parameter(
            "parallel", inspect.Parameter.KEYWORD_ONLY, default=None, annotation="bool | None"
        ),
    ),
    self=True,
)
