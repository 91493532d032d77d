"""One validation of the env's keyword arguments, shared by every front-end.

:func:`make_task` turns the keyword arguments of ``voronoi_coverage_v0.parallel_env`` (a
scenario name and explicit overrides) into the two constant objects the simulation core
needs: the :class:`~coverage_env.envs.core.CoverageConfig` (what one step computes) and a
:class:`TaskSpec` (the episode rules: team size, length, start, termination, failures,
infos). The parallel env, the vector env and the centralized twin all call it, so an
argument means the same thing and fails with the same message everywhere.

The small ``check_*`` helpers are the one rule for numbers, seeds and agents: Python and
numpy scalars are accepted alike, booleans never count as numbers, and every rejection is a
``ValueError`` that quotes the bad value.
"""

from __future__ import annotations

import inspect
import numbers
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.dynamics import dynamics_class, make_dynamics
from coverage_env.envs import core
from coverage_env.envs.args import ARG_NAMES, EnvArgs, check_names, resolve, signature
from coverage_env.knowledge import KNOWLEDGE_MODES, MAX_MAP_BYTES, KnowledgeConfig, Raster
from coverage_env.observations import MapConfig, ObservationConfig
from coverage_env.scenarios import DensityDraw, get_scenario

__all__ = [
    "TaskSpec",
    "make_task",
    "check_int",
    "check_positive",
    "check_probability",
    "check_seed",
    "check_positions",
    "INFO_LEVELS",
    "INITIAL_MODES",
    "OBSERVATION_SCALES",
    "OBSERVATION_MODES",
    "local_length_scale",
]

_F = NDArray[np.float64]

INFO_LEVELS = ("full", "minimal", "ragged")
OBSERVATION_SCALES = ("diameter", "local")
OBSERVATION_MODES = ("flat", "dict", "maps", "maps_flat")
MAP_MODES = ("maps", "maps_flat")
MAX_MAP_POINTS = 2**40
"""Most sample points along a side of an egocentric map window (map_size x subsamples)."""


def local_length_scale(domain: ConvexPolygon, n: int) -> float:
    """The length observations are measured in with ``observation_scale="local"``:
    ``3 sqrt(area(Q) / n)``, about three cell widths of a centroidal configuration, so that
    neighbours and cell vertices of a good configuration fill [-1, 1] whatever Q and n."""
    return 3.0 * float(np.sqrt(domain.area / n))


INITIAL_MODES = ("uniform", "clustered")


def _is_real(value: object) -> bool:
    """A real number that is not a bool (Python or numpy scalar)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_int(name: str, value: object, lo: int) -> int:
    """An integer >= ``lo`` (Python or numpy integer, not a bool)."""
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or value < lo
    ):
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def check_positive(name: str, value: object) -> float:
    """A finite number > 0 (Python or numpy scalar, not a bool)."""
    if not _is_real(value):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    v = float(value)  # type: ignore[arg-type]
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and positive, got {value!r}")
    return v


def check_probability(name: str, value: object) -> float:
    """A number in [0, 1] (Python or numpy scalar, not a bool)."""
    if not _is_real(value):
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    v = float(value)  # type: ignore[arg-type]
    if not (0.0 <= v <= 1.0):
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return v


def check_seed(value: object, name: str = "seed") -> int | None:
    """None, or a non-negative integer (Python or numpy; bools, floats and strings are
    rejected): the one seed rule of every env."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be a non-negative integer or None, got {value!r}")
    if value < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return int(value)


def check_positions(domain: ConvexPolygon, positions: ArrayLike, n: int, min_sep: float) -> _F:
    """Starting positions (n, 2) inside Q, no two within ``min_sep`` (a copy)."""
    p = domain.validate_points(positions, "initial_positions")
    if p.shape != (n, 2):
        raise ValueError(f"initial_positions must have shape ({n}, 2), got {p.shape}")
    pair = core.closest_pair(p)
    if pair is not None and pair[2] <= min_sep**2:
        i, j = pair[0], pair[1]
        raise ValueError(f"initial_positions[{i}] and [{j}] coincide: {p[i].tolist()}")
    return p.copy()


