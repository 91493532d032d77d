"""The paper's coverage control laws as scripted controllers.

Every controller is a pure function of one agent's :class:`~coverage_env.views.AgentView`
(its own state, its own sensed cell and the density integrals over it): it computes the
paper's *physical* command (a velocity, an acceleration or a unicycle input (v, omega)) and
converts it with :meth:`AgentView.command_to_action` into the env's action space
[-1, 1]^2 (physical command = action * action_scale, saturated).

========================  ==========================================  =====================
name                      law (paper)                                 dynamics
========================  ==========================================  =====================
``lloyd``                 u = -k (p - C), eq. (4)                     single integrator
``distributed_lloyd``     u = (C - p) / (1 + ||C - p||), Section 4    single integrator
``pcenter``               u = -k (p - c_MEC), Section 3               single integrator
``tracking``              u = C_dot - (k + M_dot / M)(p - C), (6)     single integrator
``exact_tracking``        (I - dC/dP) p_dot = C_dot - k (p - C)       single integrator
``distributed_tracking``  p_dot = (I + dC/dP)(C_dot - k (p - C))      single integrator
``gradient``              p_dot = -(k / (alpha M)) dH/dp, eq. (2)     single integrator
``pd``                    u = -2 k_prop M (p - C) - k_deriv p_dot     double integrator
``unicycle``              omega = 2 k arctan(..), v = -k h . (p - C)  unicycle
``random``                uniform actions from an owned Generator     any
``zero``                  zero action                                 any
========================  ==========================================  =====================

A law declares what it needs of the dynamics in terms of the models' declarations
(:class:`coverage_env.dynamics.Dynamics`), not by their names: :attr:`Controller.needs` maps
declarations to the values the law requires. A velocity law (:data:`VELOCITY_COMMAND`:
no velocity state, no heading, so the position integrates the command) runs on every such
registered model, the PD law (:data:`ACCELERATION_COMMAND`) on every model whose velocity
is integrated state, the unicycle law (:data:`SPEED_TURN_COMMAND`) on every model with a
heading, and ``random`` and ``zero`` on any model; :attr:`Controller.supported_dynamics`
lists the registered models that qualify.

:data:`CONTROLLERS` is the registry (the partial-knowledge laws of :mod:`baselines.knowledge`
join it when :mod:`baselines` is imported): :func:`register_controller` adds a
:class:`Controller` subclass under its ``name`` (then :func:`make_controller`,
``baselines.evaluate``, ``baselines.demo`` and ``training`` take the name),
:func:`unregister_controller` removes it.

``exact_tracking`` and ``distributed_tracking`` (Lee, Diaz-Mercado and Egerstedt, IEEE T-RO
2015) also account for how each centroid moves when the generators move (the Jacobian
dC/dP of :mod:`coverage_env.geometry.jacobian`). They need every agent's position and the
density, so they act on all views at once (:meth:`Controller.act`) and read the domain and
the density from the env they are bound to (:meth:`Controller.bind`, which
:func:`baselines.rollout` calls; or pass ``domain=`` and ``density=``). So does
``gradient`` (f = d^alpha), which integrates eq. (2) over each agent's cell.

Example
-------
>>> from baselines import Lloyd
>>> ctrl = Lloyd(k=1.0)
>>> # actions = ctrl.act(env.agent_views()); env.step(actions)
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from coverage_env._registry import add_entry, remove_entry
from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.dynamics import DYNAMICS_MODELS, Dynamics, dynamics_class
from coverage_env.geometry.performance import Performance, as_performance
from coverage_env.views import AgentView

__all__ = [
    "Controller",
    "Lloyd",
    "DistributedLloyd",
    "PCenter",
    "Tracking",
    "ExactTracking",
    "DistributedTracking",
    "Gradient",
    "SecondOrderPD",
    "Unicycle",
    "RandomController",
    "ZeroController",
    "CONTROLLERS",
    "ACCELERATION_COMMAND",
    "ANY_DYNAMICS",
    "SPEED_TURN_COMMAND",
    "VELOCITY_COMMAND",
    "dynamics_meets",
    "make_controller",
    "reference_controllers",
    "register_controller",
    "unregister_controller",
]

_F = NDArray[np.float64]


MAX_TERMS = 1024
"""Most powers of dC/dP that :class:`DistributedTracking` keeps (one hop each)."""


DECLARATIONS = (
    "heading",
    "velocity_state",
    "observed_motion",
    "rotates_frame",
    "saturates",
    "reach_factor",
)
"""The dynamics declarations a law's :attr:`Controller.needs` may name."""

