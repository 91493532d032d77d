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

Declarations. A model declares what the rest of the package needs to know of it as class
attributes, so that nothing compares dynamics by name:

===================== ======= ============== ================ ============= ========= =====
model                 heading velocity_state observed_motion  rotates_frame saturates reach
===================== ======= ============== ================ ============= ========= =====
``single_integrator`` no      no             (none)           no            yes       1
``double_integrator`` no      yes            ``"velocity"``   no            yes       2
``unicycle``          yes     no             ``"heading"``    yes           no        1
===================== ======= ============== ================ ============= ========= =====

(``reach`` is :attr:`Dynamics.reach_factor`.) :func:`register_dynamics` adds a model to
:data:`DYNAMICS_MODELS`, the registry :func:`make_dynamics` and the env's ``dynamics``
argument read; docs/extending.md shows a new model end to end.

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
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env._compiled import env_kernels
from coverage_env.domain import ConvexPolygon

__all__ = [
    "AgentState",
    "Dynamics",
    "DYNAMICS_MODELS",
    "register_dynamics",
    "dynamics_class",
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

    A new model is one subclass: its ``name``, its declarations below, ``command`` and
    ``integrate`` (and ``_wall`` / ``_finish`` where the defaults do not fit), registered
    with :func:`register_dynamics`. It runs through :meth:`step_numpy`; the built-in models
    also have a fused compiled step (``_kind``).

    Attributes
    ----------
    name : the registry name (the env's ``dynamics`` argument).
    action_size : length of one agent's action (always 2).
    action_scale : (2,) physical command = action * action_scale.
    max_speed : the speed bound v_max.
    heading : the state carries a heading theta_i: drawn uniformly in [-pi, pi) at reset
        (:meth:`draw_headings`), drawn by the renderer.
    velocity_state : the velocity is integrated state (kept as it is after the step); else
        the reported velocity is the one realised over the step, (p_new - p_old) / dt.
    observed_motion : what the observation's ``velocity`` block holds (:meth:`motion`):
        ``"velocity"`` (v / v_max in the agent frame), ``"heading"`` ((cos, sin) of theta)
        or None (no ``velocity`` block).
    rotates_frame : the agent frame of the observation (cell, neighbours, patch, centroid)
        and the egocentric map window turn with the heading (x axis = heading).
    saturates : an action is clipped to the box and then saturated to unit norm (else only
        clipped; :meth:`action_from_command`).
    reach_factor : one step moves an agent at most ``reach_factor * dt * max_speed``
        (:meth:`reach`; the argument check of ``dt * max_speed`` against the size of Q).
    options : the env's arguments besides ``max_speed`` that the constructor takes
        (``"max_accel"``, ``"max_turn_rate"``; :meth:`from_options`).
    """

    name: str = ""
    action_size: int = 2
    max_speed: float
    action_scale: _F
    heading: ClassVar[bool] = False
    velocity_state: ClassVar[bool] = False
    observed_motion: ClassVar[str | None] = None
    rotates_frame: ClassVar[bool] = False
    saturates: ClassVar[bool] = True
    reach_factor: ClassVar[float] = 1.0
    options: ClassVar[tuple[str, ...]] = ()
    _scale0: float = 1.0
    _scale1: float = 1.0

    @classmethod
    def from_options(cls, max_speed: float = 1.0, **options: float | None) -> Dynamics:
        """The model from the env's dynamics arguments (:func:`make_dynamics`):
        ``cls(max_speed, **given)`` with the arguments of ``options`` that are not None
        (the others are ignored)."""
        given = {k: options[k] for k in cls.options if options.get(k) is not None}
        return cls(max_speed, **given)  # type: ignore[call-arg]

    @classmethod
    def state_dims(cls) -> int:
        """Numbers of one agent's state: position (2), velocity (2, when it is state) and
        heading (1, when there is one)."""
        return 2 + (2 if cls.velocity_state else 0) + (1 if cls.heading else 0)

    @classmethod
    def motion_dims(cls) -> int:
        """Width of the observation's ``velocity`` block (2, or 0 without one)."""
        return 0 if cls.observed_motion is None else 2

    def reach(self, dt: float) -> float:
        """A bound on one step's displacement: ``reach_factor * dt * max_speed``."""
        return float(dt) * self.max_speed * self.reach_factor

    def draw_headings(self, rng: np.random.Generator, n: int) -> _F | None:
        """Starting headings (n,) drawn uniformly in [-pi, pi) (None without a heading)."""
        return rng.uniform(-np.pi, np.pi, n) if self.heading else None

    def motion(self, velocities: _F, headings: _F) -> _F:
        """The ``velocity`` observation of (..., n) agents in world axes, (..., n, 2):
        (cos, sin) of the heading, or v / v_max (see ``observed_motion``)."""
        if self.observed_motion == "heading":
            return np.stack([np.cos(headings), np.sin(headings)], axis=-1)
        return velocities / self.max_speed

    @classmethod
    def action_from_command(cls, normalised: _F) -> _F:
        """The env action of a command already divided by ``action_scale``: clipped to the
        box, or (``saturates``) scaled back to unit norm when longer (as the env does)."""
        if not cls.saturates:
            return np.clip(normalised, -1.0, 1.0)
        norm = float(np.hypot(normalised[0], normalised[1]))
        return normalised / norm if norm > 1.0 else normalised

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
        if self.velocity_state:  # the integrated velocity is the state
            return new
        # the velocity realised over the step (single integrator, unicycle)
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
    velocity_state = True
    observed_motion = "velocity"
    reach_factor = 2.0
    options = ("max_accel",)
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
    heading = True
    observed_motion = "heading"
    rotates_frame = True
    saturates = False
    options = ("max_turn_rate",)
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


DYNAMICS_MODELS: dict[str, type[Dynamics]] = {}
"""Registry name -> model class (:func:`register_dynamics`), in registration order."""


def register_dynamics(cls: type[Dynamics]) -> type[Dynamics]:
    """Add the model ``cls`` to :data:`DYNAMICS_MODELS` under ``cls.name`` (a class
    decorator; returns ``cls``). ValueError for a class that is not a :class:`Dynamics`,
    an empty name, a name already taken by another class, or undeclared motion."""
    if not (isinstance(cls, type) and issubclass(cls, Dynamics)):
        raise ValueError(f"dynamics model must be a Dynamics subclass, got {cls!r}")
    name = cls.name
    if not isinstance(name, str) or not name:
        raise ValueError(f"dynamics model {cls.__name__} needs a name, got {name!r}")
    if DYNAMICS_MODELS.get(name, cls) is not cls:
        raise ValueError(f"dynamics name {name!r} is taken by {DYNAMICS_MODELS[name].__name__}")
    if cls.observed_motion not in (None, "velocity", "heading"):
        raise ValueError(
            f"{cls.__name__}.observed_motion must be None, 'velocity' or 'heading', got "
            f"{cls.observed_motion!r}"
        )
    if cls.observed_motion == "heading" and not cls.heading:
        raise ValueError(f"{cls.__name__} observes its heading but declares none (heading)")
    if cls.rotates_frame != (cls.observed_motion == "heading"):
        # the compiled observation pass writes (cos, sin) exactly when the frame turns
        raise ValueError(
            f"{cls.__name__}: rotates_frame={cls.rotates_frame!r} needs observed_motion="
            f"'heading' (and the reverse), got {cls.observed_motion!r}"
        )
    DYNAMICS_MODELS[name] = cls
    return cls


for _cls in (SingleIntegrator, DoubleIntegrator, Unicycle):
    register_dynamics(_cls)


def _expected() -> str:
    names = [repr(k) for k in DYNAMICS_MODELS]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


def dynamics_class(kind: str | Dynamics | type[Dynamics]) -> type[Dynamics]:
    """The model class of ``kind``: a registry name, a :class:`Dynamics` instance or
    class. ValueError naming ``kind`` for an unknown name."""
    if isinstance(kind, Dynamics):
        return type(kind)
    if isinstance(kind, type) and issubclass(kind, Dynamics):
        return kind
    cls = DYNAMICS_MODELS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"unknown dynamics {kind!r}; expected {_expected()}")
    return cls


def make_dynamics(
    kind: str | Dynamics,
    *,
    max_speed: float = 1.0,
    max_accel: float | None = None,
    max_turn_rate: float | None = None,
) -> Dynamics:
    """Build a dynamics model by name (a key of :data:`DYNAMICS_MODELS`:
    ``"single_integrator"``, ``"double_integrator"``, ``"unicycle"`` and the registered
    ones) or return a given :class:`Dynamics` instance unchanged."""
    if isinstance(kind, Dynamics):
        return kind
    return dynamics_class(kind).from_options(
        max_speed=max_speed, max_accel=max_accel, max_turn_rate=max_turn_rate
    )
