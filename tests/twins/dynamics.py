"""A toy dynamics model the tests register (the plug-in path of :mod:`coverage_env.dynamics`)."""

from __future__ import annotations

import numpy as np

from coverage_env.dynamics import AgentState, Dynamics, clip_actions, saturate_norm

__all__ = ["DampedIntegrator"]


class DampedIntegrator(Dynamics):
    """v <- (1 - c dt) v + dt a (``||a|| <= max_speed``, ``||v|| <= max_speed``),
    p <- p + dt v."""

    name = "damped_integrator"
    velocity_state = True
    observed_motion = "velocity"

    def __init__(self, max_speed: float = 1.0, damping: float = 0.5) -> None:
        self.max_speed = float(max_speed)
        self.damping = float(damping)
        self.action_scale = np.array([self.max_speed, self.max_speed])

    def command(self, actions: np.ndarray) -> np.ndarray:
        return saturate_norm(clip_actions(actions)) * self.max_speed

    def integrate(self, state: AgentState, command: np.ndarray, dt: float) -> AgentState:
        v = (1.0 - self.damping * dt) * state.velocities + dt * command
        v = saturate_norm(v, self.max_speed)
        return AgentState(state.positions + dt * v, v, state.headings)