VELOCITY_COMMAND: Mapping[str, Any] = MappingProxyType({"velocity_state": False, "heading": False})
"""Needs of a law whose command is the velocity p_dot (world axes): first-order holonomic
models, where the position integrates the command (the single integrator)."""
ACCELERATION_COMMAND: Mapping[str, Any] = MappingProxyType(
    {"velocity_state": True, "heading": False}
)
"""Needs of a law whose command is an acceleration: models whose velocity is integrated
state (the double integrator)."""
SPEED_TURN_COMMAND: Mapping[str, Any] = MappingProxyType({"heading": True, "velocity_state": False})
"""Needs of a law whose command is (forward speed, turn rate): models with a heading (the
unicycle)."""
ANY_DYNAMICS: Mapping[str, Any] = MappingProxyType({})
"""Needs of a law that acts in the action space directly (any model)."""


def dynamics_meets(dynamics: str | Dynamics | type[Dynamics], needs: Mapping[str, Any]) -> bool:
    """Whether the model ``dynamics`` (a registered name, a model or its class) declares
    every value of ``needs`` (declaration name -> required value)."""
    cls = dynamics_class(dynamics)
    return all(getattr(cls, k) == v for k, v in needs.items())


class _SupportedDynamics:
    """``Controller.supported_dynamics``: the registered models, in registration order,
    whose declarations meet the class's :attr:`~Controller.needs` (read at each access)."""

    def __get__(self, obj: Any, owner: type) -> tuple[str, ...]:
        needs = owner.needs  # type: ignore[attr-defined]
        return tuple(name for name, cls in DYNAMICS_MODELS.items() if dynamics_meets(cls, needs))


_SUPPORTS: dict[tuple[type, type], bool] = {}  # (controller class, model class) -> supports