@dataclass(frozen=True, eq=False)
class TaskSpec:
    """The episode rules of a coverage task (constant over episodes).

    Attributes
    ----------
    scenario : its name. n_agents : n. max_cycles : truncation step.
    start : how episodes start (a :class:`~coverage_env.envs.core.Start`: uniform,
        clustered near ``cluster_corner``, fixed positions, or a user's own).
    initial_positions : the mode name (``"uniform"``, ``"clustered"``, ``"fixed"`` or
        ``"custom"``) or, for fixed positions, the (n, 2) array.
    cluster_corner : vertex index for ``"clustered"`` (None: drawn per episode).
    terminate_on_convergence : tolerance as a fraction of D, or None.
    failure_schedule : ``{step k >= 1: [agent indices]}``. failure_prob : per agent and step.
    arrival_schedule : ``{step k >= 1: {agent index: position (2,) or None}}``: the agents
        that join in the k-th step (absent until then; None: a uniform draw in Q from the
        env's generator). ``initial_agents``: the indices present at reset, ascending.
    info_level : ``"full"`` (fixed shapes), ``"minimal"`` or ``"ragged"``.
    observation_mode : ``"flat"``, ``"dict"``, ``"maps"`` or ``"maps_flat"``.
    maps : the egocentric maps of ``"maps"`` / ``"maps_flat"``, a
        :class:`~coverage_env.observations.MapConfig` (None otherwise).
    knowledge : what the agents know of the density, a
        :class:`~coverage_env.knowledge.KnowledgeConfig`.
    density_sampler : None, or ``rng -> Density``: a new density every episode.
    args : the :class:`~coverage_env.envs.args.EnvArgs` it was made from (the scenario's
        defaults merged in).
    """

    scenario: str
    n_agents: int
    max_cycles: int
    start: core.Start
    initial_positions: str | _F
    cluster_corner: int | None
    terminate_on_convergence: float | None
    failure_schedule: dict[int, list[int]] = field(default_factory=dict)
    failure_prob: float = 0.0
    info_level: str = "full"
    observation_mode: str = "flat"
    knowledge: KnowledgeConfig = field(default_factory=KnowledgeConfig)
    density_sampler: Any = None
    maps: MapConfig | None = None
    arrival_schedule: dict[int, dict[int, _F | None]] = field(default_factory=dict)
    args: EnvArgs | None = None

    @property
    def possible_agents(self) -> list[str]:
        return [f"agent_{i}" for i in range(self.n_agents)]

    @property
    def has_failures(self) -> bool:
        return bool(self.failure_schedule) or self.failure_prob > 0

    @property
    def has_arrivals(self) -> bool:
        return bool(self.arrival_schedule)

    @property
    def initial_agents(self) -> NDArray[np.int64]:
        """Indices of the agents present at reset (all but the scheduled arrivals)."""
        late = {i for group in self.arrival_schedule.values() for i in group}
        return np.array([i for i in range(self.n_agents) if i not in late], dtype=np.int64)


def _agent_index(who: object, n: int, where: str = "failure_schedule") -> int:
    if isinstance(who, str) and who.isdecimal():  # an index as a JSON object key
        who = int(who)
    if isinstance(who, str):
        if not who.startswith("agent_") or not who[6:].isdigit() or int(who[6:]) >= n:
            raise ValueError(f"unknown agent {who!r} in {where}")
        if who != f"agent_{int(who[6:])}":
            raise ValueError(f"unknown agent {who!r} in {where}")
        return int(who[6:])
    if isinstance(who, (int, np.integer)) and not isinstance(who, (bool, np.bool_)):
        if not 0 <= int(who) < n:
            raise ValueError(f"agent index {who!r} in {where} is out of range [0, {n})")
        return int(who)
    raise ValueError(f"{where} entries must be agent names or integer indices, got {who!r}")


def _json_key(k: object) -> object:
    """A schedule's step key: a decimal string (JSON objects have string keys, as from
    ``--env-kwargs``) as the int it spells, anything else as it is."""
    if isinstance(k, str) and k.strip().isdecimal():
        return int(k)
    return k


def _check_schedule(schedule: object, n: int) -> dict[int, list[int]]:
    if schedule is None:
        return {}
    if not isinstance(schedule, dict):
        raise ValueError(f"failure_schedule must be a dict {{step: [agents]}}, got {schedule!r}")
    out: dict[int, list[int]] = {}
    for k, who in schedule.items():
        step = check_int(f"failure_schedule key {k!r}", _json_key(k), 1)
        if isinstance(who, (str, int, np.integer)) and not isinstance(who, (bool, np.bool_)):
            items: list[Any] = [who]
        elif isinstance(who, (list, tuple, np.ndarray)):
            items = list(who)
        else:
            raise ValueError(
                f"failure_schedule[{k!r}] must be an agent, or a list of agent names or "
                f"indices, got {who!r}"
            )
        out[step] = [_agent_index(w, n) for w in items]
    return out


