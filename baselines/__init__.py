"""Scripted baselines: the paper's coverage controllers, a near-optimal reference H*,
and the evaluation harness that scores them in :mod:`coverage_env`.

Example
-------
>>> from coverage_env import voronoi_coverage_v0
>>> from baselines import Lloyd, rollout, scenario_optimal_cost
>>> env = voronoi_coverage_v0.parallel_env(scenario="paper-fig1", n_agents=8)
>>> r = rollout(env, Lloyd(), seed=0)
>>> h_star = scenario_optimal_cost("paper-fig1", 8).cost
>>> bool(r.final_cost < 1.05 * h_star)
True

Command lines: ``python -m baselines.demo``, ``python -m baselines.evaluate``,
``python -m baselines.figures``.

The import name ``baselines`` is also that of OpenAI Baselines (the ``baselines`` distribution
on PyPI). The two cannot be installed in one environment: the second install writes over the
first's ``baselines`` folder. This one is the package that defines :data:`DISTRIBUTION`
(``"coverage-env"``) and ``baselines.rollout``.
"""

from baselines.controllers import (
    CONTROLLERS,
    Controller,
    DistributedLloyd,
    DistributedTracking,
    ExactTracking,
    Gradient,
    Lloyd,
    PCenter,
    PowerLloyd,
    RandomController,
    SecondOrderPD,
    Tracking,
    Unicycle,
    ZeroController,
    _register_builtin,
    make_controller,
    register_controller,
    unregister_controller,
)
from baselines.knowledge import CentralizedCVT, Clairvoyant, DecentralizedCVT
from baselines.optimal import (
    OptimalResult,
    clear_cache,
    lloyd_fixed_point,
    optimal_cost,
    scenario_optimal_cost,
)
from baselines.rollout import Rollout, rollout

DISTRIBUTION = "coverage-env"
"""The distribution that installs this ``baselines`` package (OpenAI Baselines has none)."""

for _c in (Clairvoyant, CentralizedCVT, DecentralizedCVT):  # the partial-knowledge baselines
    _register_builtin(_c)

__all__ = [
    "DISTRIBUTION",
    "CONTROLLERS",
    "CentralizedCVT",
    "Clairvoyant",
    "DecentralizedCVT",
    "Controller",
    "DistributedLloyd",
    "DistributedTracking",
    "ExactTracking",
    "Gradient",
    "Lloyd",
    "PowerLloyd",
    "OptimalResult",
    "PCenter",
    "RandomController",
    "Rollout",
    "SecondOrderPD",
    "Tracking",
    "Unicycle",
    "ZeroController",
    "clear_cache",
    "lloyd_fixed_point",
    "make_controller",
    "register_controller",
    "unregister_controller",
    "optimal_cost",
    "rollout",
    "scenario_optimal_cost",
]