def _positive(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


class Controller:
    """Base class: maps an agent's local view to an action in the env's action space.

    Subclasses implement :meth:`command`, the paper's physical command for one agent;
    :meth:`__call__` converts it to an action with ``view.command_to_action``.

    Attributes
    ----------
    name : registry name of the law.
    needs : what the law needs of the dynamics: declaration name (:data:`DECLARATIONS`) ->
        the value the model must declare (:data:`VELOCITY_COMMAND`,
        :data:`ACCELERATION_COMMAND`, :data:`SPEED_TURN_COMMAND`; default
        :data:`ANY_DYNAMICS`).
    supported_dynamics : the registered models that meet ``needs`` (computed at each
        access). A subclass that sets it to a tuple of names is designed for those models
        only.
    requires_knowledge : the law reads what the team has sensed (envs with
        ``knowledge="sensed"`` only).
    requires_weights : the law works on power partitions (envs with ``weights`` only).
    reference_on : the knowledge settings (``"full"``, ``"sensed"``) on which
        :mod:`training.evaluate` runs the law beside a policy by default
        (:func:`reference_controllers`).
    """

    name: ClassVar[str] = "controller"
    needs: ClassVar[Mapping[str, Any]] = ANY_DYNAMICS
    supported_dynamics: ClassVar[tuple[str, ...]] = _SupportedDynamics()  # type: ignore[assignment]
    requires_knowledge: ClassVar[bool] = False
    requires_weights: ClassVar[bool] = False
    reference_on: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def supports(cls, dynamics: str | Dynamics | type[Dynamics]) -> bool:
        """Whether the law is designed for ``dynamics`` (a registered model's name, a model
        or its class): its declarations meet :attr:`needs` (or, where the class lists
        ``supported_dynamics`` by name, it is listed). False for an unknown name."""
        try:
            model = dynamics_class(dynamics)
        except ValueError:
            return False
        known = _SUPPORTS.get((cls, model))
        if known is None:
            listed = inspect.getattr_static(cls, "supported_dynamics")
            if isinstance(listed, _SupportedDynamics):
                known = dynamics_meets(model, cls.needs)
            else:
                known = model.name in listed
            _SUPPORTS[(cls, model)] = known
        return known

    def check_dynamics(self, dynamics: str) -> None:
        """ValueError naming the law, ``dynamics`` and the models it supports, unless it
        :meth:`supports` ``dynamics``."""
        if not self.supports(dynamics):
            needs = ", ".join(f"{k}={v!r}" for k, v in self.needs.items())
            raise ValueError(
                f"controller {self.name!r} does not support dynamics {dynamics!r} "
                f"(supported: {', '.join(self.supported_dynamics) or 'none registered'}; "
                f"it needs {needs or 'nothing'})"
            )

    def reset(self, seed: int | None = None) -> None:
        """Clear internal state (stateless laws: nothing to do)."""

    def bind(self, env: Any) -> None:
        """Called by :func:`baselines.rollout` before each episode with the env the controller
        drives. Local laws read only the agents' views and ignore it; centralized ones read
        the env's ``config`` (domain, density, quadrature) there."""

    def command(self, view: AgentView) -> _F:
        """The physical command (2,) for one agent (velocity, acceleration or (v, omega))."""
        raise NotImplementedError

    def __call__(self, view: AgentView) -> NDArray[np.float32]:
        """Action (2,) float32 in [-1, 1]^2 for one agent."""
        self.check_dynamics(view.dynamics)
        u = np.asarray(self.command(view), dtype=np.float64)
        # never hand NaN to the env: a degenerate view gives the zero command
        if not np.all(np.isfinite(u)):
            u = np.zeros(2)
        return np.asarray(view.command_to_action(u), dtype=np.float32)

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        """Actions for all agents: ``{agent: action}`` for ``views = env.agent_views()``."""
        return {agent: self(view) for agent, view in views.items()}

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


class Lloyd(Controller):
    """Continuous-time Lloyd descent, eq. (4): p_dot = -k (p - C_V), saturated by the env.

    Parameters
    ----------
    k : float
        Positive gain (1/s). Without saturation H_V,2 decays as exp(-2 k t) (Lemma 3.1).
        The default 4 gives k dt = 0.4 at the scenarios' dt = 0.1, well inside the range
        0 < k dt < 2 where the forward-Euler step is stable (k dt = 1 jumps to the centroid:
        the discrete Lloyd algorithm).
    """

    name = "lloyd"
    needs = VELOCITY_COMMAND
    reference_on: ClassVar[tuple[str, ...]] = ("full",)

    def __init__(self, k: float = 4.0) -> None:
        self.k = _positive("k", k)

    def command(self, view: AgentView) -> _F:
        return -self.k * (view.position - view.centroid)


class PowerLloyd(Lloyd):
    """Lloyd descent on the power (weighted Voronoi) cells of an env with ``weights``:
    p_dot = -k (p - C_i), C_i the centroid of the agent's power cell
    {q : ||q - p_i||^2 - w_i <= ||q - p_j||^2 - w_j} (the view's cell and centroid). It
    descends H with the power distance, whose gradient is still 2 M_i (p_i - C_i); an agent
    whose power cell is empty (mass 0) stays. :meth:`bind` refuses an env without weights
    (there the law is ``lloyd``).
    """

    name = "power_lloyd"
    requires_weights = True
    reference_on = ()

    def bind(self, env: Any) -> None:
        if getattr(env.config, "weights", None) is None:
            raise ValueError(
                "controller 'power_lloyd' needs an env with power-partition weights "
                "(weights=[...]); without weights use 'lloyd'"
            )


class DistributedLloyd(Controller):
    """The "coverage behavior" of Section 4: u = (C - p) / (1 + ||C - p||).

    The paper states it for the discrete-time agent p(t+1) = p(t) + u, ||u|| <= 1, on the
    agent's own cell. Here the cell is whatever the view carries: under the env's
    ``sensing_radius="adaptive"`` it is W(p_i, R_i) of eq. (5) with the growing-radius rule
    (equal to V_i), under a fixed radius the possibly larger W(p_i, R).

    Parameters
    ----------
    gain : float, optional
        The velocity command is ``gain * u``. The default ``None`` uses ``1 / dt``, so that
        one env step moves the agent by exactly the paper's displacement u (unless the
        env's speed bound saturates it).
    """

    name = "distributed_lloyd"
    needs = VELOCITY_COMMAND

    def __init__(self, gain: float | None = None) -> None:
        self.gain = None if gain is None else _positive("gain", gain)

    def command(self, view: AgentView) -> _F:
        d = view.centroid - view.position
        u = d / (1.0 + float(np.hypot(d[0], d[1])))
        gain = 1.0 / view.dt if self.gain is None else self.gain
        return gain * u


class PCenter(Controller):
    """p-center heuristic of Section 3: move toward the centre of the minimum enclosing
    circle of the own cell, p_dot = -k (p - c_MEC), saturated by the env.

    Parameters
    ----------
    k : float
        Positive gain (1/s).
    """

    name = "pcenter"
    needs = VELOCITY_COMMAND
    reference_on = ("full",)

    def __init__(self, k: float = 4.0) -> None:
        self.k = _positive("k", k)

    def command(self, view: AgentView) -> _F:
        return -self.k * (view.position - view.mec_center)


class Tracking(Controller):
    """Feedback plus feedforward law for time-varying densities, eq. (6):

        p_dot = C_dot - (k + M_dot / M)(p - C).

    ``C_dot`` and ``M_dot`` are the rates at a fixed cell (``view.centroid_rate``,
    ``view.mass_rate``). For a zero-mass cell (M == 0, where C := p) the ratio M_dot / M is
    taken as 0, so the command is the feedforward C_dot alone. For a static density the law
    is eq. (4).

    Parameters
    ----------
    k : float
        Positive feedback gain (1/s).
    """

    name = "tracking"
    needs = VELOCITY_COMMAND

    def __init__(self, k: float = 4.0) -> None:
        self.k = _positive("k", k)

    def command(self, view: AgentView) -> _F:
        m = float(view.mass)
        ratio = float(view.mass_rate) / m if m > 0.0 else 0.0
        if not np.isfinite(ratio):
            ratio = 0.0
        return view.centroid_rate - (self.k + ratio) * (view.position - view.centroid)


class _WholeTeam(Controller):
    """A law computed from the partition of all agents at once: it reads the positions of
    every view and the domain, density and quadrature of the env it is bound to (or given
    ones); subclasses implement :meth:`velocities`."""

    needs = VELOCITY_COMMAND

    def __init__(
        self,
        k: float = 4.0,
        *,
        domain: ConvexPolygon | None = None,
        density: Density | None = None,
        subdivisions: int | None = None,
    ) -> None:
        self.k = _positive("k", k)
        if domain is not None and not isinstance(domain, ConvexPolygon):
            raise ValueError(f"domain must be a ConvexPolygon or None, got {domain!r}")
        if domain is None and density is not None:
            raise ValueError("density given without a domain: pass domain= as well")
        self._world: tuple[ConvexPolygon, Density, int | None, str] | None = (
            None if domain is None else (domain, as_density(density), subdivisions, "fast")
        )
        self._weights: _F | None = None  # the bound env's power weights (n possible agents)
        self._live_weights: _F | None = None  # those of the agents of the current act()

    def bind(self, env: Any) -> None:
        """Read the domain, density, quadrature subdivision, geometry method and power
        weights of the env (with weights the law works on the power cells)."""
        cfg = env.config
        self._world = (
            cfg.domain,
            cfg.density,
            cfg.subdivisions,
            getattr(cfg, "geometry_method", "fast"),
        )
        # the env's own integration (e.g. the fixed rule of the lpac scenarios): the law's
        # cells are integrated as the env integrates its own
        self._tol_kwargs = dict(getattr(cfg, "tol_kwargs", {}))
        w = getattr(cfg, "weights", None)
        self._weights = None if w is None else np.asarray(w, dtype=np.float64)
        self._live_weights = None

    def _weights_for(self, n: int) -> _F | None:
        """The power weights of the n agents being controlled (None: Voronoi cells)."""
        if self._weights is None:
            return None
        if self._live_weights is not None and self._live_weights.shape[0] == n:
            return self._live_weights
        if self._weights.shape[0] == n:
            return self._weights
        raise ValueError(
            f"controller {self.name!r} is bound to an env with {self._weights.shape[0]} power "
            f"weights but got {n} agents: call act(env.agent_views())"
        )

    def __call__(self, view: AgentView) -> NDArray[np.float32]:
        raise ValueError(
            f"controller {self.name!r} needs the partition of the whole team: "
            "call act(env.agent_views()) with the views of all agents"
        )

    def _partition(self, positions: _F, t: float, **kw: Any) -> Any:
        from coverage_env.geometry import partition

        if self._world is None:
            raise ValueError(
                f"controller {self.name!r} is not bound to an env: run it with "
                "baselines.rollout, call bind(env), or pass domain= and density="
            )
        domain, density, subdivisions, method = self._world
        w = self._weights_for(positions.shape[0])
        if w is not None:
            kw["weights"] = w
        for key, value in getattr(self, "_tol_kwargs", {}).items():
            kw.setdefault(key, value)
        return partition(
            positions, domain, density, t, subdivisions=subdivisions, method=method,
            compute_mec=False, **kw,
        )  # fmt: skip

    def velocities(self, positions: _F, t: float) -> _F:
        """The law's p_dot (n, 2) for all agents at ``positions`` (n, 2) and time t."""
        raise NotImplementedError

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        if not views:
            return {}
        vs = list(views.values())
        for v in vs:
            self.check_dynamics(v.dynamics)
        positions = np.array([v.position for v in vs], dtype=np.float64)
        if self._weights is not None:  # the weights of these agents (agent_<i>)
            idx = [int(str(a).rsplit("_", 1)[1]) for a in views]
            self._live_weights = self._weights[idx]
        pdot = self.velocities(positions, float(vs[0].t))
        out = {}
        for agent, v, u in zip(views, vs, pdot):
            if not np.all(np.isfinite(u)):
                u = np.zeros(2)
            out[agent] = np.asarray(v.command_to_action(u), dtype=np.float32)
        return out


class Gradient(_WholeTeam):
    """Gradient descent on H_V for f(d) = d^alpha, eq. (2), each agent's step scaled by its
    cell's mass:

        p_dot_i = -(k / (alpha M_i)) dH_V/dp_i,
        dH_V/dp_i = -alpha integral over V_i of ||q - p_i||^(alpha - 2) (q - p_i) phi(q) dq.

    For alpha = 2 this is the Lloyd law (4), p_dot = -k (p - C); for any alpha the flow
    descends H_V (dH_V/dt = -sum_i k / (alpha M_i) ||dH_V/dp_i||^2). The gradient is the
    engine's (``Partition.gradient`` with ``performance=("power", alpha)``), an integral
    over the agent's own Voronoi cell. An agent with a zero-mass cell holds still. On an
    env with power weights (``weights=``) the cells are the power cells (alpha = 2 only;
    the law is then ``power_lloyd``'s).

    Parameters
    ----------
    k : float
        Positive gain (1/s). Near a minimum the command is about k c l^(alpha - 2) times the
        offset from it, l the cell's size (c = 4/3 for alpha = 4 on a square cell of side
        2 l): for alpha > 2 and small cells a larger gain than Lloyd's is useful.
    alpha : float, optional
        Exponent of f = d^alpha, >= 1. Default: the bound env's ``config.performance`` when
        the env has one, else 2.
    domain, density, subdivisions : optional, as for :class:`ExactTracking`.
    """

    name = "gradient"

    def __init__(
        self,
        k: float = 4.0,
        *,
        alpha: float | None = None,
        domain: ConvexPolygon | None = None,
        density: Density | None = None,
        subdivisions: int | None = None,
    ) -> None:
        super().__init__(k, domain=domain, density=density, subdivisions=subdivisions)
        self.alpha = None if alpha is None else Performance(alpha).alpha  # validates it
        self._env_alpha: float | None = None

    def bind(self, env: Any) -> None:
        super().bind(env)
        perf = getattr(env.config, "performance", None)
        self._env_alpha = None if perf is None else as_performance(perf).alpha
        if self._weights is not None and self.exponent != 2.0:
            raise ValueError(
                f"controller 'gradient' with alpha={self.exponent:g}: the env's power weights "
                "define cells for f = d^2 only (alpha=2)"
            )

    @property
    def exponent(self) -> float:
        """The alpha in use: the constructor's, else the bound env's, else 2."""
        if self.alpha is not None:
            return self.alpha
        return 2.0 if self._env_alpha is None else self._env_alpha

    def velocities(self, positions: _F, t: float) -> _F:
        alpha = self.exponent
        part = self._partition(positions, t, performance=("power", alpha), compute_rates=False)
        m = part.mass
        scale = np.divide(-self.k / alpha, m, out=np.zeros_like(m), where=m > 0.0)
        return np.asarray(scale[:, None] * part.gradient, dtype=np.float64)


class _CentroidTracking(_WholeTeam):
    """Shared part of the tracking laws that use dC/dP: the partition of all agents, the
    Jacobian and the open-loop term u = C_dot - k (p - C); subclasses map u to p_dot."""

    def velocities(self, positions: _F, t: float) -> _F:
        """The law's p_dot (n, 2) for all agents at ``positions`` (n, 2) and time t."""
        from coverage_env.geometry.jacobian import centroid_jacobian

        part = self._partition(positions, t, compute_rates=True)
        assert self._world is not None  # _partition checked it
        _, density, subdivisions, _ = self._world
        J = centroid_jacobian(
            part, density, t, subdivisions=subdivisions, sparse=True,
            weights=self._weights_for(part.n),
        )  # fmt: skip
        dead = part.mass <= 0.0
        u = part.centroid_rate - self.k * (part.points - part.centroid)
        if dead.any():
            # a zero-mass cell has C := p, no feedback and no feedforward: it holds still
            from scipy.sparse import diags_array

            keep = diags_array(np.repeat(~dead, 2).astype(np.float64))
            J = (keep @ J).tocsr()
            u[dead] = 0.0
        return self._map(J, u.reshape(-1)).reshape(part.n, 2)

    def _map(self, J: Any, u: _F) -> _F:
        """p_dot (2 n,) from the sparse (2 n, 2 n) dC/dP and u = C_dot - k (p - C)."""
        raise NotImplementedError


class ExactTracking(_CentroidTracking):
    """Centralized exact tracking of the moving centroids (Lee, Diaz-Mercado and Egerstedt,
    IEEE T-RO 2015): with e = p - C(p, t), de/dt = (I - dC/dP) p_dot - dC/dt|_cells, so

        (I - dC/dP) p_dot = C_dot - k (p - C)

    gives de/dt = -k e: started centroidal, the agents stay centroidal while the density
    moves (law (6) ignores dC_i/dp_j and drifts off). C_dot is the rate at fixed cells
    (``centroid_rate``); dC/dP comes from line integrals along the Voronoi edges
    (:func:`coverage_env.geometry.jacobian.centroid_jacobian`). The 2n x 2n system is solved
    for all agents at once (sparse LU). An agent with a zero-mass cell holds still. The law
    uses the exact Voronoi partition of the whole team whatever the env's ``sensing_radius``;
    on an env with power weights (``weights=``), the power partition and its centroids
    (dC/dP along the power bisectors).

    Regularisation: where the smallest singular value sigma of A = I - dC/dP falls below
    ``min_singular_value`` s0 the system is solved damped toward the open-loop term u (law
    (6) without its M_dot / M term),

        p_dot = u + (A^T A + lambda^2 I)^-1 A^T (u - A u),   lambda^2 = s0^2 - sigma^2,

    which is the exact solution for sigma >= s0 and tends to u as sigma -> 0: the directions
    in which A is nearly singular are not amplified by 1 / sigma. (On the ``moving-target``
    circle with 8 agents from a centroidal start the undamped law reached max H_V,2 = 1e-2
    on some starts, law (6) 8.7e-4; damped with s0 = 0.01, 1.5e-5. s0 = 0 gives the
    undamped law, least squares where A is exactly singular.)

    Exact tracking follows a centroidal configuration only while I - dC/dP stays
    invertible (it is 1/2 M^-1 times the Hessian of H_V there): where a moving density
    makes the tracked configuration lose stability the commanded speed grows and the
    agents fall off it (see :func:`baselines.plotting.tracking_comparison_runs`).

    Parameters
    ----------
    k : float
        Positive feedback gain (1/s).
    min_singular_value : float
        s0 of the regularisation above (>= 0; 0.01 by default).
    domain, density, subdivisions : optional
        The world the law integrates over; :meth:`bind` (called by
        :func:`baselines.rollout`) takes them from the env instead.
    """

    name = "exact_tracking"

    def __init__(
        self,
        k: float = 4.0,
        *,
        min_singular_value: float = 0.01,
        domain: ConvexPolygon | None = None,
        density: Density | None = None,
        subdivisions: int | None = None,
    ) -> None:
        super().__init__(k, domain=domain, density=density, subdivisions=subdivisions)
        s0 = min_singular_value
        if (
            isinstance(s0, bool)
            or not isinstance(s0, (int, float, np.number))
            or not (np.isfinite(s0) and s0 >= 0)
        ):
            raise ValueError(
                f"min_singular_value must be a finite number >= 0, got {min_singular_value!r}"
            )
        self.min_singular_value = float(s0)

    def _map(self, J: Any, u: _F) -> _F:
        from scipy.sparse import identity
        from scipy.sparse.linalg import splu

        eye = identity(J.shape[0], format="csc")
        A = (eye - J).tocsc()
        s0 = self.min_singular_value
        sigma = _smallest_singular_value(A) if s0 > 0 else np.inf
        if sigma < s0:  # damped toward u
            lam2 = s0 * s0 - sigma * sigma
            N = (A.T @ A + lam2 * eye).tocsc()
            return np.asarray(u + splu(N).solve(A.T @ (u - A @ u)), dtype=np.float64)
        try:
            x = splu(A).solve(u)
        except RuntimeError:  # exactly singular
            x = np.full_like(u, np.nan)
        if not np.all(np.isfinite(x)):
            x = np.linalg.lstsq(A.toarray(), u, rcond=None)[0]
        return np.asarray(x, dtype=np.float64)


def _smallest_singular_value(A: Any) -> float:
    """The smallest singular value of the sparse square ``A``: exact (dense SVD) up to
    512 rows, else by 30 steps of inverse iteration on A^T A (0 where A is singular)."""
    from scipy.sparse.linalg import splu

    n = A.shape[0]
    if n <= 512:
        return float(np.linalg.svd(A.toarray(), compute_uv=False)[-1])
    try:
        lu = splu(A.tocsc())
    except RuntimeError:
        return 0.0
    v = np.random.default_rng(0).standard_normal(n)
    v /= np.linalg.norm(v)
    g = 0.0
    for _ in range(30):
        w = lu.solve(lu.solve(v, trans="T"))  # (A^T A)^-1 v
        g = float(np.linalg.norm(w))
        if not np.isfinite(g) or g == 0.0:
            return 0.0
        v = w / g
    return float(1.0 / np.sqrt(g))


class DistributedTracking(_CentroidTracking):
    """Distributed approximation of :class:`ExactTracking`: the Neumann series
    (I - dC/dP)^-1 = I + dC/dP + (dC/dP)^2 + ... truncated after ``terms`` powers,

        p_dot = (I + dC/dP + ... + (dC/dP)^terms) (C_dot - k (p - C)).

    dC_i/dp_j is non-zero only for Voronoi neighbours, so with ``terms = 1`` agent i needs
    its own cell's edge integrals and the open-loop terms of its neighbours (one hop of
    communication; ``terms = m`` needs m hops). This is the TVD-D1 law of Lee,
    Diaz-Mercado and Egerstedt (IEEE T-RO 2015) for ``terms = 1``. Here the products are
    formed centrally from the whole team's Jacobian (the same numbers each agent would
    compute from its own edges and its neighbours' messages). The series converges only
    where the spectral radius of dC/dP is below 1.

    Parameters
    ----------
    k : float
        Positive feedback gain (1/s).
    terms : int
        Number of powers of dC/dP kept (1 to ``MAX_TERMS`` = 1024).
    domain, density, subdivisions : optional, as for :class:`ExactTracking`.
    """

    name = "distributed_tracking"

    def __init__(
        self,
        k: float = 4.0,
        *,
        terms: int = 1,
        domain: ConvexPolygon | None = None,
        density: Density | None = None,
        subdivisions: int | None = None,
    ) -> None:
        super().__init__(k, domain=domain, density=density, subdivisions=subdivisions)
        if (
            isinstance(terms, bool)
            or not isinstance(terms, (int, np.integer))
            or not 1 <= terms <= MAX_TERMS
        ):
            raise ValueError(f"terms must be an integer in [1, {MAX_TERMS}], got {terms!r}")
        self.terms = int(terms)

    def _map(self, J: Any, u: _F) -> _F:
        out = u.copy()
        power = u
        for _ in range(self.terms):
            power = J @ power
            out += power
        return out


class SecondOrderPD(Controller):
    """PD law for the double integrator p_ddot = u (Section 6):

        u = -2 k_prop M (p - C) - k_deriv p_dot.

    Along the closed loop E = k_prop H_V + 1/2 sum ||p_dot||^2 is non-increasing
    (E_dot = -k_deriv sum ||p_dot||^2), so the agents converge to a centroidal
    configuration (LaSalle).

    Parameters
    ----------
    k_prop, k_deriv : float
        Positive gains. The spring term is mass-weighted (stiffness 2 k_prop M_i), so the
        useful ``k_prop`` scales with 1 / (mass per cell). The defaults suit the built-in
        scenarios' scale (paper-fig1: total mass about 0.6; with n = 8 the stiffness is about
        150 near the peak and about 1 in the low-density corner where the agents start);
        with much smaller gains agents that overshoot into cells of negligible mass there
        barely feel the spring and the damping stops them.
    """

    name = "pd"
    needs = ACCELERATION_COMMAND

    def __init__(self, k_prop: float = 500.0, k_deriv: float = 4.0) -> None:
        self.k_prop = _positive("k_prop", k_prop)
        self.k_deriv = _positive("k_deriv", k_deriv)

    def command(self, view: AgentView) -> _F:
        return -2.0 * self.k_prop * view.mass * (view.position - view.centroid) - (
            self.k_deriv * view.velocity
        )


class Unicycle(Controller):
    """Unicycle law of Section 6 with the heading flip.

    With h = (cos theta, sin theta), h_perp = (-sin theta, cos theta) and e = p - C::

        omega = 2 k arctan((h_perp . e) / (h . e)),    v = -k h . e.

    The paper uses the symmetry (theta, v) -> (theta + pi, -v) to keep h . e <= 0 (the
    vehicle faces its centroid). The env owns theta, so the flip is applied to the command
    rather than to the state: in the flipped frame h' = -h both the numerator and the
    denominator of the arctan change sign (their ratio, hence omega, is unchanged), and the
    forward speed v' = -k h' . e along h' is the ground velocity of -v' along h. The flipped
    law written in the env's heading is therefore the formula above with the *principal*
    arctan (range (-pi/2, pi/2), never atan2); when h . e = 0 the limit +-pi/2 (sign of the
    numerator) is used. Along the closed loop d/dt ||e||^2 = -2 k (h . e)^2 <= 0 at a fixed
    centroid. The command is then saturated componentwise to (max_speed, max_turn_rate).

    Parameters
    ----------
    k : float
        Positive gain k_prop (1/s).
    """

    name = "unicycle"
    needs = SPEED_TURN_COMMAND

    def __init__(self, k: float = 4.0) -> None:
        self.k = _positive("k", k)

    def command(self, view: AgentView) -> _F:
        th = float(view.heading)
        h = np.array([np.cos(th), np.sin(th)])
        h_perp = np.array([-np.sin(th), np.cos(th)])
        e = view.position - view.centroid
        num, den = float(h_perp @ e), float(h @ e)
        if num == 0.0 and den == 0.0:
            omega = 0.0
        else:
            # arctan(num / den) without dividing: atan2 of the pair mapped to den >= 0
            s = 1.0 if den >= 0.0 else -1.0
            omega = 2.0 * self.k * float(np.arctan2(s * num, abs(den)))
        v = -self.k * den
        return np.array([v, omega])


class RandomController(Controller):
    """Uniformly random actions in [-1, 1]^2 from the controller's own Generator.

    Parameters
    ----------
    seed : int, optional
        Seed of the owned ``np.random.Generator``; :meth:`reset` re-seeds it.
    """

    name = "random"
    reference_on = ("full", "sensed")

    def __init__(self, seed: int | None = 0) -> None:
        if seed is not None and (int(seed) != seed or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        self.seed = None if seed is None else int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self, seed: int | None = None) -> None:
        """Re-seed the Generator with ``seed`` (or the constructor's seed)."""
        if seed is not None and (int(seed) != seed or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        self._rng = np.random.default_rng(self.seed if seed is None else int(seed))

    def command(self, view: AgentView) -> _F:
        return self._rng.uniform(-1.0, 1.0, size=2) * view.action_scale

    def __call__(self, view: AgentView) -> NDArray[np.float32]:
        self.check_dynamics(view.dynamics)
        # sample directly in action space (the unit box, not the unit disk)
        return self._rng.uniform(-1.0, 1.0, size=2).astype(np.float32)


class ZeroController(Controller):
    """The zero action: agents stay put (single integrator), coast (double integrator) or
    stand still (unicycle)."""

    name = "zero"

    def command(self, view: AgentView) -> _F:
        return np.zeros(2)


CONTROLLERS: dict[str, type[Controller]] = {}
"""Registry name -> :class:`Controller` subclass (:func:`register_controller`), in
registration order."""

_BUILTIN: set[str] = set()


def register_controller(cls: type[Controller]) -> type[Controller]:
    """Add the law ``cls`` to :data:`CONTROLLERS` under ``cls.name`` (a class decorator;
    returns ``cls``): :func:`make_controller`, ``baselines.evaluate``, ``baselines.demo``
    and the training command lines take the name from then on. ValueError for a class
    that is not a :class:`Controller` subclass, an empty name, a name another class holds,
    or ``needs`` naming something that is not a dynamics declaration."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"controller must be a Controller subclass, got {cls!r}")
    bad = [k for k in cls.needs if k not in DECLARATIONS]
    if bad:
        raise ValueError(
            f"{cls.__name__}.needs names {bad[0]!r}, not a dynamics declaration; the "
            f"declarations are {', '.join(DECLARATIONS)}"
        )
    return add_entry(CONTROLLERS, cls.name, cls, "controller")


def _register_builtin(cls: type[Controller]) -> None:
    register_controller(cls)
    _BUILTIN.add(cls.name)


def unregister_controller(name: str) -> type[Controller]:
    """Remove the registered law ``name`` (not a built-in one) and return its class."""
    return remove_entry(CONTROLLERS, name, _BUILTIN, "controller")


for _cls in (
    Lloyd,
    PowerLloyd,
    DistributedLloyd,
    PCenter,
    Tracking,
    ExactTracking,
    DistributedTracking,
    Gradient,
    SecondOrderPD,
    Unicycle,
    RandomController,
    ZeroController,
):
    _register_builtin(_cls)


def reference_controllers(knowledge: str) -> tuple[str, ...]:
    """The registered laws that :mod:`training.evaluate` runs beside a policy by default
    under ``knowledge`` (``"full"`` or ``"sensed"``): those whose ``reference_on`` names
    it, in registration order, the ones that are references under that setting only
    first (full: lloyd, pcenter; sensed: clairvoyant, centralized_cvt, decentralized_cvt),
    then those shared by both (random)."""
    if knowledge not in ("full", "sensed"):
        raise ValueError(f"knowledge must be 'full' or 'sensed', got {knowledge!r}")
    refs = [(n, c.reference_on) for n, c in CONTROLLERS.items() if knowledge in c.reference_on]
    return (*(n for n, r in refs if len(r) == 1), *(n for n, r in refs if len(r) > 1))


def make_controller(name: str, **params: Any) -> Controller:
    """Build a controller by registry name (see :data:`CONTROLLERS`) with its parameters.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones).
    """
    try:
        cls = CONTROLLERS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}"
        ) from None
    return cls(**params)