def _map_config(
    observation: object,
    kcfg: KnowledgeConfig,
    dynamics: str,
    map_size: int | None,
    map_window: float | None,
    pixel: float,
) -> MapConfig | None:
    """The egocentric maps of ``observation="maps"`` / ``"maps_flat"`` (None for the other
    modes). Window side: ``map_window``, else twice the communication range (the LPAC
    setting: 256 for R = 128), else four sensor sides. ``pixel``: the side of a knowledge
    pixel; a window more than ``MAX_MAP_POINTS`` pixels wide is refused."""
    if not isinstance(observation, str) or observation not in OBSERVATION_MODES:
        raise ValueError(f"observation must be one of {OBSERVATION_MODES}, got {observation!r}")
    if observation not in MAP_MODES:
        for name, v in (("map_size", map_size), ("map_window", map_window)):
            if v is not None:
                raise ValueError(
                    f"{name}={v!r} applies only to observation='maps' or 'maps_flat', got "
                    f"observation={observation!r}"
                )
        return None
    if not kcfg.sensed:
        raise ValueError(
            f"observation={observation!r} (egocentric knowledge maps) needs "
            f"knowledge='sensed', got knowledge={kcfg.mode!r}"
        )
    r = kcfg.communication_range
    if map_window is None:
        window = 2.0 * float(r) if r is not None else 4.0 * float(kcfg.sensor_size)
    else:
        window = check_positive("map_window", map_window)
    maps = MapConfig(
        size=32 if map_size is None else map_size,  # type: ignore[arg-type]
        window=window,
        communication_range=None if r is None else float(r),
        rotates=dynamics_class(dynamics).rotates_frame,
    )
    if maps.size * maps.subsamples(pixel) > MAX_MAP_POINTS:
        name, value = (
            ("map_window", map_window) if map_window is not None else ("communication_range", r)
        )
        raise ValueError(
            f"{name}={value!r} gives a map window of {window:.6g} world units, more than "
            f"{MAX_MAP_POINTS:.3g} raster pixels ({pixel:.6g} each) wide; use a smaller "
            f"{'map_window' if map_window is not None else 'map_window or ' + name}"
        )
    return maps


MAX_WEIGHT = 1e12
"""Largest |w_i| / D^2 the env accepts (a weight D^2 above the others already claims Q)."""


def _check_env_weights(
    weights: object,
    n: int,
    sensing_radius: object,
    performance: Any,
    diameter: float = 1.0,
    radius_from: str = "sensing_radius",
) -> _F | None:
    """The power-partition weights of the n possible agents (None: an ordinary Voronoi
    partition); they need exact cells and f = d^2, and |w_i| <= ``MAX_WEIGHT`` D^2 (so that
    costs and rewards stay finite). ``radius_from``: the argument the sensing radius came
    from (``communication_range`` under sensed knowledge)."""
    if weights is None:
        return None
    from coverage_env.geometry.performance import as_performance
    from coverage_env.geometry.power import check_weights

    if sensing_radius is not None:
        if radius_from == "sensing_radius":
            raise ValueError(
                f"weights need the exact cells (sensing_radius=None), got sensing_radius="
                f"{sensing_radius!r} (limited-range cells are ordinary Voronoi cells)"
            )
        raise ValueError(
            f"weights need the exact cells, but {radius_from}={sensing_radius!r} (under "
            f"knowledge='sensed') gives limited-range cells W(p_i, R), which are ordinary "
            f"Voronoi cells; pass {radius_from}=None or weights=None"
        )
    try:
        alpha = 2.0 if performance == "d2" else as_performance(performance).alpha
    except (ValueError, TypeError) as err:
        raise ValueError(f"performance: {err}") from None
    w = check_weights(weights, n, alpha)
    big = np.flatnonzero(np.abs(w) > MAX_WEIGHT * diameter * diameter)
    if big.size:
        i = int(big[0])
        raise ValueError(
            f"weights[{i}] = {float(w[i])!r} is beyond {MAX_WEIGHT:g} D^2 = "
            f"{MAX_WEIGHT * diameter * diameter:.3g} (D = {diameter:.6g}, the diameter of Q): "
            "costs and rewards would overflow"
        )
    w.flags.writeable = False
    return w


