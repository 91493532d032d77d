"""What one agent knows: the local view that controllers act on.

The environment builds one :class:`AgentView` per live agent
(``env.agent_views()``). It holds only what a robot could compute from its own
state and local sensing: its state, its own (sensed) cell and the integrals of
the density over it. Scripted controllers (``baselines``) read nothing else.

Under limited sensing the integrals over the sensed cells (mass, centroid, rates) and
the minimum enclosing circles are the expensive part of a view, and many controllers
never read them (the partial-knowledge baselines read cells and positions only). The
env's views then defer them (:func:`deferred_views`): each group is computed for all
agents at once, with the same values, the first time any view reads one of its fields.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env.dynamics import DYNAMICS_MODELS, dynamics_class

__all__ = ["AgentView", "DYNAMICS_KINDS", "deferred_views"]

_F = NDArray[np.float64]

DYNAMICS_KINDS: tuple[str, ...] = tuple(DYNAMICS_MODELS)
"""The built-in dynamics models' names (:data:`coverage_env.dynamics.DYNAMICS_MODELS`)."""


@dataclass(frozen=True, eq=False)
class AgentView:
    """Local view of one agent at time ``t``.

    Attributes
    ----------
    agent : the agent's name, e.g. ``"agent_3"``.
    position : (2,) p_i.
    velocity : (2,) p_dot_i (double integrator state; for the other dynamics, the
        velocity realised in the last step, zero after reset).
    heading : theta_i in radians (unicycle; 0.0 for the other dynamics).
    cell : (k, 2) CCW vertices of the agent's sensed cell, absolute coordinates:
        the exact Voronoi cell V_i, or W(p_i, R) of eq. (5) under limited sensing.
    sensing_radius : R used for the cell (``inf`` for the exact cell).
    mass, centroid : M and C of the sensed cell (C = p_i when M == 0).
    mass_rate, centroid_rate : M_dot and C_dot at a fixed cell (time-varying densities).
    mec_center, mec_radius : minimum enclosing circle of the sensed cell.
    neighbors : (m, 2) positions of the sensed Voronoi neighbours relative to p_i.
    t, dt : time and integration step.
    dynamics : one of :data:`DYNAMICS_KINDS`.
    action_scale : (2,) physical command = action * action_scale, componentwise
        (single/double integrator: (max_speed, max_speed) or (max_accel, max_accel);
        unicycle: (max_speed, max_turn_rate) for (v, omega)).
    """

    agent: str
    position: _F
    velocity: _F
    heading: float
    cell: _F
    sensing_radius: float
    mass: float
    centroid: _F
    mass_rate: float
    centroid_rate: _F
    mec_center: _F
    mec_radius: float
    neighbors: _F
    t: float
    dt: float
    dynamics: str
    action_scale: _F

    def command_to_action(self, command: NDArray[np.float64]) -> _F:
        """Convert a physical command (velocity, acceleration or (v, omega)) to an action in
        the env's action space [-1, 1]^2, saturating like the env does."""
        a = np.asarray(command, dtype=np.float64) / self.action_scale
        return dynamics_class(self.dynamics).action_from_command(a)


# the fields a deferred view computes on first use, by group
_INTEGRALS = ("mass", "centroid", "mass_rate", "centroid_rate")
_MEC = ("mec_center", "mec_radius")


class _Deferred:
    """The deferred fields of one step's views: ``integrals()`` -> (M (m,), C (m, 2),
    M_dot (m,), C_dot (m, 2)) and ``mec()`` -> (centres (m, 2), radii (m,)), each called
    at most once."""

    def __init__(self, integrals: Callable[[], tuple], mec: Callable[[], tuple]) -> None:
        self._fns = {_INTEGRALS: integrals, _MEC: mec}
        self._done: dict[tuple[str, ...], tuple] = {}

    def fill(self, view: AgentView, i: int, group: tuple[str, ...]) -> None:
        if group not in self._done:
            self._done[group] = tuple(np.asarray(a) for a in self._fns[group]())
        for name, arr in zip(group, self._done[group]):
            v = arr[i]
            object.__setattr__(view, name, float(v) if arr.ndim == 1 else np.array(v))


class _DeferredView(AgentView):
    """An :class:`AgentView` whose integral and enclosing-circle fields are computed on
    first use (for all views of the step at once); otherwise the same."""

    def __getattr__(self, name: str) -> Any:  # only called for fields not yet set
        group = _INTEGRALS if name in _INTEGRALS else _MEC if name in _MEC else None
        d = self.__dict__.get("_deferred")
        if group is None or d is None:
            raise AttributeError(name)
        d.fill(self, self.__dict__["_row"], group)
        return self.__dict__[name]

    def __reduce__(self) -> tuple:
        """Copies and pickles are plain, complete :class:`AgentView` objects."""
        return (AgentView, tuple(getattr(self, f.name) for f in fields(AgentView)))


def deferred_views(
    rows: Sequence[dict[str, Any]],
    integrals: Callable[[], tuple],
    mec: Callable[[], tuple],
) -> list[AgentView]:
    """Views from ``rows`` (each an :class:`AgentView`'s fields except the integrals and
    the enclosing circle); ``integrals()`` and ``mec()`` give those for every row (see
    :class:`_Deferred`) and run only when some view reads one of their fields."""
    d = _Deferred(integrals, mec)
    out: list[AgentView] = []
    for i, row in enumerate(rows):
        v = object.__new__(_DeferredView)
        fields_ = v.__dict__  # frozen: filled directly, once
        fields_.update(row)
        fields_["_deferred"] = d
        fields_["_row"] = i
        out.append(v)
    return out
