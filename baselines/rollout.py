"""Run a controller in the coverage env and record the time series of one episode.

:func:`rollout` drives a ``voronoi_coverage_v0`` parallel env with a
:class:`~baselines.controllers.Controller` (which reads only ``env.agent_views()``) and
returns a :class:`Rollout` of arrays indexed by step: element 0 is the state after
``reset``, element k the state after the k-th ``step``.

Agents are indexed by ``env.possible_agents``. An agent that fails keeps its last position
(``alive`` is False from the step it was removed), its actions, commands and rewards are
zero from then on, so no array carries NaN.

What is read from the env, all public: ``reset``/``step`` and their ``infos`` (global
``cost``, ``cost_lower_bound``, ``covering_radius``), ``agent_views()`` (what the controller
acts on), ``positions``, ``velocities``, ``headings``, ``partition`` (true cells: centroids
and masses), ``time`` and ``config`` (``dt`` and the dynamics' ``command``). Controllers
that need the whole team's partition (``exact_tracking``, ``distributed_tracking``,
``gradient``) are handed the env through ``Controller.bind`` and read its ``config``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.controllers import Controller

__all__ = ["Rollout", "rollout"]

_F = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Rollout:
    """Time series of one episode (T steps, n = number of possible agents).

    Attributes
    ----------
    agents : the env's ``possible_agents`` (column order of every per-agent array).
    controller : name of the controller.
    seed : the reset seed.
    times : (T + 1,) t after each step (0 at reset).
    cost : (T + 1,) H_V (raw, eq. (3)) of the true partition.
    cost_lower_bound : (T + 1,) H_V,1 = sum of polar moments about the centroids.
    covering_radius : (T + 1,) max over Q of the distance to the nearest agent.
    positions : (T + 1, n, 2); a failed agent keeps its last position.
    velocities : (T + 1, n, 2) p_dot (double integrator: the state; otherwise realised).
    headings : (T + 1, n) theta (unicycle; 0 otherwise).
    centroids : (T + 1, n, 2) centroids of the true Voronoi cells.
    masses : (T + 1, n) masses of the true cells (0 for failed agents).
    alive : (T + 1, n) bool.
    actions : (T, n, 2) actions sent (zero for failed agents).
    commands : (T, n, 2) the physical commands the env applied (after clipping/saturation).
    rewards : (T, n).
    dt : the env's step length.
    dynamics : the env's dynamics kind.
    """

    agents: tuple[str, ...]
    controller: str
    seed: int | None
    times: _F
    cost: _F
    cost_lower_bound: _F
    covering_radius: _F
    positions: _F
    velocities: _F
    headings: _F
    centroids: _F
    masses: _F
    alive: NDArray[np.bool_]
    actions: _F
    commands: _F
    rewards: _F
    dt: float
    dynamics: str

    @property
    def steps(self) -> int:
        """Number of steps T."""
        return int(self.actions.shape[0])

    @property
    def final_cost(self) -> float:
        return float(self.cost[-1])

    @property
    def centroid_distance(self) -> _F:
        """(T + 1, n) ||p_i - C_i|| for the true cells (0 for failed agents)."""
        d = np.linalg.norm(self.positions - self.centroids, axis=-1)
        return np.where(self.alive, d, 0.0)

    @property
    def control_effort(self) -> float:
        """sum over steps and agents of ||u_i||^2 dt (u the applied physical command)."""
        return float(np.sum(self.commands**2) * self.dt)

    def steps_to_within(self, fraction: float = 0.01) -> int:
        """First step k after which the cost stays within ``fraction`` of the final cost
        (|H_V(t) - H_V(T)| <= fraction * |H_V(T)| for all t >= k)."""
        if not (np.isfinite(fraction) and fraction >= 0):
            raise ValueError(f"fraction must be finite and >= 0, got {fraction!r}")
        tol = fraction * abs(self.final_cost)
        outside = np.flatnonzero(np.abs(self.cost - self.final_cost) > tol)
        return 0 if outside.size == 0 else int(outside[-1] + 1)


def _global(infos: dict[str, dict[str, Any]], names: list[str]) -> tuple[float, float, float]:
    for a in names:
        info = infos.get(a, {})
        if "cost" in info:
            return (
                float(info["cost"]),
                float(info["cost_lower_bound"]),
                float(info["covering_radius"]),
            )
    raise ValueError("the env's infos carry no global 'cost' for the live agents")


def rollout(
    env: Any,
    controller: Controller,
    seed: int | None = None,
    max_steps: int | None = None,
    *,
    options: dict[str, Any] | None = None,
) -> Rollout:
    """Run one episode of ``controller`` in ``env`` and record it.

    Parameters
    ----------
    env : a ``voronoi_coverage_v0`` parallel env.
    controller : acts on ``env.agent_views()``; ``controller.reset(seed)`` is called first
        and ``controller.bind(env)`` right after ``env.reset`` (so that it reads the
        episode's own density where the scenario draws one per episode).
    seed : seed for ``env.reset`` (and the controller's own Generator).
    max_steps : stop after this many steps (default: until the env ends the episode).
    options : passed to ``env.reset`` (e.g. ``{"initial_positions": array}``).

    Returns
    -------
    Rollout
    """
    if not isinstance(controller, Controller):
        raise ValueError(f"controller must be a baselines Controller, got {controller!r}")
    if max_steps is not None and (
        isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps < 0
    ):
        raise ValueError(f"max_steps must be None or an integer >= 0, got {max_steps!r}")
    dyn_name = env.config.dynamics.name
    if not controller.supports(dyn_name):
        raise ValueError(
            f"controller {controller.name!r} does not support the env's dynamics {dyn_name!r}"
        )
    agents = list(env.possible_agents)
    index = {a: i for i, a in enumerate(agents)}
    n = len(agents)
    dyn = env.config.dynamics
    dt = float(env.config.dt)
    controller.reset(seed)
    _, infos = env.reset(seed=seed, options=options)
    controller.bind(env)
    live = list(env.agents)

    times: list[float] = []
    cost: list[float] = []
    lb: list[float] = []
    cov: list[float] = []
    pos: list[_F] = []
    vel: list[_F] = []
    head: list[_F] = []
    cen: list[_F] = []
    mass: list[_F] = []
    alive: list[NDArray[np.bool_]] = []
    acts: list[_F] = []
    cmds: list[_F] = []
    rews: list[_F] = []
    last_pos = np.zeros((n, 2))

    def record(names: list[str]) -> None:
        idx = np.array([index[a] for a in names], dtype=np.intp)
        p = np.array(last_pos)
        if idx.size:
            p[idx] = env.positions
        last_pos[:] = p
        part = env.partition
        c = p.copy()
        m = np.zeros(n)
        if idx.size and part is not None:
            c[idx] = part.centroid
            m[idx] = part.mass
        v = np.zeros((n, 2))
        h = np.zeros(n)
        if idx.size:
            v[idx] = env.velocities
            h[idx] = env.headings
        al = np.zeros(n, dtype=bool)
        al[idx] = True
        hv, hv1, r = _global(infos, names) if idx.size else (cost[-1], lb[-1], cov[-1])
        times.append(float(env.time))
        cost.append(hv)
        lb.append(hv1)
        cov.append(r)
        pos.append(p)
        vel.append(v)
        head.append(h)
        cen.append(c)
        mass.append(m)
        alive.append(al)

    views = env.agent_views() if live else {}
    record(live)
    steps = 0
    while live and (max_steps is None or steps < max_steps):
        actions = controller.act(views)
        _, rewards, _, _, infos = env.step(actions)
        steps += 1
        a_arr = np.zeros((n, 2))
        r_arr = np.zeros(n)
        for a in live:
            a_arr[index[a]] = actions[a]
            r_arr[index[a]] = float(rewards.get(a, 0.0))
        live_idx = np.array([index[a] for a in live], dtype=np.intp)
        u = np.zeros((n, 2))
        u[live_idx] = dyn.command(a_arr[live_idx])
        acts.append(a_arr)
        cmds.append(u)
        rews.append(r_arr)
        # the agents after the step, in the env's order (survivors and arrivals)
        survivors = [a for a, info in infos.items() if not info.get("failed", False)]
        views = env.agent_views() if env.agents else None
        record(survivors)
        live = list(env.agents)
        if not survivors:
            break

    return Rollout(
        agents=tuple(agents),
        controller=controller.name,
        seed=seed,
        times=np.array(times),
        cost=np.array(cost),
        cost_lower_bound=np.array(lb),
        covering_radius=np.array(cov),
        positions=np.array(pos),
        velocities=np.array(vel),
        headings=np.array(head),
        centroids=np.array(cen),
        masses=np.array(mass),
        alive=np.array(alive),
        actions=np.array(acts).reshape(-1, n, 2),
        commands=np.array(cmds).reshape(-1, n, 2),
        rewards=np.array(rews).reshape(-1, n),
        dt=dt,
        dynamics=dyn_name,
    )