MAX_PERFORMANCE_DECADES = 250.0
"""Largest alpha |log10 D| accepted: d^alpha over Q (diameter D) then stays far from the
float64 range's ends, and so do costs and rewards."""


def _check_performance_range(cfg: core.CoverageConfig, performance: Any) -> None:
    """``ValueError`` when f(d) = d^alpha over distances up to the diameter D of Q spans more
    than ``MAX_PERFORMANCE_DECADES`` decades (D^alpha would overflow or vanish)."""
    alpha = float(cfg.performance.alpha)  # type: ignore[attr-defined]
    D = float(cfg.domain.diameter)
    decades = alpha * abs(np.log10(D))
    if decades > MAX_PERFORMANCE_DECADES:
        raise ValueError(
            f"performance={performance!r}: d^alpha up to the diameter of Q (D = {D:.6g}) "
            f"reaches D^alpha = 10^{alpha * np.log10(D):.4g}, beyond what costs and rewards "
            f"can hold (alpha |log10 D| <= {MAX_PERFORMANCE_DECADES:g}); use a smaller alpha "
            "or rescale Q"
        )


def _check_arrivals(
    schedule: object, n: int, domain: ConvexPolygon, failures: dict[int, list[int]]
) -> dict[int, dict[int, _F | None]]:
    """``{step: {agent index: position or None}}`` from ``{step: {agent: position or None}}``
    or ``{step: [agents]}`` (positions drawn); every agent arrives at most once, at least
    one agent is present at reset, and no agent is scheduled to fail before it arrives."""
    if schedule is None:
        return {}
    if not isinstance(schedule, dict):
        raise ValueError(
            f"arrival_schedule must be a dict {{step: {{agent: position}}}}, got {schedule!r}"
        )
    out: dict[int, dict[int, _F | None]] = {}
    when: dict[int, int] = {}
    for k, group in schedule.items():
        step = check_int(f"arrival_schedule key {k!r}", _json_key(k), 1)
        if isinstance(group, dict):
            items = list(group.items())
        elif isinstance(group, (list, tuple)) or (
            isinstance(group, (str, int, np.integer)) and not isinstance(group, (bool, np.bool_))
        ):
            items = [
                (w, None) for w in ([group] if not isinstance(group, (list, tuple)) else group)
            ]
        else:
            raise ValueError(
                f"arrival_schedule[{k!r}] must be a dict {{agent: position or None}} or a list "
                f"of agents, got {group!r}"
            )
        entry: dict[int, _F | None] = {}
        for who, pos in items:
            i = _agent_index(who, n, "arrival_schedule")
            if i in when:
                raise ValueError(
                    f"agent {who!r} arrives twice in arrival_schedule (steps {when[i]} and {step})"
                )
            when[i] = step
            if pos is not None:
                arr = np.asarray(pos) if isinstance(pos, (list, tuple, np.ndarray)) else None
                if arr is None or arr.shape != (2,) or arr.dtype.kind not in "biuf":
                    raise ValueError(
                        f"arrival_schedule[{k!r}][{who!r}] must be a position (x, y) or None, "
                        f"got {pos!r}"
                    )
                pos = domain.validate_points(arr[None].astype(np.float64), f"agent_{i}'s arrival")
                pos = pos[0]
            entry[i] = pos
        out[step] = {**out.get(step, {}), **entry}
    if len(when) >= n:
        raise ValueError(
            f"arrival_schedule makes all {n} agents arrive later; at least one must start"
        )
    for k, group in failures.items():
        for i in group:
            if i in when and k <= when[i]:
                raise ValueError(
                    f"agent_{i} is scheduled to fail in step {k}, before or when it arrives "
                    f"(step {when[i]})"
                )
    return out


_DEFAULTS = EnvArgs().as_kwargs()


def _check_map_memory(kcfg: KnowledgeConfig, domain: ConvexPolygon, n: int) -> None:
    """Refuse knowledge maps over ``MAX_MAP_BYTES`` before the raster is laid out (laying
    out a fine raster tests every pixel centre against Q): the raster of Q's bounding box
    with ``resolution`` pixels along its longer side is the smallest the layout can give
    (a thin Q only gets finer pixels), so this refusal is certain; the laid-out raster is
    checked by :meth:`~coverage_env.knowledge.KnowledgeConfig.check_memory`."""
    xmin, ymin, xmax, ymax = domain.bounds
    h = max(xmax - xmin, ymax - ymin) / kcfg.resolution
    W = max(1, int(np.ceil((xmax - xmin) / h - 1e-9)))
    H = max(1, int(np.ceil((ymax - ymin) / h - 1e-9)))
    b = (n + 9) * H * W
    if b > MAX_MAP_BYTES:
        raise ValueError(
            f"map_resolution={kcfg.resolution} gives knowledge maps of {b / 2**20:.0f} MiB "
            f"per env for {n} agents (more than {MAX_MAP_BYTES / 2**20:.0f} MiB); use a "
            "lower resolution"
        )
    kcfg.check_memory(domain, n)


