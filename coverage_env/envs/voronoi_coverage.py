"""Voronoi coverage: n mobile sensors spread over a convex polygon to cover a density.

This environment is the coverage problem of Cortes, Martinez, Karatas and Bullo, "Coverage
control for mobile sensing networks: variations on a theme". n agents move inside a convex
polygon Q. At every step each agent owns its cell of the bounded Voronoi partition of Q;
the team is scored by the locational cost (eq. (1)/(3))::

    H_V(P, t) = sum_i  integral over V_i of ||q - p_i||^2 phi(q, t) dq

whose critical points are the centroidal Voronoi configurations reached by Lloyd's algorithm.

=================== ==============================================================
Import              ``from coverage_env import voronoi_coverage_v0``
Actions             Continuous
Parallel API        Yes (native); AEC through ``voronoi_coverage_v0.env()``
Agents              ``agents = ["agent_0", ..., "agent_{n-1}"]``
Agents number       ``n_agents`` (scenario default, 16 for ``paper-fig1``)
Action shape        (2,)
Action values       Box(-1, 1, (2,), float32)
Observation shape   (D,) with D given by :func:`coverage_env.observations.observation_size`
                    (87 for the defaults with the single integrator)
Observation values  [-1, 1]
State shape         (n (6 + 2 [velocity/heading]) + 1,)
State values        [-1, 1]
=================== ==============================================================

Description
-----------
Agents sense their own Voronoi cell (or, with a limited ``sensing_radius``, the cell
W(p_i, R) of eq. (5) built from the agents within R) and its density. The paper's
controllers (Lloyd, saturated distributed Lloyd, p-center, tracking) ship in ``baselines``
and act through :meth:`VoronoiCoverageEnv.agent_views`.

Architecture
------------
The env is the simulation core (:class:`coverage_env.envs.batch.BatchCore`) at B = 1 plus
the PettingZoo dicts. Its arguments are validated once by
:func:`coverage_env.envs.spec.make_task`, the same code the vector env and the centralized
twin use; the core runs the pure functions of :mod:`coverage_env.envs.core` (one compiled
move, the partition of :mod:`coverage_env.geometry`, sensing, observations of
:mod:`coverage_env.observations`, the Reward objects of :mod:`coverage_env.rewards`, one
convergence rule) and commits a step only once all of it has succeeded.

Action Space
------------
``Box(-1, 1, (2,), float32)`` for every dynamics; the physical command is
``action * action_scale``:

- ``single_integrator``: velocity; the action is clipped to the box, then saturated to unit
  norm, so ``||u|| <= max_speed`` (the paper's Section 4); ``p <- p + dt u``.
- ``double_integrator``: acceleration (same clipping, scale ``max_accel``, default
  ``2 max_speed``); ``v <- v + dt a`` with ``||v|| <= max_speed``; ``p <- p + dt v``.
- ``unicycle``: ``(v, omega)`` scaled by ``(max_speed, max_turn_rate)``, clipped to the box.

Finite out-of-range actions are clipped (not an error). NaN or inf entries, a wrong shape,
an action for an agent that is not alive or unknown, or a missing action for a live agent
raise ``ValueError`` naming the agent; the env's state is then unchanged. Agents never
leave Q: every step ends with the projection onto Q (the double integrator loses its
outward velocity there), and two agents never end a step at the same point (those that
would stay where they were).

Observation Space
-----------------
Local, fixed shape, in the agent's frame, normalised by the diameter of Q (the full table of
blocks is in :mod:`coverage_env.observations`; :func:`observation_layout` gives the slices):
own position in Q, own velocity (double integrator) or heading (unicycle), own cell's vertices
relative to the agent padded to ``max_vertices`` with a mask, Voronoi neighbours nearest first
padded to ``max_neighbors`` with a mask, a ``patch_size`` x ``patch_size`` patch of density
samples, and optionally (``include_mass_centroid``) the cell mass and centroid offset.
``observation="dict"`` gives the same blocks as a ``Dict`` space.

State
-----
``state()`` (for centralized critics) concatenates, over all possible agents in order:
positions ``(p - centroid(Q)) / D`` (2n), velocities ``v / v_max`` or headings
``(cos, sin)`` (2n, not for the single integrator), centroid offsets ``(C_i - p_i) / D``
(2n), mass fractions ``M_i / M_total`` (n), alive flags (n), then ``t / (max_cycles dt)``
(1). Failed agents have zeros and alive 0.

Rewards
-------
``reward="team"`` (default): every agent gets ``-H_V * n / (M_total * area(Q))`` (n live
agents, M_total the integral of phi over Q). For the uniform density the optimum is about
-0.16 (Gersho's constant), so values compare across domains, densities and n.
``"local"``: ``-H_i`` with the same scale. ``"improvement"``: ``(H_V(t-1) - H_V(t))`` with the
same scale. ``"difference"``: agent i's own first-order share of the improvement,
``-n s dH_V/dp_i . (p_i(t) - p_i(t-1))`` (eq. (2); its mean over the agents is the
improvement reward). Any :class:`~coverage_env.rewards.Reward` object may be passed too.
Rewards always use the true partition, whatever the sensing. Failed agents get 0.
For concentrated densities the optimum is closer to 0 (the mass sits in less than area(Q)).
Team reward after 200 steps of Lloyd's rule (seed 0, scenario defaults): ``uniform`` -0.166,
``paper-fig1`` -0.085, ``paper-fig2`` -0.021, ``paper-fig3`` -0.044, ``line`` -0.029,
``moving-target`` about -0.073 (it keeps moving); from the start -0.28, -6.5, -0.093,
-0.15, -0.085 and -0.23.

Infos
-----
``infos[agent]`` (``info_level="full"``, the default; every agent's info has the same keys
and shapes, so that tensor MARL libraries can stack them): ``mass`` M_i, ``centroid`` C_i
(2,), ``cost_i`` H_i, ``neighbors`` (``max_neighbors``,) int64 indices into
``possible_agents``, nearest first, padded with -1, ``neighbors_mask`` (``max_neighbors``,)
bool, ``num_neighbors`` (the full count, which may exceed ``max_neighbors``), the global
``cost`` (raw H_V), ``cost_lower_bound`` (H_V,1), ``covering_radius``, and ``failed``. An
agent removed in this step gets the same keys with zeros (``neighbors`` all -1) and
``failed`` True. Under partial knowledge, ``exploration_ratio`` and ``normalized_cost`` too.

``info_level="ragged"``: as before this option existed, ``neighbors`` is the full
variable-length array and a failed agent's info is ``{"failed": True}``.
``info_level="minimal"`` keeps ``cost_i``, the three global values and ``failed`` per agent
and drops the others: a learner that does not read those saves building the per-agent
arrays each step (the partition still holds them: ``env.partition``). Infos never share
memory with the env's state.

Starting State
--------------
``initial_positions="uniform"`` (uniform in Q), ``"clustered"`` (all agents in a small
region near a vertex of Q, as in the paper's Figure 1), an (n, 2) array, or any
:class:`~coverage_env.envs.core.Start` object (a user's own distribution);
``reset(options={"initial_positions": array})`` overrides for one episode. Velocities start
at zero, unicycle headings uniform in [-pi, pi). All randomness comes from
``self.np_random``, seeded by ``reset(seed=...)``.

Episode End
-----------
Truncation after ``max_cycles`` steps (every agent at once). No termination by default; with
``terminate_on_convergence=tol`` all agents terminate once every agent is within
``tol * D`` of its centroid. Agent failures (``failure_schedule={k: [agents]}`` removes those
agents in the k-th step, k >= 1; ``failure_prob`` removes each live agent with that
probability per step) terminate the failed agents, which leave ``env.agents``; the survivors'
cells grow to cover Q. Agent arrivals (``arrival_schedule={k: {agent: position}}``, k >= 1)
are the converse: the scheduled agents are absent from ``env.agents`` until the k-th step,
in which they enter it (``env.agents`` stays in index order) at the given position (None:
uniform in Q from ``self.np_random``; never within ``min_separation`` of another agent: a
drawn position is drawn again, a given one is moved to the nearest clear point at 2, 4, 8,
... ``min_separation`` from the agent it would land on), at rest (a unicycle with a uniform heading), with an
empty knowledge map; their cells are carved out of their neighbours' and the step's
observations, rewards and infos include them. ``possible_agents`` never changes; with
arrivals, ``initial_positions`` lists the agents present at reset only (in index order).
An episode whose team has all failed ends, whatever arrivals are still to come.

Arguments
---------
All keyword-only, validated on construction (``ValueError`` quoting the bad value).
``None`` means "the scenario's value" (see :mod:`coverage_env.scenarios`).

============================= =================== =============================================
argument                      default             meaning
============================= =================== =============================================
``scenario``                  ``"paper-fig1"``    one of ``paper-fig1``, ``paper-fig2``,
                                                  ``paper-fig3``, ``line``, ``moving-target``,
                                                  ``uniform``, ``lpac``, ``lpac-large``,
                                                  ``lpac-small``, ``lpac-peaks``,
                                                  ``lpac-peaks-large``, ``lpac-peaks-small``
``n_agents``                  None (16 for fig1)  team size
``domain``                    None                a ConvexPolygon or its (k, 2) vertices
``density``                   None                a Density or a vectorised callable phi(q)
                                                  (read when the env is built: a static density
                                                  edited in place later is not seen), or a
                                                  ``scenarios.DensityDraw`` (a new density from
                                                  the env's generator per reset)
``max_cycles``                None (200)          truncation step
``dt``                        None (0.1)          step length
``max_speed``                 None (1.0)          v_max
``dynamics``                  single_integrator   or ``double_integrator``, ``unicycle``
``max_accel``                 None (2 v_max)      double integrator's a_max
``max_turn_rate``             None (pi)           unicycle's omega_max
``initial_positions``         None                ``"uniform"``, ``"clustered"``, an (n, 2)
                                                  array or a ``Start``
``cluster_corner``            None                vertex index for ``"clustered"``, or
                                                  ``"random"`` (scenario default, else random)
``sensing_radius``            None                None (exact cell), R > 0, or ``"adaptive"``
``observation``               ``"flat"``          or ``"dict"``; under ``sensed`` also
                                                  ``"maps"`` / ``"maps_flat"`` (egocentric
                                                  maps)
``max_vertices``              12                  cell vertices observed
``max_neighbors``             8                   neighbours observed
``patch_size``                None (5)            k of the k x k density patch (0: none)
``patch_extent``              None (0.15)         patch half-width / D
``include_mass_centroid``     False               add M_i / M_total and (C_i - p_i) / D
``observation_scale``         ``"diameter"``      lengths in units of D, or ``"local"``: of
                                                  ``3 sqrt(area(Q) / n)`` (v1's default)
``reward``                    ``"team"``          or ``"local"``, ``"improvement"``,
                                                  ``"difference"`` or a ``Reward`` object
``terminate_on_convergence``  None                tolerance (fraction of D) or None
``failure_schedule``          None                ``{k: [agent names or indices]}``, k >= 1
``failure_prob``              0.0                 per-agent, per-step failure probability
``arrival_schedule``          None                ``{k: {agent: (x, y) or None}}`` or
                                                  ``{k: [agents]}``: agents joining in step k
``weights``                   None                (n,) power-partition weights (see below)
``subdivisions``              None                quadrature subdivision (density's own choice;
                                                  4 for ``line``)
``integration_tol``           None (1e-6)         relative tolerance of the density integrals
``performance``               ``"d2"``            f(d) of eq. (1), or ``("power", alpha)``,
                                                  alpha >= 1: cost, rewards and infos follow
``geometry_method``           ``"fast"``          or ``"reference"`` (shapely oracle, slow)
``info_level``                ``"full"``          or ``"minimal"``, ``"ragged"`` (see Infos)
``knowledge``                 None (``"full"``)   ``"full"`` or ``"sensed"`` (see Partial
                                                  knowledge)
``sensor_size``               None (0.2 D)        side of the square sensed around an agent
``sensor_shape``              ``"square"``        or ``"disk"`` (diameter ``sensor_size``)
``communication_range``       None                agents within it are neighbours; under
                                                  ``sensed`` the observed cell is W(p_i, R)
``share_maps``                False               merge neighbours' maps every step
``map_resolution``            None (128)          pixels of the knowledge maps (longer side)
``map_size``                  None (32)           K of the K x K egocentric maps
``map_window``                None (2 R)          side of their window (world units; 2 R, or 4
                                                  ``sensor_size`` without a range R)
``render_mode``               None                ``"human"`` or ``"rgb_array"``
``render_size``               512                 frame width and height in pixels
``trail_length``              30                  steps of trajectory drawn
============================= =================== =============================================

Public attributes besides the PettingZoo API: ``config`` (the
:class:`~coverage_env.envs.core.CoverageConfig`), ``partition`` (the true partition after the
last step), ``positions``, ``time``, ``agent_views()``.

Power partitions
----------------
``weights=w`` ((n,) finite numbers, one per possible agent) replaces the Voronoi cells by
power cells {q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j}: a larger weight claims more of
Q (heterogeneous sensors). Cells stay convex, may be empty, and an agent may lie outside its
own cell; H_V, H_i, the rewards and the infos use the power distance
sum_i int_{W_i} (||q - p_i||^2 - w_i) phi (which may be negative), whose gradient is still
2 M_i (p_i - C_i), so ``power_lloyd`` (Lloyd on these cells) descends it. Needs the exact
cells (``sensing_radius=None``) and f = d^2; details in :mod:`coverage_env.geometry.power`.

Partial knowledge
-----------------
``knowledge="sensed"`` (the ``lpac`` scenarios): the agents do not know phi. Each senses it in
its footprint (a square of side ``sensor_size``, or a disk) every step and keeps a knowledge
map (:mod:`coverage_env.knowledge`; a raster of ``map_resolution`` pixels); with
``communication_range`` R the agents within R are neighbours and an agent's observed cell is
W(p_i, R) of eq. (5) built from them; ``share_maps`` merges the neighbours' maps every step.
The density patch then shows only what the agent has sensed (0 elsewhere) and a
``density_known`` block (k x k, 1 where sensed) follows it; ``include_mass_centroid`` gives
the mass share and centroid of the density the agent's own map holds (phi where sensed, 0
elsewhere), and so do the views of ``agent_views()`` (rates 0): nothing an agent observes or
a view-reading controller (``lloyd``, ``decentralized_cvt``, ...) reads carries what the
agent has not sensed. What does carry the true density is labelled so: the rewards (the true
team cost), the infos (``cost``, ``mass``, ...), ``partition`` (the true partition, which the
``clairvoyant`` oracle reads), ``knowledge().phi`` (to be read only where a map says True;
``centralized_cvt`` reads the team's union map). Infos add ``exploration_ratio`` (share of the mass the team
has sensed) and ``normalized_cost`` (H_V(t) / H_V(0)). ``knowledge()`` gives controllers the
maps (read-only); ``exploration_ratio`` the current share.
``observation="maps"`` gives each agent ``{"maps": (5, K, K), "vector": (D,)}``: egocentric
maps of its sensed density, where it has sensed, the outside of Q and its neighbours within
R (CoverageControl's LPAC inputs), and the flat vector above; ``"maps_flat"`` the same as
one vector (layout in :mod:`coverage_env.observations`). The density must be static; a
scenario may draw a new one per episode from the env's generator (``lpac``), unless
``density`` is given; ``density=NormalFeatureDraw(n=16)`` (any
:class:`~coverage_env.scenarios.DensityDraw`) draws from another distribution instead.

Version History
---------------
* v1 (:mod:`coverage_env.voronoi_coverage_v1`): observations in units of the local length
  scale ``3 sqrt(area(Q) / n)`` (``observation_scale="local"``), the same scale for any Q
  and n.
* v0: initial release; since then, without changing v0's observations or rewards: fixed-shape
  infos by default (``info_level="ragged"`` for the variable-length neighbour lists), the
  ``difference`` reward, partial knowledge, Start and Reward objects.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from coverage_env.dynamics import AgentState
from coverage_env.envs import core
from coverage_env.envs.args import ARG_NAMES, RENDER_NAMES, check_names, signature
from coverage_env.envs.batch import BatchCore
from coverage_env.envs.infos import agent_infos, failed_infos
from coverage_env.envs.spec import INFO_LEVELS, check_int, check_seed, make_task
from coverage_env.geometry.types import Partition
from coverage_env.observations import (
    agent_observation_space,
    observation_layout,
    split_map_observations,
    split_observations,
)
from coverage_env.rendering import RendererFreeCopies
from coverage_env.views import AgentView, deferred_views

__all__ = ["VoronoiCoverageEnv"]


_F = NDArray[np.float64]
_NAMES = (*ARG_NAMES, *RENDER_NAMES)


class VoronoiCoverageEnv(RendererFreeCopies, ParallelEnv, EzPickle):
    """The coverage env (PettingZoo parallel API); see the module docstring for the spec."""

    metadata: dict[str, Any] = {
        "name": "voronoi_coverage_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, **kwargs: Any) -> None:
        # keywords: those of EnvArgs and RenderArgs (the signature below is theirs)
        EzPickle.__init__(self, **kwargs)
        check_names(kwargs, _NAMES, "VoronoiCoverageEnv()")
        render_mode = kwargs.pop("render_mode", None)
        render_size = kwargs.pop("render_size", 512)
        trail_length = kwargs.pop("trail_length", 30)
        cfg, task = make_task(**kwargs)
        scenario = task.scenario
        self.scenario = scenario
        self.task = task
        self._core = BatchCore(cfg, task, 1)
        self.max_cycles = task.max_cycles
        self.terminate_on_convergence = task.terminate_on_convergence
        self.info_level = task.info_level
        self.observation_mode = task.observation_mode
        self.failure_prob = task.failure_prob
        self.possible_agents = task.possible_agents
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        # {name: False} over possible_agents, copied for the termination/truncation dicts
        self._all_false = dict.fromkeys(self.possible_agents, False)

        modes: list[str] = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.render_size = check_int("render_size", render_size, 64)
        self.trail_length = check_int("trail_length", trail_length, 0)
        self._renderer: Any = None  # a coverage_env.rendering.Renderer, built on first render()

        ocfg = cfg.observation
        self._obs_spaces = {
            a: agent_observation_space(task.observation_mode, ocfg, task.maps)
            for a in self.possible_agents
        }
        self._act_spaces = {
            a: spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) for a in self.possible_agents
        }
        self._layout = observation_layout(ocfg)
        self._nmax = ocfg.max_neighbors
        self.state_space = self._make_state_space()
        self.agents: list[str] = []
        self._views: dict[str, AgentView] | None = None
        # once agent_views() has been used, steps also compute the MEC and rates it needs
        # (cheap next to a second partition)
        self._views_used = False
        self._trails: list[_F] = []

    INFO_LEVELS = INFO_LEVELS

    @property
    def config(self) -> core.CoverageConfig:
        """The constants of the current episode, a
        :class:`~coverage_env.envs.core.CoverageConfig` (its density is the episode's own
        where the scenario draws one)."""
        return self._core.env_configs[0]

    @property
    def knowledge_maps(self) -> NDArray[np.bool_] | None:
        """(m, H, W) bool: where each live agent knows the density (``knowledge="sensed"``;
        None otherwise); a copy. Pixels: :attr:`knowledge_raster`."""
        k = self._core.known
        return None if k is None else k[0].copy()

    def knowledge(self) -> Any:
        """What the team knows of the density, a
        :class:`~coverage_env.knowledge.KnowledgeView` of read-only arrays (no copies), or None
        with full knowledge."""
        from coverage_env.knowledge import KnowledgeView

        c = self._core
        if c.known is None or c.raster is None:
            return None

        def ro(a: Any) -> Any:
            v = a.view()
            v.flags.writeable = False
            return v

        return KnowledgeView(c.raster, ro(c.known[0]), ro(c.team_known[0]), ro(c.phi_px[0]))

    @property
    def exploration_ratio(self) -> float:
        """Share of the total mass the team has sensed (1.0 with full knowledge)."""
        return float(self._core.exploration_ratio()[0])

    @property
    def knowledge_raster(self) -> Any:
        """The :class:`~coverage_env.knowledge.Raster` of the knowledge maps (or None)."""
        return self._core.raster

    @property
    def density_pixels(self) -> NDArray[np.float64] | None:
        """(H, W) the episode's phi at the raster's pixel centres (0 outside Q), or None:
        what an agent reads where its map says it has sensed."""
        return None if self._core.known is None else self._core.phi_px[0].copy()

    # ------------------------------------------------------------------ core state (env 0)
    @property
    def _state(self) -> AgentState | None:
        c = self._core
        if not c.ready:
            return None
        s = c.state
        return AgentState(s.positions[0], s.velocities[0], s.headings[0])

    @property
    def _part(self) -> Partition | None:
        return self._core.env_partition(0) if self._core.ready else None

    @property
    def _alive(self) -> NDArray[np.int64]:
        return self._core.live[0] if self._core.ready else np.zeros(0, dtype=np.int64)

    @property
    def _obs(self) -> NDArray[np.float32]:
        return self._core.obs[0]

    @property
    def _steps(self) -> int:
        return int(self._core.steps[0])

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (every random draw of the env comes from it)."""
        rng = self._core.rngs[0]
        if rng is None:
            self._core.seed([None])
            rng = self._core.rngs[0]
        assert rng is not None
        return rng

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._core.rngs[0] = value

    @property
    def _np_random_seed(self) -> int | None:
        return self._core.seeds[0]

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        try:
            return self._obs_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}") from None

    def action_space(self, agent: str) -> spaces.Space:
        """The action space of ``agent``: Box(-1, 1, (2,), float32) (same object every call)."""
        try:
            return self._act_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}") from None

    def _make_state_space(self) -> spaces.Box:
        n = len(self.possible_agents)
        motion = self.config.dynamics.motion_dims()
        per = 6 + motion
        low = -np.ones(n * per + 1, dtype=np.float32)
        mass0 = n * (4 + motion)
        low[mass0 : mass0 + 2 * n] = 0.0  # mass fractions and alive flags
        low[-1] = 0.0
        return spaces.Box(low, np.ones_like(low), dtype=np.float32)

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    # ------------------------------------------------------------------ read-only views
    @property
    def partition(self) -> Partition | None:
        """The true Voronoi partition of the live agents after the last reset/step."""
        return self._part

    @property
    def positions(self) -> _F:
        """Positions (m, 2) of the live agents (a copy), in ``self.agents`` order."""
        return np.zeros((0, 2)) if self._state is None else self._state.positions.copy()

    @property
    def velocities(self) -> _F:
        """Velocities (m, 2) of the live agents (a copy): the double integrator's state, else
        the velocity realised over the last step (zero after reset)."""
        return np.zeros((0, 2)) if self._state is None else self._state.velocities.copy()

    @property
    def headings(self) -> _F:
        """Headings (m,) in radians of the live agents (a copy); zeros unless unicycle."""
        return np.zeros(0) if self._state is None else self._state.headings.copy()

    @property
    def time(self) -> float:
        """Simulated time t = steps * dt since the last reset."""
        return self._steps * self.config.dt

    # ------------------------------------------------------------------ API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Start an episode. ``seed``: None or a non-negative integer.
        ``options={"initial_positions": (n, 2) array}`` places the agents for this episode;
        other option keys are ignored."""
        s = check_seed(seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        given = (options or {}).get("initial_positions")
        if given is not None and isinstance(given, str):
            raise ValueError(
                "options['initial_positions'] must be an (n, 2) array; the modes 'uniform' "
                f"and 'clustered' are constructor arguments, got {given!r}"
            )
        c = self._core
        rng_state = None if c.rngs[0] is None else c.rngs[0].bit_generator.state
        c.seed([s])
        self._core.full_partition = self._views_used
        try:
            c.reset(None, None if given is None else [given])
        except Exception:
            if rng_state is not None and s is None:
                c.rngs[0].bit_generator.state = rng_state  # type: ignore[union-attr]
            raise
        self._views = None
        self.agents = self._live_names()
        if self.render_mode is not None:
            self._trails = [self.positions]
        infos = self._infos(self.agents, self._alive, self._part)  # type: ignore[arg-type]
        if self.render_mode == "human":
            self.render()
        return self._obs_dict(self.agents, self._obs), infos

    def _obs_dict(self, names: list[str], obs: NDArray[np.float32]) -> dict[str, Any]:
        mode = self.observation_mode
        if mode == "flat" or mode == "maps_flat":
            return dict(zip(names, obs))
        if mode == "maps":
            assert self.task.maps is not None
            blocks = split_map_observations(obs, self.config.observation, self.task.maps)
        else:
            blocks = split_observations(obs, self.config.observation)
        return {a: {k: v[i] for k, v in blocks.items()} for i, a in enumerate(names)}

    def _infos(self, names: list[str], alive: NDArray[np.int64], part: Partition) -> dict:
        """Per-agent infos (see the module docstring; :func:`coverage_env.envs.infos.
        agent_infos`) with, under partial knowledge, ``exploration_ratio`` and
        ``normalized_cost``."""
        c = self._core
        extra = None
        if c.known is not None:
            extra = {
                "exploration_ratio": float(c.exploration_ratio()[0]),
                "normalized_cost": float(part.cost / c.cost0[0]) if c.cost0[0] > 0 else 0.0,
            }
        return agent_infos(self.info_level, names, alive, part, self._nmax, extra)

    def _failed_infos(self, dead: list[str]) -> dict[str, dict[str, Any]]:
        """Infos of the agents that failed in this step (the keys of the info level, zeros,
        ``failed`` True)."""
        return failed_infos(self.info_level, dead, self._nmax, self._core.known is not None)

    def _actions_to_array(self, actions: dict[str, Any]) -> _F:
        """The actions of ``self.agents`` stacked (m, 2) float64, shape and keys checked
        (finiteness is checked by the core in the same pass as the move)."""
        if not isinstance(actions, dict):
            raise ValueError(
                f"actions must be a dict agent -> action, got {type(actions).__name__}"
            )
        agents = self.agents
        try:
            rows = list(map(actions.__getitem__, agents))
        except KeyError:
            rows = None
        if rows is None or len(actions) != len(agents):
            for a in actions:
                if a not in self.agent_name_mapping:
                    raise ValueError(f"action given for unknown agent {a!r}")
                if a not in agents:
                    raise ValueError(f"action given for agent {a!r}, which is not alive")
            missing = [a for a in agents if a not in actions]
            raise ValueError(f"missing action for live agent {missing[0]!r}")
        arr = None
        try:
            arr = np.array(rows)
        except (ValueError, TypeError):
            arr = None
        if arr is not None and arr.dtype.kind in "biuf" and arr.shape == (len(agents), 2):
            return arr.astype(np.float64, copy=False)
        for a in agents:
            x = np.asarray(actions[a])
            if x.dtype.kind not in "biuf":
                raise ValueError(f"action of {a!r} is not a real numeric array: {actions[a]!r}")
            if x.shape != (2,):
                raise ValueError(f"action of {a!r} must have shape (2,), got {x.shape}")
        raise ValueError("actions could not be stacked")  # pragma: no cover

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Advance all live agents one step (see the module docstring)."""
        c = self._core
        if not c.ready:
            raise ValueError("step() called before reset()")
        names = self.agents
        if not names:
            raise ValueError("step() called with no live agents; call reset()")
        arr = self._actions_to_array(actions)
        c.full_partition = self._views_used
        if c.one_fixed:  # one env, a fixed team, full knowledge: no batch arrays
            return self._step_fixed(c, names, arr)
        res = c.step(arr[None], names)  # raises before any state changes
        self._views = None
        truncated = bool(res.truncated[0])
        terminated = bool(res.terminated[0])
        if res.prev_live is not None:
            return self._step_with_team_change(names, res, terminated, truncated)
        part = c.single
        assert part is not None
        rew = res.rewards[0]
        if len(names) == len(self._all_false) and not (terminated or truncated):
            term = self._all_false.copy()  # names are all agents, in order
            trunc = self._all_false.copy()
        else:
            term = dict.fromkeys(names, terminated)
            trunc = dict.fromkeys(names, truncated)
        out = (
            self._obs_dict(names, c.obs[0]),
            dict.fromkeys(names, float(rew)) if rew.ndim == 0 else dict(zip(names, rew.tolist())),
            term,
            trunc,
            self._infos(names, c.live[0], part),
        )
        if truncated or terminated:
            self.agents = []
        if self.render_mode is not None:
            self._record_trail()
            if self.render_mode == "human":
                self.render()
        return out

    def _step_fixed(
        self, c: BatchCore, names: list[str], arr: _F
    ) -> tuple[dict, dict, dict, dict, dict]:
        """:meth:`step` where the team cannot change (:meth:`BatchCore.step_fixed`)."""
        rew, terminated, truncated = c.step_fixed(arr, names)  # raises before any change
        self._views = None
        part = c.single
        assert part is not None
        if terminated or truncated or len(names) != len(self._all_false):
            term = dict.fromkeys(names, terminated)
            trunc = dict.fromkeys(names, truncated)
        else:
            term = self._all_false.copy()  # names are all agents, in order
            trunc = self._all_false.copy()
        if type(rew) is not float:  # an array of per-agent rewards (or a user's scalar)
            r = np.asarray(rew)
            rew_d = dict.fromkeys(names, float(r)) if r.ndim == 0 else dict(zip(names, r.tolist()))
        else:
            rew_d = dict.fromkeys(names, rew)
        out = (
            self._obs_dict(names, c.obs[0]),
            rew_d,
            term,
            trunc,
            self._infos(names, c.team.live[0], part),
        )
        if truncated or terminated:
            self.agents = []
        if self.render_mode is not None:
            self._record_trail()
            if self.render_mode == "human":
                self.render()
        return out

    def _live_names(self) -> list[str]:
        return [self.possible_agents[i] for i in self._alive]

    def _step_with_team_change(
        self, names: list[str], res: Any, terminated: bool, truncated: bool
    ) -> tuple[dict, dict, dict, dict, dict]:
        """A step in which agents failed (they leave with their last observation, reward 0,
        terminated) or arrived (they enter with the survivors, in index order)."""
        c = self._core
        fail = res.failed
        dead = [] if fail is None else [names[i] for i in np.flatnonzero(fail)]
        survivors = self._live_names()
        obs_d: dict[str, Any] = {}
        rew_d: dict[str, float] = {}
        infos: dict[str, dict[str, Any]] = {}
        if survivors:
            part = c.single
            assert part is not None
            obs_d = self._obs_dict(survivors, c.obs[0])
            rew_d = dict(zip(survivors, res.rewards[0].tolist()))
            infos = self._infos(survivors, c.live[0], part)
        if dead:
            obs_d.update(self._obs_dict(dead, res.failed_obs))
            rew_d.update(dict.fromkeys(dead, 0.0))
            infos.update(self._failed_infos(dead))
        term = dict.fromkeys(survivors, terminated)
        term.update(dict.fromkeys(dead, True))
        trunc = dict.fromkeys(survivors, truncated)
        trunc.update(dict.fromkeys(dead, False))
        self.agents = [] if (truncated or terminated) else survivors
        self._record_trail()
        if self.render_mode == "human":
            self.render()
        return obs_d, rew_d, term, trunc, infos

    # ------------------------------------------------------------------ state and views
    def state(self) -> NDArray[np.float32]:
        """Global state for centralized critics (layout in the module docstring)."""
        n = len(self.possible_agents)
        cfg = self.config
        has_v = cfg.observation.has_velocity
        out = np.zeros(self.state_space.shape, dtype=np.float32)
        if self._state is None:
            return out
        inv_d = 1.0 / cfg.domain.diameter
        a = self._alive
        s = self._state
        pos = out[: 2 * n].reshape(n, 2)
        pos[a] = (s.positions - cfg.domain.centroid) * inv_d
        o = 2 * n
        if has_v:
            vel = out[o : o + 2 * n].reshape(n, 2)
            vel[a] = cfg.dynamics.motion(s.velocities, s.headings)
            o += 2 * n
        part = self._part
        if part is not None and a.size and part.n == a.size:
            cen = out[o : o + 2 * n].reshape(n, 2)
            cen[a] = (part.centroid - s.positions) * inv_d
            tm = float(part.mass.sum())
            out[o + 2 * n + a] = part.mass / tm if tm > 0 else 0.0
        o += 3 * n
        out[o + a] = 1.0
        out[-1] = min(1.0, self._steps / self.max_cycles)
        np.clip(out, self.state_space.low, self.state_space.high, out=out)
        return out

    def agent_views(self) -> dict[str, AgentView]:
        """The local view of every live agent (for scripted controllers).

        Cells, masses, centroids, rates and minimum enclosing circles are those of the
        *sensed* cell: the exact Voronoi cell, or W(p_i, R_i) under limited sensing.
        Under partial knowledge (``knowledge="sensed"``) the mass and centroid are those of
        the density the agent has sensed (its own knowledge map: phi where sensed, 0
        elsewhere, on the raster), the rates 0: a view never carries what the agent has not
        sensed. Computed on demand and cached until the next step.
        """
        self._views_used = True
        if self._views is not None:
            return self._views
        if self._state is None:
            raise ValueError("agent_views() called before reset()")

        cfg = self.config
        s = self._state
        t = self.time
        m = s.positions.shape[0]
        if m == 0:
            self._views = {}
            return self._views
        rates = not cfg.density.is_static
        if cfg.sensing_radius is None:
            if self._core.single_full and self._part is not None and self._part.n == m:
                part = self._part
            else:
                part = core.evaluate(
                    cfg, s.positions, t, compute_mec=True, compute_rates=rates, agents=self._alive
                )
            verts, offs = part.vertices, part.offsets
            nbi, nbo = part.neighbor_index, part.neighbor_offsets
            mass, cen, mr, cr = part.mass, part.centroid, part.mass_rate, part.centroid_rate
            mec_c, mec_r = part.mec_center, part.mec_radius
            if self._core.known is not None:  # what each agent has sensed, no more
                mass, cen, _ = self._core.believed_integrals(0, s.positions, verts, offs)
                mr, cr = np.zeros(m), np.zeros((m, 2))
            radii = np.full(m, np.inf)
        else:
            last = self._core.last_sensed  # the step's own sensed cells, if of this state
            if last is not None and last[0] is self._core.state.positions and last[1] == t:
                sensed = last[2]
            else:  # pragma: no cover - every committed state was evaluated
                sensed = core.sense(cfg, s.positions, t)
            assert sensed is not None  # limited sensing always senses
            self._views = self._deferred_views(sensed, s, t, rates)
            return self._views
        rows = self._view_rows(s, verts, offs, nbi, nbo, radii, t)
        views = {
            row["agent"]: AgentView(
                **row,
                mass=float(mass[i]),
                centroid=np.array(cen[i]),
                mass_rate=float(mr[i]),
                centroid_rate=np.array(cr[i]),
                mec_center=np.array(mec_c[i]),
                mec_radius=float(mec_r[i]),
            )
            for i, row in enumerate(rows)
        }
        self._views = views
        return views

    def _view_rows(
        self,
        s: AgentState,
        verts: Any,
        offs: Any,
        nbi: Any,
        nbo: Any,
        radii: Any,
        t: float,
    ) -> list[dict[str, Any]]:
        """The fields of every live agent's view except its integrals and enclosing circle:
        slices of private copies (never the env's state, nor what deferred integrals read),
        every agent's neighbours relative to it computed in one pass."""
        cfg = self.config
        pos = s.positions
        own_p, own_v, own_c = pos.copy(), s.velocities.copy(), np.array(verts)
        rel = pos[nbi] - np.repeat(pos, np.diff(nbo), axis=0)
        heads, rad = s.headings.tolist(), np.asarray(radii, dtype=np.float64).tolist()
        co, no = np.asarray(offs).tolist(), np.asarray(nbo).tolist()
        scale = cfg.dynamics.action_scale
        return [
            dict(
                agent=a,
                position=own_p[i],
                velocity=own_v[i],
                heading=heads[i],
                cell=own_c[co[i] : co[i + 1]],
                sensing_radius=rad[i],
                neighbors=rel[no[i] : no[i + 1]],
                t=t,
                dt=cfg.dt,
                dynamics=cfg.dynamics.name,
                action_scale=scale.copy(),
            )
            for i, a in enumerate(self.agents)
        ]

    def _deferred_views(
        self, sensed: Any, s: AgentState, t: float, rates: bool
    ) -> dict[str, AgentView]:
        """Views of the sensed cells W(p_i, R_i) whose integrals and enclosing circles are
        computed on first use (:func:`coverage_env.views.deferred_views`)."""
        from coverage_env import geometry
        from coverage_env.geometry import _kernels as gk

        cfg = self.config
        m = s.positions.shape[0]
        verts, offs, radii = sensed.vertices, sensed.offsets, sensed.radii
        nbi, nbo = sensed.neighbor_index, sensed.neighbor_offsets
        pos = s.positions.copy()

        def integrals() -> tuple:
            if self._core.known is not None:  # what each agent has sensed, no more
                mass, cen, _ = self._core.believed_integrals(0, pos, verts, offs)
                return mass, cen, np.zeros(m), np.zeros((m, 2))
            mass, cen, _, mr, cr = geometry.cell_integrals(
                verts, offs, pos, cfg.density, t, cfg.subdivisions, **cfg.tol_kwargs
            )
            if not rates:
                mr, cr = np.zeros(m), np.zeros((m, 2))
            return mass, cen, mr, cr

        def mec() -> tuple:
            mec_c, mec_r = np.empty((m, 2)), np.empty(m)
            gk.mec_cells(
                np.ascontiguousarray(verts, dtype=np.float64),
                np.asarray(offs, dtype=np.int64),
                pos,
                mec_c,
                mec_r,
            )
            return mec_c, mec_r

        rows = self._view_rows(s, verts, offs, nbi, nbo, radii, t)
        return dict(zip(self.agents, deferred_views(rows, integrals, mec)))

    # ------------------------------------------------------------------ rendering
    def _record_trail(self) -> None:
        if self.render_mode is None or self.trail_length == 0 or self._state is None:
            return
        full = np.full((len(self.possible_agents), 2), np.nan)
        full[self._alive] = self._state.positions
        self._trails.append(full)
        if len(self._trails) > self.trail_length:
            del self._trails[0]

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the current frame (``rgb_array``: (H, W, 3) uint8; ``human``: a window)."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; returning None")
            return None
        if self._renderer is None:
            from coverage_env.rendering import Renderer

            self._renderer = Renderer(
                self.config.domain,
                self.config.density,
                size=self.render_size,
                mode=self.render_mode,
                fps=int(self.metadata["render_fps"]),
            )
        if self._state is None:
            raise ValueError("render() called before reset()")
        trails = None
        if self._trails:
            full = np.stack(self._trails)  # (T, n, 2) with NaN for absent agents
            trails = full[:, self._alive, :] if self._alive.size else None
        return self._renderer.draw(
            positions=self._state.positions,
            partition=self._part if self._alive.size else None,
            t=self.time,
            trails=trails,
            headings=self._state.headings if self.config.dynamics.heading else None,
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        return str(self.metadata["name"])

    def __str__(self) -> str:
        return str(self.metadata["name"])


VoronoiCoverageEnv.__init__.__signature__ = signature(self=True)  # type: ignore[attr-defined]
