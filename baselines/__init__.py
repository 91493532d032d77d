"""Scripted baselines: the paper's coverage controllers, a near-optimal reference H*,
and the evaluation harness that scores them in :mod:`coverage_env`."""

from baselines.controllers import (
    CONTROLLERS,
    Controller,
    DistributedLloyd,
    Lloyd,
    PCenter,
    RandomController,
    SecondOrderPD,
    Tracking,
    Unicycle,
    ZeroController,
    make_controller,
)
from baselines.optimal import OptimalResult, clear_cache, lloyd_fixed_point, optimal_cost
from baselines.rollout import Rollout, rollout

__all__ = [
    "CONTROLLERS",
    "Controller",
    "DistributedLloyd",
    "Lloyd",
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
    "optimal_cost",
    "rollout",
]