def make_task(
    args: EnvArgs | None = None, /, **kwargs: Any
) -> tuple[core.CoverageConfig, TaskSpec]:
    """Validate the env's arguments and build its
    :class:`~coverage_env.envs.core.CoverageConfig` and :class:`TaskSpec`.

    The arguments are the keywords of :class:`~coverage_env.envs.args.EnvArgs` (their
    meaning: the module docstring of :mod:`coverage_env.envs.voronoi_coverage`), given as
    keywords, as an ``EnvArgs`` (its fields that differ from their defaults count as
    given), or both (the keywords win). The scenario's defaults are merged by
    :func:`~coverage_env.envs.args.resolve`; an unknown name is an
    :class:`~coverage_env.envs.args.UnknownArgumentError` (a ``ValueError``)."""
    if args is not None:
        if not isinstance(args, EnvArgs):
            raise ValueError(f"args must be an EnvArgs or None, got {args!r}")
        check_names(kwargs, ARG_NAMES, "make_task()")
        kwargs = {**args.given(), **kwargs}
    a = resolve(kwargs)
    given = {**_DEFAULTS, **kwargs}  # what the call passed, before the scenario's defaults
    scenario = a.scenario
    sc = get_scenario(scenario)
    domain, density, dynamics, observation = a.domain, a.density, a.dynamics, a.observation
    sensing_radius = a.sensing_radius
    # never None once resolved (their fields have fallbacks)
    patch_size, patch_extent = cast(int, a.patch_size), cast(float, a.patch_extent)
    observation_scale, performance, weights = a.observation_scale, a.performance, a.weights
    n = check_int("n_agents", a.n_agents, 1)
    if domain is None:
        dom = sc.make_domain()
    elif isinstance(domain, ConvexPolygon):
        dom = domain
    else:
        dom = ConvexPolygon(domain)
    sampler: Any
    if isinstance(density, DensityDraw):  # a distribution: one density per episode
        sampler, dens = density, density(np.random.default_rng(0))
    else:
        sampler = sc.sample_density if density is None else None
        dens = sc.make_density() if density is None else as_density(density)
    kmode = a.knowledge
    if not isinstance(kmode, str) or kmode not in KNOWLEDGE_MODES:
        raise ValueError(f"knowledge must be one of {KNOWLEDGE_MODES}, got {kmode!r}")
    if kmode == "full":  # the sensed-only arguments have no meaning: refused, not ignored
        communication_range, share_maps = given["communication_range"], given["share_maps"]
        sensor_size, sensor_shape = given["sensor_size"], given["sensor_shape"]
        map_resolution = given["map_resolution"]
        refused = [
            (name, v)
            for name, v, set_ in (
                ("communication_range", communication_range, communication_range is not None),
                ("share_maps", share_maps, not (isinstance(share_maps, (bool, np.bool_))
                                                and not share_maps)),
                ("sensor_size", sensor_size, sensor_size is not None),
                ("sensor_shape", sensor_shape, sensor_shape != "square"),
                ("map_resolution", map_resolution, map_resolution is not None),
            )
            if set_
        ]  # fmt: skip
        if refused:
            name, v = refused[0]
            raise ValueError(
                f"{name}={v!r} applies only to knowledge='sensed' (partial knowledge), got "
                f"knowledge={kmode!r}"
            )
    kcfg = KnowledgeConfig(
        mode=kmode,
        sensor_size=0.2 * dom.diameter if a.sensor_size is None else a.sensor_size,
        sensor_shape=a.sensor_shape,
        communication_range=a.communication_range,
        share_maps=a.share_maps,
        resolution=cast(int, a.map_resolution),
    )
    radius_from = "sensing_radius"
    if kcfg.sensed:
        _check_map_memory(kcfg, dom, n)  # before any raster is laid out
        if not dens.is_static:
            raise ValueError(
                "knowledge='sensed' needs a static density (what an agent sensed stays true); "
                f"got {type(dens).__name__}, which varies in time"
            )
        if sensing_radius is None:
            sensing_radius = kcfg.communication_range
            if sensing_radius is not None:
                radius_from = "communication_range"
    cycles = check_int("max_cycles", a.max_cycles, 1)
    step = check_positive("dt", a.dt)
    vmax = check_positive("max_speed", a.max_speed)
    reach = step * vmax * dynamics_class(dynamics).reach_factor
    if not np.isfinite(reach) or reach > 1e12 * dom.diameter:
        raise ValueError(
            f"dt * max_speed = {step!r} * {vmax!r} is far beyond the size of Q "
            f"(diameter {dom.diameter:.6g}); one step could not be represented"
        )
    dyn = make_dynamics(
        dynamics, max_speed=vmax, max_accel=a.max_accel, max_turn_rate=a.max_turn_rate
    )
    maps = _map_config(
        observation, kcfg, dyn.name, a.map_size, a.map_window,
        Raster.shape_of(dom, kcfg.resolution)[0],
    )  # fmt: skip
    if observation_scale not in OBSERVATION_SCALES:
        raise ValueError(
            f"observation_scale must be one of {OBSERVATION_SCALES}, got {observation_scale!r}"
        )
    ocfg = ObservationConfig(
        max_vertices=a.max_vertices,
        max_neighbors=a.max_neighbors,
        patch_size=patch_size,
        patch_extent=patch_extent,
        include_mass_centroid=a.include_mass_centroid,
        dynamics=dyn.name,
        length_scale=None if observation_scale == "diameter" else local_length_scale(dom, n),
        density_known=kcfg.sensed and patch_size > 0,
    )
    cfg = core.CoverageConfig(
        domain=dom,
        density=dens,
        dynamics=dyn,
        dt=step,
        observation=ocfg,
        reward=a.reward,
        sensing_radius=sensing_radius,
        subdivisions=a.subdivisions,
        integration_tol=a.integration_tol,
        performance=performance,
        geometry_method=a.geometry_method,
        weights=_check_env_weights(
            weights, n, sensing_radius, performance, dom.diameter, radius_from
        ),
    )

    _check_performance_range(cfg, performance)
    failures = _check_schedule(a.failure_schedule, n)
    arrivals = _check_arrivals(a.arrival_schedule, n, dom, failures)
    n_start = n - sum(len(g) for g in arrivals.values())  # the team at reset
    init = a.initial_positions
    init_mode: str | _F
    if isinstance(init, core.Start):
        init_mode = "custom"
    elif isinstance(init, str):
        if init not in INITIAL_MODES:
            raise ValueError(
                f"initial_positions must be 'uniform', 'clustered', an (n, 2) array or a "
                f"Start, got {init!r}"
            )
        init_mode = init
    else:
        init_mode = check_positions(dom, cast(ArrayLike, init), n_start, cfg.min_separation)
    corner = a.cluster_corner
    if corner == "random":
        corner = None
    if corner is not None:
        corner = check_int("cluster_corner", corner, 0)
        if corner >= dom.n_vertices:
            raise ValueError(
                f"cluster_corner must be < {dom.n_vertices} (vertices of Q), got {corner}"
            )
    tol = None
    if a.terminate_on_convergence is not None:
        tol = check_positive("terminate_on_convergence", a.terminate_on_convergence)
    info_level = a.info_level
    if info_level not in INFO_LEVELS:
        raise ValueError(f"info_level must be one of {INFO_LEVELS}, got {info_level!r}")
    start: core.Start
    if isinstance(init, core.Start):
        start = init
    elif isinstance(init_mode, str):
        start = core.UniformStart() if init_mode == "uniform" else core.ClusteredStart(corner)
    else:
        start = core.FixedStart(init_mode)
    spec = TaskSpec(
        scenario=scenario,
        n_agents=n,
        max_cycles=cycles,
        start=start,
        initial_positions=init_mode,
        cluster_corner=corner,
        terminate_on_convergence=tol,
        failure_schedule=failures,
        failure_prob=check_probability("failure_prob", a.failure_prob),
        info_level=info_level,
        observation_mode=observation,
        knowledge=kcfg,
        density_sampler=sampler,
        maps=maps,
        arrival_schedule=arrivals,
        args=a,
    )
    return cfg, spec


make_task.__signature__ = signature(  # type: ignore[attr-defined]
    render=(),
    leading=(
        inspect.Parameter(
            "args", inspect.Parameter.POSITIONAL_ONLY, default=None, annotation="EnvArgs | None"
        ),
    ),
)
