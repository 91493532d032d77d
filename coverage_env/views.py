"""What one agent knows: the local view that controllers act on.

The environment builds one :class:`AgentView` per live agent
(``env.agent_views()``). It holds only what a robot could compute from its own
state and local sensing: its state, its own (sensed) cell and the integrals of
the density over it. Scripted controllers (``baselines``) read nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["AgentView", "DYNAMICS_KINDS"]

_F = NDArray[np.float64]

DYNAMICS_KINDS = ("single_integrator", "double_integrator", "unicycle")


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
        if self.dynamics == "unicycle":
            return np.clip(a, -1.0, 1.0)
        norm = float(np.hypot(a[0], a[1]))
        return a / norm if norm > 1.0 else a
