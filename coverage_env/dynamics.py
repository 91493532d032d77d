"""Agent dynamics: pure functions over arrays, one small class per model.

Every model takes an action in the shared action space ``Box(-1, 1, (2,), float32)``
and turns it into a physical command ``u = action * action_scale`` (componentwise):

===================== ============================ ==================== ==========================
model                 command u                    action_scale         extra state
===================== ============================ ==================== ==========================
``single_integrator`` velocity, ``||u|| <= v_max``  (v_max, v_max)       none
``double_integrator`` acceleration, ``||u||<=a_max`` (a_max, a_max)       velocity (n, 2)
``unicycle``          (v, omega)                   (v_max, omega_max)   heading (n,)
===================== ============================ ==================== ==========================

Finite actions outside [-1, 1] are clipped to the box; for the two integrators the clipped
action is further saturated to unit norm, so that ``||u|| <= v_max`` exactly as in the
paper's Section 4 (``p(t+1) = p(t) + u, ||u|| <= 1``, here with a step ``dt``).

Discrete-time laws (``dt`` the step):

- single integrator: ``p <- p + dt u``;
- double integrator (semi-implicit Euler): ``v <- v + dt a``, then ``||v||`` capped at
  ``v_max``, then ``p <- p + dt v``;
- unicycle: ``theta <- theta + dt omega`` (wrapped to [-pi, pi)), then
  ``p <- p + dt v (cos theta, sin theta)``; ``v`` may be negative (reversing).

Agents never leave Q: after every step the new positions are projected onto Q (the
nearest point of the polygon, :meth:`ConvexPolygon.project`). For the double integrator the
outward component of the velocity is zeroed where a position was projected (an inelastic
wall). The velocity reported for the single integrator and the unicycle is the one
realised over the step after projection, ``(p_new - p_old) / dt``.

All functions accept any leading batch shape: positions ``(..., n, 2)``, so a batched
vector env reuses them unchanged.

Example
-------
>>> import numpy as np
>>> from coverage_env import ConvexPolygon
>>> from coverage_env.dynamics import SingleIntegrator, AgentState
>>> dyn = SingleIntegrator(max_speed=1.0)
>>> s = AgentState.at(np.array([[0.5, 0.5]]))
>>> s2 = dyn.step(s, np.array([[3.0, 0.0]]), 0.1, ConvexPolygon.unit_square())
>>> s2.positions.round(3).tolist()
[[0.6, 0.5]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env._compiled import env_kernels
from coverage_env.domain import ConvexPolygon

__all__ = [
    "AgentState",
    "Dynamics",
    "SingleIntegrator",
    "DoubleIntegrator",
    "Unicycle",
    "make_dynamics",
    "clip_actions",
    "saturate_norm",
    "project_onto_domain",
    "separate_coincident",
]

_F = NDArray[np.float64]


def _positive(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and positive, got {value!r}")
    return v


@dataclass(eq=False, slots=True)
class AgentState:
    """Physical state of n agents (any leading batch shape ``...``). Treat it as read-only:
    every step makes a new one (a plain slotted class, cheap to build on the hot path).

    Attributes
    ----------
    positions : (..., n, 2) p_i.
    velocities : (..., n, 2) the double integrator's velocity state; for the other models
        the velocity realised over the last step (zero after reset).
    headings : (..., n) theta_i in [-pi, pi) (unicycle; zeros otherwise).
    """

    positions: _F
    velocities: _F
    headings: _F

    @classmethod
    def at(
        cls,
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
        headings: ArrayLike | None = None,
    ) -> AgentState:
        """State at ``positions`` (..., n, 2), zero velocity and heading unless given."""
        p = np.array(positions, dtype=np.float64)
        v = np.zeros_like(p) if velocities is None else np.array(velocities, dtype=np.float64)
        h = np.zeros(p.shape[:-1]) if headings is None else np.array(headings, dtype=np.float64)
        return cls(p, v, h)

    def take(self, index: NDArray[np.intp]) -> AgentState:
        """The agents ``index`` along the agent axis (last batch axis)."""
        return AgentState(
            self.positions[..., index, :], self.velocities[..., index, :], self.headings[..., index]
        )


def clip_actions(actions: _F) -> _F:
    """Clip finite actions (..., 2) into the action box [-1, 1]^2 (returns a new array)."""
    return np.clip(actions, -1.0, 1.0)


def saturate_norm(u: _F, limit: float = 1.0) -> _F:
    """Scale the rows of ``u`` (..., 2) whose Euclidean norm exceeds ``limit`` back to it."""
    norm = np.sqrt(u[..., 0] ** 2 + u[..., 1] ** 2)
    scale = np.where(norm > limit, limit / np.maximum(norm, 1e-300), 1.0)
    return u * scale[..., None]


_kernels = env_kernels  # compiled on first use


def project_onto_domain(domain: ConvexPolygon, positions: _F) -> tuple[_F, NDArray[np.bool_]]:
    """Project positions (..., n, 2) onto Q. Returns the projected positions (a new array)
    and a mask (..., n) of the rows that moved."""
    flat = np.array(positions, dtype=np.float64).reshape(-1, 2)
    moved = np.empty(flat.shape[0], dtype=np.bool_)
    _kernels().project_points(
        flat, domain.edge_normals, domain.edge_offsets, domain.vertices, moved
    )
    return flat.reshape(positions.shape), moved.reshape(positions.shape[:-1])


def separate_coincident(new: _F, old: _F, min_separation: float) -> NDArray[np.bool_]:
    """Agents that would end a step closer than ``min_separation`` to another agent.

    Two generators at one point have no Voronoi partition; it happens in practice when
    agents are pushed into the same corner of Q and projected onto the vertex. The
    rule is: every agent of such a pair stays where it was (``old``), repeated until no
    pair is closer than ``min_separation`` (``old`` is assumed separated, so this ends).

    Parameters
    ----------
    new, old : (n, 2) positions after and before the step (a single env).

    Returns
    -------
    (n,) bool mask of the agents that were held back; ``new`` is modified in place.
    """
    n = new.shape[0]
    held = np.zeros(n, dtype=bool)
    if n < 2:
        return held
    _kernels().separate(new, np.ascontiguousarray(old), min_separation**2, held)
    return held


class Dynamics:
    """Base class of an agent dynamics model.

    Attributes
    ----------
    name : one of ``coverage_env.views.DYNAMICS_KINDS``.
    action_size : length of one agent's action (always 2).
    action_scale : (2,) physical command = action * action_scale.
    max_speed : the speed bound v_max.
    """

    name: str = ""
    action_size: int = 2
    max_speed: float
    action_scale: _F
    _scale0: float = 1.0
    _scale1: float = 1.0

    def command(self, actions: _F) -> _F:
        """Physical commands (..., 2) from actions (..., 2): clip, saturate, scale."""
        raise NotImplementedError

    def integrate(self, state: AgentState, command: _F, dt: float) -> AgentState:
        """One step of the unconstrained law (no projection)."""
        raise NotImplementedError

    _kind: int = -1  # index of the fused compiled step (see coverage_env._env_kernels)

    def step(
        self,
        state: AgentState,
        actions: _F,
        dt: float,
        domain: ConvexPolygon,
        min_separation: float = 0.0,
    ) -> AgentState:
        """Advance ``state`` by one step of length ``dt`` under ``actions`` (..., n, 2), then
        project onto ``domain``. With ``min_separation > 0``, agents that would end closer
        than that to another agent of the same env stay put (:func:`separate_coincident`,
        applied to each env of a batch).

        The three built-in models run one fused compiled pass (identical to
        :meth:`step_numpy`, which subclasses may override instead)."""
        if self._kind < 0:
            nxt = self.step_numpy(state, actions, dt, domain)
        else:
            shape = state.positions.shape
            p = state.positions.reshape(-1, 2)
            out_p: _F = np.empty(p.shape)
            out_v: _F = np.empty(p.shape)
            out_h: _F = np.empty(p.shape[0])
            _kernels().advance_points(
                self._kind,
                p,
                state.velocities.reshape(-1, 2),
                state.headings.reshape(-1),
                np.asarray(actions, dtype=np.float64).reshape(-1, 2),
                float(dt),
                self._scale0,
                self._scale1,
                self.max_speed,
                domain.edge_normals,
                domain.edge_offsets,
                domain.vertices,
                out_p,
                out_v,
                out_h,
            )
            if len(shape) > 2:
                out_p, out_v = out_p.reshape(shape), out_v.reshape(shape)
                out_h = out_h.reshape(shape[:-1])
            nxt = AgentState(out_p, out_v, out_h)
        n = nxt.positions.shape[-2]
        if min_separation > 0 and n > 1:
            if nxt.positions.ndim == 2:
                held = separate_coincident(nxt.positions, state.positions, min_separation)
                if held.any():
                    nxt.velocities[held] = 0.0
            else:
                pb, ob = nxt.positions.reshape(-1, n, 2), state.positions.reshape(-1, n, 2)
                vb = nxt.velocities.reshape(-1, n, 2)
                for b in range(pb.shape[0]):
                    held = separate_coincident(pb[b], ob[b], min_separation)
                    if held.any():
                        vb[b][held] = 0.0
        return nxt

    def step_numpy(
        self, state: AgentState, actions: _F, dt: float, domain: ConvexPolygon
    ) -> AgentState:
        """The step in plain numpy: :meth:`command`, :meth:`integrate`, projection onto Q
        (no separation rule)."""
        nxt = self.integrate(state, self.command(actions), dt)
        p, moved = project_onto_domain(domain, nxt.positions)
        v = nxt.velocities
        if moved.any():
            v = self._wall(nxt.positions, p, v, moved)
        return self._finish(state, AgentState(p, v, nxt.headings), dt)

    def _wall(self, unprojected: _F, projected: _F, v: _F, moved: NDArray[np.bool_]) -> _F:
        return v

    def _finish(self, old: AgentState, new: AgentState, dt: float) -> AgentState:
        # realised velocity (single integrator, unicycle)
        return AgentState(new.positions, (new.positions - old.positions) / dt, new.headings)

    def __repr__(self) -> str:
        fields = ", ".join(
            f"{k}={v!r}"
            for k, v in vars(self).items()
            if not k.startswith("_") and k != "action_scale"
        )
        return f"{type(self).__name__}({fields})"


class SingleIntegrator(Dynamics):
    """p <- p + dt u with ``||u|| <= max_speed`` (the paper's Section 4 model)."""

    name = "single_integrator"
    _kind = 0

    def __init__(self, max_speed: float = 1.0) -> None:
        self.max_speed = _positive("max_speed", max_speed)
        self.action_scale = np.array([self.max_speed, self.max_speed])
        self._scale0 = self._scale1 = self.max_speed

    def command(self, actions: _F) -> _F:
        return saturate_norm(clip_actions(actions)) * self.max_speed

    def integrate(self, state: AgentState, command: _F, dt: float) -> AgentState:
        return AgentState(state.positions + dt * command, command, state.headings)


class DoubleIntegrator(Dynamics):
    """v <- v + dt a (``||a|| <= max_accel``), ``||v||`` capped at ``max_speed``,
    p <- p + dt v; the outward velocity component is zeroed at the boundary of Q."""

    name = "double_integrator"
    _kind = 1

    def __init__(self, max_speed: float = 1.0, max_accel: float | None = None) -> None:
        self.max_speed = _positive("max_speed", max_speed)
        self.max_accel = (
            2.0 * self.max_speed if max_accel is None else _positive("max_accel", max_accel)
        )
        self.action_scale = np.array([self.max_accel, self.max_accel])
        self._scale0 = self._scale1 = self.max_accel

    def command(self, actions: _F) -> _F:
        return saturate_norm(clip_actions(actions)) * self.max_accel

    def integrate(self, state: AgentState, command: _F, dt: float) -> AgentState:
        v = saturate_norm(state.velocities + dt * command, self.max_speed)
        return AgentState(state.positions + dt * v, v, state.headings)

    def _wall(self, unprojected: _F, projected: _F, v: _F, moved: NDArray[np.bool_]) -> _F:
        normal = unprojected - projected  # outward direction where projected
        nn = np.sqrt(normal[..., 0] ** 2 + normal[..., 1] ** 2)
        normal = normal / np.maximum(nn, 1e-300)[..., None]
        vn = np.maximum(np.einsum("...j,...j->...", v, normal), 0.0)
        vn = np.where(moved & (nn > 0), vn, 0.0)
        return v - vn[..., None] * normal

    def _finish(self, old: AgentState, new: AgentState, dt: float) -> AgentState:
        return new


class Unicycle(Dynamics):
    """theta <- theta + dt omega, p <- p + dt v (cos theta, sin theta); ``|v| <= max_speed``,
    ``|omega| <= max_turn_rate``."""

    name = "unicycle"
    _kind = 2

    def __init__(self, max_speed: float = 1.0, max_turn_rate: float = np.pi) -> None:
        self.max_speed = _positive("max_speed", max_speed)
        self.max_turn_rate = _positive("max_turn_rate", max_turn_rate)
        self.action_scale = np.array([self.max_speed, self.max_turn_rate])
        self._scale0, self._scale1 = self.max_speed, self.max_turn_rate

    def command(self, actions: _F) -> _F:
        return clip_actions(actions) * self.action_scale

    def integrate(self, state: AgentState, command: _F, dt: float) -> AgentState:
        h = state.headings + dt * command[..., 1]
        h = (h + np.pi) % (2.0 * np.pi) - np.pi
        step = dt * command[..., 0]
        p = state.positions + np.stack([step * np.cos(h), step * np.sin(h)], axis=-1)
        return AgentState(p, state.velocities, h)


def make_dynamics(
    kind: str | Dynamics,
    *,
    max_speed: float = 1.0,
    max_accel: float | None = None,
    max_turn_rate: float | None = None,
) -> Dynamics:
    """Build a dynamics model by name (``"single_integrator"``, ``"double_integrator"``,
    ``"unicycle"``) or return a given :class:`Dynamics` instance unchanged."""
    if isinstance(kind, Dynamics):
        return kind
    if kind == "single_integrator":
        return SingleIntegrator(max_speed)
    if kind == "double_integrator":
        return DoubleIntegrator(max_speed, max_accel)
    if kind == "unicycle":
        return Unicycle(max_speed, np.pi if max_turn_rate is None else max_turn_rate)
    raise ValueError(
        f"unknown dynamics {kind!r}; expected 'single_integrator', 'double_integrator' or "
        "'unicycle'"
    )
