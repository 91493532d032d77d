"""Named scenarios: the paper's figures and a few standard tasks.

A scenario is a set of default constructor values for the environment; explicit keyword
arguments to the env override them (``None`` for an argument whose default is None keeps the
scenario's value; :func:`coverage_env.envs.args.resolve` is the one merge). Defaults are
chosen so that a Lloyd-type controller (saturated at ``max_speed``) converges well within
``max_cycles`` steps of length ``dt``. :data:`SCENARIOS` is the registry:
:func:`register_scenario` adds a :class:`Scenario` (then ``scenario="<name>"`` works in
every front-end and command line), :func:`unregister_scenario` removes it, and
:func:`scenario_table` (the table of docs/scenarios.md) lists the registered ones.

================= ===================================== ================================ === ===========
name              domain Q                              density                          n   start
================= ===================================== ================================ === ===========
``paper-fig1``    ``ConvexPolygon.paper_fig1()``        Gaussian, mean (0.35, 0.25),     16  clustered
                  (irregular heptagon, ~2.2 x 2.0)      cov 0.1 (the paper's exp(-5 ...))
``paper-fig2``    [-1, 1]^2                             ``EllipseRing()`` phi_2: k=500,  16  uniform
                                                        a=1.4, b=0.6, xc=yc=0, r^2=0.3
``paper-fig3``    [-1, 1]^2                             ``EllipseDisk()`` phi_3, same    16  uniform
``line``          [-1, 1]^2                             ``Line(1, -1, 0, k=50)`` phi_1   8   uniform
``moving-target`` [-1, 1]^2                             ``MovingTarget.circle`` radius   8   uniform
                                                        0.5, omega 0.5, k 5
``uniform``       [0, 1]^2                              ``Uniform()``                    16  uniform
``lpac``          [0, 1024]^2                           32 random normal features        32  uniform
                                                        (new draw every reset), sensed
``lpac-large``    [0, 1448]^2                           64 random normal features        64  uniform
``lpac-small``    [0, 512]^2                            8 random normal features         8   uniform
``lpac-peaks*``   as ``lpac*``                          the previous release's draw      as  uniform
================= ===================================== ================================ === ===========

``lpac`` is the partial-knowledge task as CoverageControl 1.3.1 defines it (the LPAC
papers' parameters), each value with its source in CoverageControl's files:

========================== =========== ===========================================================
parameter                  value       source (CoverageControl 1.3.1)
========================== =========== ===========================================================
map (domain)               1024 square ``params/coverage_control_params.toml`` WorldMapSize 1024
features                   32          ``NumGaussianFeatures`` 32
feature sigma              U[40, 60]   ``MinSigma`` / ``MaxSigma``
feature mass (scale)       U[6, 10]    ``MinPeak`` / ``MaxPeak``, passed as the ``scale`` of a
                                       normalised ``BivariateNormalDistribution``
                                       (``coverage_system.cpp``)
truncation                 2 sigma     ``TruncationBND`` 2 (``world_idf.cpp``)
agents                     32          ``NumRobots`` 32
start                      uniform     ``RobotInitDist`` 1024: uniform over the map
sensor                     square 64   ``SensorSize`` 64, centred on the robot
communication range        128         ``CommunicationRange`` 128
max speed, dt              5, 0.2      ``MaxRobotSpeed`` 5, ``TimeStep`` 0.2
episode                    600 steps   ``params/eval.toml`` ``EpisodeSteps`` 600
knowledge raster           4-unit px   here (``map_resolution=256``); CoverageControl: 1 m cells
========================== =========== ===========================================================

The density is :class:`~coverage_env.densities.NormalFeatures`: feature j is ``scale_j``
times a normalised normal pdf, cut to 0 beyond 2 sigma (CoverageControl also scales its map to
a maximum of 1, which no normalized cost sees). It is unknown (``knowledge="sensed"``): every
agent senses it in a square of side 64 around itself and communicates with the agents within
128 (its observed cell is then W(p_i, 128) of eq. (5)). A new density is drawn from the env's
generator at every reset unless ``density`` is given. Its integrals use the fixed degree-8 rule
on 2 x 2 subdivided triangles (``integration_tol=inf``, ``subdivisions=2``): measured against
the adaptive quadrature at tol 1e-4 on 3 instances x 32 random agents, H_V within 4.8e-4
relative, cell masses within 4.2e-4 of the total, centroids within 4.7e-3 of the side (the
2-sigma cut is a jump that no fixed rule resolves; error control at tol 1e-4 costs about 6 s a
partition). ``lpac-small`` keeps the density per area and the sensing on a square of side 512
with 8 agents and 8 features; ``lpac-large`` doubles the area (side 1448, 64 agents, 64
features).

``lpac-peaks``, ``lpac-peaks-large``, ``lpac-peaks-small`` are the previous release's draw
(:class:`GaussianFeatures`: the *peak* value drawn in [6, 10], untruncated, so a sigma = 60
feature carries 2.25 x the mass of a sigma = 40 one), kept so that its figures reproduce. Their
fixed rule (no subdivision) gives H_V within 5e-4 of an exact reference, single cells' masses,
centroids and H_i up to 1.6e-2; pass ``integration_tol=1e-6`` for error control (about 2.7 x
slower on 32 features).

All scenarios: ``dt = 0.1``, ``max_speed = 1.0``, ``max_cycles = 200`` (the unit square uses
``max_speed = 0.5``); ``line`` integrates with ``subdivisions = 4`` (its ridge is sharp).

Integrals. The smooth scenario densities integrate with the fixed degree-8 rule
(``integration_tol=inf``), whose error was measured against a 1e-10 reference over random
configurations of n = 4, 16 and 64 agents: ``paper-fig1`` cell masses within 1.1e-6, H_i
5.2e-6; ``moving-target`` 1.7e-6 and 1.5e-5; ``line`` 2.2e-6 and 1.4e-6 (centroids 6e-5 D);
``paper-fig2`` 9.4e-5 and 1.4e-4 (centroids 7.5e-4 D); ``lpac`` H_V 5e-4. Error control
costs 3 to 20 times more on them (its estimate alone evaluates five times the nodes).
``paper-fig3`` (a density with a jump, where the fixed rule is off by up to 37 % in a cell)
and every user density keep the geometry's error control (``DEFAULT_TOL`` = 1e-6). Pass
``integration_tol`` to choose otherwise.
``clustered`` places all agents in a small region near one corner of Q (corner 0, the lower
left of the heptagon, as in the paper's Figure 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coverage_env import densities
from coverage_env._registry import add_entry, remove_entry
from coverage_env.domain import ConvexPolygon

__all__ = [
    "Scenario",
    "SCENARIOS",
    "GaussianFeatures",
    "NormalFeatureDraw",
    "get_scenario",
    "register_scenario",
    "unregister_scenario",
    "scenario_names",
    "scenario_table",
]


def _box() -> ConvexPolygon:
    return ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Scenario:
    """Defaults of one named scenario.

    Attributes
    ----------
    name : registry key.
    description : one line.
    make_domain, make_density : zero-argument factories (fresh objects per env).
    defaults : other constructor defaults (n_agents, dt, max_speed, max_cycles,
        initial_positions, cluster_corner, ...): names of
        :class:`~coverage_env.envs.args.EnvArgs` fields, merged into a call's arguments by
        :func:`~coverage_env.envs.args.resolve` (an unknown name is a ``ValueError`` at
        :func:`register_scenario` and when an env is made).
    sample_density : None, or a callable ``rng -> Density`` drawing a new density for every
        episode from the env's generator (used unless the env is given a ``density``).
    """

    name: str
    description: str
    make_domain: Any
    make_density: Any
    defaults: dict[str, Any] = field(default_factory=dict)
    sample_density: Any = None

    def values(self) -> dict[str, Any]:
        """All default values, with a fresh domain and density."""
        return {"domain": self.make_domain(), "density": self.make_density(), **self.defaults}


_COMMON = {"dt": 0.1, "max_speed": 1.0, "max_cycles": 200}
_FIXED_RULE = {"integration_tol": float("inf")}  # see the module docstring for its error


class DensityDraw:
    """A distribution of densities: ``draw(rng)`` returns a new
    :class:`~coverage_env.densities.Density`. Passed as an env's ``density``, the env draws
    one from its own generator at every reset (as the ``lpac`` scenarios do)."""

    def __call__(self, rng: np.random.Generator) -> densities.Density:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class GaussianFeatures(DensityDraw):
    """Random Gaussian features on the square [0, side]^2 (the ``lpac`` density): ``n``
    components, means uniform in the square, sigma uniform in ``sigma``, peak value uniform
    in ``peak``; ``GaussianFeatures(...)(rng)`` draws one density."""

    side: float = 1024.0
    n: int = 32
    sigma: tuple[float, float] = (40.0, 60.0)
    peak: tuple[float, float] = (6.0, 10.0)

    def __call__(self, rng: np.random.Generator) -> densities.Density:
        means = rng.uniform(0.0, self.side, (self.n, 2))
        sig = rng.uniform(*self.sigma, self.n)
        peak = rng.uniform(*self.peak, self.n)
        return densities.GaussianMixture(means, covs=list(sig**2), weights=peak)


@dataclass(frozen=True)
class NormalFeatureDraw(DensityDraw):
    """CoverageControl's random importance density on the square [0, side]^2 (the ``lpac``
    density): ``n`` :class:`~coverage_env.densities.NormalFeatures`, means uniform in the
    square, sigma uniform in ``sigma``, mass (CoverageControl's ``scale``) uniform in
    ``scale``, each cut at ``truncation`` sigmas. ``NormalFeatureDraw(...)(rng)`` draws one."""

    side: float = 1024.0
    n: int = 32
    sigma: tuple[float, float] = (40.0, 60.0)
    scale: tuple[float, float] = (6.0, 10.0)
    truncation: float | None = 2.0

    def __call__(self, rng: np.random.Generator) -> densities.Density:
        means = rng.uniform(0.0, self.side, (self.n, 2))
        sig = rng.uniform(*self.sigma, self.n)
        scale = rng.uniform(*self.scale, self.n)
        return densities.NormalFeatures(means, sig, scale, truncation=self.truncation)


_LPAC = {
    "dt": 0.2,
    "max_speed": 5.0,
    "max_cycles": 600,
    "initial_positions": "uniform",
    "knowledge": "sensed",
    "sensor_size": 64.0,
    "communication_range": 128.0,
    "map_resolution": 256,
    "patch_size": 9,  # a 9 x 9 patch reaching 64 from the agent: twice the sensor's half-side
    # the fixed degree-8 rule, without error control: measured against the edge integrals at
    # tol = 1e-10 on 5 instances x 4 configurations, H_V within 5.1e-4, centroids within
    # 9.4e-4 of the side and cell masses within 3.7e-4 of the total, far below what
    # separates the baselines (tens of percent); per cell (mass, first moments over M R_i,
    # H_i) up to 1.6e-2 (1.1e-2 on cells holding >= 1e-3 of the mass), so use
    # integration_tol for per-cell figures; 0.45 ms per partition of 32 agents instead of
    # 1.2 ms with error control (medians on 2 CPU cores)
    "integration_tol": float("inf"),
}
# CoverageControl's truncated features: the fixed rule on 2 x 2 subdivided triangles (its error:
# the module docstring)
_LPAC_NORMAL = {**_LPAC, "subdivisions": 2}


# The partial-knowledge scenarios: name, summary, side of the square Q, agents (= features),
# map resolution (4 units a pixel), patch extent (the same 64-unit reach relative to the
# diameter), the feature draw and the shared settings.
_SENSED_TABLE: tuple[tuple[str, str, float, int, int, float, type, dict[str, Any]], ...] = (
    (
        "lpac",
        "Partial knowledge (CoverageControl / LPAC): 32 agents sense 32 random "
        "normal features on a 1024 square, communication range 128",
        1024.0, 32, 256, 0.045, NormalFeatureDraw, _LPAC_NORMAL,
    ),
    (
        "lpac-large",
        "Partial knowledge, large: 64 agents sense 64 random normal features on a 1448 "
        "square (lpac's agents and features per area, twice its area)",
        1448.0, 64, 362, 0.0318, NormalFeatureDraw, _LPAC_NORMAL,
    ),
    (
        "lpac-small",
        "Partial knowledge, small: 8 agents sense 8 random normal features on a 512 square",
        512.0, 8, 128, 0.09, NormalFeatureDraw, _LPAC_NORMAL,
    ),
    (
        "lpac-peaks",
        "lpac with the previous release's draw: 32 random untruncated Gaussians of peak "
        "6-10 on a 1024 square",
        1024.0, 32, 256, 0.045, GaussianFeatures, _LPAC,
    ),
    (
        "lpac-peaks-large",
        "lpac-large with the previous release's draw (64 untruncated Gaussians, peak 6-10)",
        1448.0, 64, 362, 0.0318, GaussianFeatures, _LPAC,
    ),
    (
        "lpac-peaks-small",
        "lpac-small with the previous release's draw (8 untruncated Gaussians, peak 6-10)",
        512.0, 8, 128, 0.09, GaussianFeatures, _LPAC,
    ),
)  # fmt: skip


def _sensed_scenario(
    name: str,
    summary: str,
    side: float,
    n: int,
    resolution: int,
    extent: float,
    draw_type: type,
    base: dict[str, Any],
) -> Scenario:
    """A partial-knowledge scenario on the square [0, side]^2 whose density is drawn per
    episode by ``draw_type(side=side, n=n)`` (its default density: the draw of seed 0)."""
    draw = draw_type(side=side, n=n)
    return Scenario(
        name,
        summary,
        lambda: ConvexPolygon.box(0.0, 0.0, side, side),
        lambda: draw(np.random.default_rng(0)),
        {**base, "n_agents": n, "map_resolution": resolution, "patch_extent": extent},
        sample_density=draw,
    )


def _fig1_density() -> densities.Density:
    return densities.Gaussian(mean=(0.35, 0.25), cov=0.1)


SCENARIOS: dict[str, Scenario] = {}
"""Registry name -> :class:`Scenario` (:func:`register_scenario`), in registration order:
the env's ``scenario`` argument, :func:`scenario_table` and the command lines' choices."""


def _check(sc: object) -> Scenario:
    """``sc`` as a Scenario with callable factories (ValueError naming what is wrong)."""
    if not isinstance(sc, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {sc!r}")
    for attr in ("make_domain", "make_density"):
        if not callable(getattr(sc, attr)):
            raise ValueError(f"scenario {sc.name!r}: {attr} must be a zero-argument callable")
    if sc.sample_density is not None and not callable(sc.sample_density):
        raise ValueError(f"scenario {sc.name!r}: sample_density must be None or rng -> Density")
    if not isinstance(sc.defaults, dict):
        raise ValueError(f"scenario {sc.name!r}: defaults must be a dict, got {sc.defaults!r}")
    return sc


def register_scenario(scenario: Scenario) -> Scenario:
    """Add ``scenario`` to :data:`SCENARIOS` under its name and return it: the env's
    ``scenario="<name>"`` (and ``pettingzoo.make``'s, the vector env's, the command
    lines') takes it from then on. ValueError for an object that is not a
    :class:`Scenario`, factories that are not callable, an empty name, a name another
    scenario holds, or a key of ``defaults`` that is not an env argument
    (:data:`coverage_env.envs.args.ARG_NAMES`; the message names the key)."""
    sc = _check(scenario)
    # imported here: coverage_env.envs imports this module
    from coverage_env.envs.args import ARG_NAMES, check_names

    check_names(
        sc.defaults, [k for k in ARG_NAMES if k != "scenario"], f"scenario {sc.name!r}'s defaults"
    )
    return add_entry(SCENARIOS, sc.name, sc, "scenario")


def unregister_scenario(name: str) -> Scenario:
    """Remove the registered scenario ``name`` (not a built-in one) and return it."""
    return remove_entry(SCENARIOS, name, _BUILTIN, "scenario")


# The built-in scenarios: their defaults are env arguments (resolve() checks them whenever
# an env is made; the check of register_scenario would import coverage_env.envs, which
# imports this module, while it is being defined).
for _sc in [
    Scenario(
        "paper-fig1",
        "Figure 1: Gaussian density on an irregular convex polygon, clustered start",
        ConvexPolygon.paper_fig1,
        _fig1_density,
        {
            **_COMMON,
            **_FIXED_RULE,
            "n_agents": 16,
            "initial_positions": "clustered",
            "cluster_corner": 0,
        },
    ),
    Scenario(
        "paper-fig2",
        "Figure 2: ellipse ring phi_2 (k=500, a=1.4, b=0.6, r^2=0.3) on [-1, 1]^2",
        _box,
        densities.EllipseRing,
        {**_COMMON, **_FIXED_RULE, "n_agents": 16, "initial_positions": "uniform"},
    ),
    Scenario(
        "paper-fig3",
        "Figure 3: elliptic disk phi_3 (same parameters) on [-1, 1]^2",
        _box,
        densities.EllipseDisk,
        {**_COMMON, "n_agents": 16, "initial_positions": "uniform"},
    ),
    Scenario(
        "line",
        "Section 5: line density phi_1 along y = x on [-1, 1]^2",
        _box,
        lambda: densities.Line(1.0, -1.0, 0.0, k=50.0),
        # phi_1 with k = 50 is a sharp ridge: s = 4 keeps masses within ~1e-3 even for n = 1
        {
            **_COMMON,
            **_FIXED_RULE,
            "n_agents": 8,
            "initial_positions": "uniform",
            "subdivisions": 4,
        },
    ),
    Scenario(
        "moving-target",
        "Section 5: a target moving on a circle (time-varying density) on [-1, 1]^2",
        _box,
        lambda: densities.MovingTarget.circle(center=(0.0, 0.0), radius=0.5, omega=0.5, k=5.0),
        {**_COMMON, **_FIXED_RULE, "n_agents": 8, "initial_positions": "uniform"},
    ),
    Scenario(
        "uniform",
        "Uniform density on the unit square",
        ConvexPolygon.unit_square,
        densities.Uniform,
        {**_COMMON, "max_speed": 0.5, "n_agents": 16, "initial_positions": "uniform"},
    ),
    *(
        _sensed_scenario(name, summary, side, n, resolution, extent, draw, base)
        for name, summary, side, n, resolution, extent, draw, base in _SENSED_TABLE
    ),
]:
    add_entry(SCENARIOS, _sc.name, _check(_sc), "scenario")
_BUILTIN = frozenset(SCENARIOS)


def scenario_names() -> tuple[str, ...]:
    """The registered scenario names."""
    return tuple(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """Look a scenario up by name; ``ValueError`` names the unknown value and the choices."""
    try:
        return SCENARIOS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown scenario {name!r}; expected one of {scenario_names()}") from None


def scenario_table() -> str:
    """The Markdown table of the registered scenarios, generated from :data:`SCENARIOS`
    (name, description, team size, start, episode length, step, what the agents know of the
    density); docs/scenarios.md and the README hold it between ``scenario table`` markers."""
    rows = [
        "| name | description | n | start | steps | dt | density |",
        "|---|---|---|---|---|---|---|",
    ]
    for sc in SCENARIOS.values():
        d = sc.defaults
        known = "sensed" if d.get("knowledge") == "sensed" else "known"
        if sc.sample_density is not None:
            known += ", new draw every reset"
        rows.append(
            f"| `{sc.name}` | {sc.description} | {d.get('n_agents', '')} | "
            f"{d.get('initial_positions', 'random')} | {d.get('max_cycles', '')} | "
            f"{d.get('dt', '')} | {known} |"
        )
    return "\n".join(rows)
