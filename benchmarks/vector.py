"""Batched env throughput: ``python -m benchmarks.vector``.

Agent-steps per second of :class:`coverage_env.vector.VectorCoverageEnv` (random actions,
n = 16, exact geometry) for the Figure-1 Gaussian, the uniform density (both on the
Figure-1 polygon) and the Figure-2 ellipse ring (on [-1, 1]^2), for B = 1, 16, 64, 256
environments, beside what bounds it, measured in the same run:

- ``geometry floor``: :func:`coverage_env.geometry.batched.batched_partition` alone on the
  same B n positions (cells, density on every quadrature node, integrals): the part of a
  step no env can skip;
- ``SB3 VecEnv``: the same step through
  :class:`coverage_env.wrappers.sb3_vector.BatchedSharedPolicyVecEnv` (B n slots);
- ``parallel env``: B = 1 through the PettingZoo parallel API (``voronoi_coverage_v0``).

Two rates per row: ``1 thread`` (``VectorCoverageEnv(parallel=False)``, CPU time) and
``threads`` (``parallel=True``: the B partitions spread over numba's threads, wall time,
which is what threads buy; it needs the other cores idle to mean anything).

Agents start uniformly in Q (the scenarios' clustered start would time the first steps of
an episode only); episodes last the scenario's ``max_cycles``, so the automatic resets are
part of the time. Times are medians of repeats of this process's CPU time
(``time.process_time``), which on a shared machine leaves out the time spent waiting for a
core; the ratio to the floor is the most stable figure.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

N_AGENTS = 16
BATCHES = (1, 16, 64, 256)


def cases() -> list[tuple[str, dict[str, Any]]]:
    """(name, env keyword arguments) of the benchmark densities (those of
    ``benchmarks.geometry.scenarios`` when it exists)."""
    try:
        from benchmarks.geometry import scenarios

        table = {name: (dom, dens) for name, dom, dens in scenarios()}
    except ImportError:  # pragma: no cover - the geometry benchmark is optional
        from coverage_env import ConvexPolygon
        from coverage_env.densities import EllipseRing, Gaussian, Uniform

        fig1 = ConvexPolygon.paper_fig1()
        table = {
            "uniform": (fig1, Uniform()),
            "gaussian": (fig1, Gaussian(mean=(0.35, 0.25), cov=0.1)),
            "ring": (ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0), EllipseRing()),
        }
    out = []
    for name in ("gaussian", "uniform", "ring"):
        dom, dens = table[name]
        out.append(
            (
                name,
                {
                    "scenario": "paper-fig2" if name == "ring" else "paper-fig1",
                    "domain": dom,
                    "density": dens,
                    "n_agents": N_AGENTS,
                    "initial_positions": "uniform",
                },
            )
        )
    return out


def timed(fn: Callable[[], Any], repeats: int, min_time: float) -> tuple[float, float]:
    """Medians over ``repeats`` of the mean (wall, CPU) seconds of ``fn`` over a loop lasting
    about ``min_time`` wall seconds.

    CPU time is this process's (``time.process_time``): on a shared machine it excludes the
    time spent waiting for a core, so it is the figure to compare with a quiet machine's
    wall clock (single-threaded code only)."""
    fn()
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    k = max(1, int(min_time / one))
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(k):
            fn()
        wall.append((time.perf_counter() - t0) / k)
        cpu.append((time.process_time() - c0) / k)
    return float(np.median(wall)), float(np.median(cpu))


def median_time(fn: Callable[[], Any], repeats: int, min_time: float) -> float:
    """Median CPU seconds of ``fn`` (see :func:`timed`)."""
    return timed(fn, repeats, min_time)[1]


def load_note() -> str:
    """The machine's load average and core count, for the table headers."""
    try:
        la = os.getloadavg()
        return f"load average {la[0]:.1f} on {os.cpu_count()} cores"
    except OSError:  # pragma: no cover
        return f"{os.cpu_count()} cores"


def measure_batched(
    kwargs: dict[str, Any], B: int, repeats: int = 5, min_time: float = 0.2, sb3: bool = True,
    threads: bool = False,
) -> dict[str, float]:  # fmt: skip
    """CPU seconds per step of the vector env (one thread), its geometry floor and
    (optionally) the SB3 VecEnv over it, for B envs (see :func:`timed`); with ``threads``
    also the wall seconds per step of the threaded env ("threaded") and its floor."""
    from coverage_env.geometry.batched import batched_partition
    from coverage_env.vector import VectorCoverageEnv
    from coverage_env.wrappers.sb3_vector import BatchedSharedPolicyVecEnv

    if threads:
        tv = VectorCoverageEnv(B, parallel=True, **kwargs)
        tv.reset(seed=0)
        n = tv.num_agents
        tacts = np.random.default_rng(0).uniform(-1, 1, size=(8, B, n, 2))
        tit = iter(range(10**12))
        threaded = timed(lambda: tv.step(tacts[next(tit) % 8]), repeats, min_time)[0]
        c = tv.config
        tpos, tt = tv.positions, tv.time
        threaded_floor = timed(
            lambda: batched_partition(
                tpos, c.domain, c.density, tt, subdivisions=c.subdivisions, parallel=True
            ),
            repeats,
            min_time,
        )[0]
    venv = VectorCoverageEnv(B, parallel=False, **kwargs)
    venv.reset(seed=0)
    n = venv.num_agents
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, size=(8, B, n, 2))
    it = iter(range(10**12))

    def step() -> None:
        venv.step(acts[next(it) % 8])

    for _ in range(5):
        step()
    out = {"step": median_time(step, repeats, min_time)}
    cfg = venv.config
    pos = venv.positions
    t = venv.time
    out["floor"] = median_time(
        lambda: batched_partition(
            pos, cfg.domain, cfg.density, t, subdivisions=cfg.subdivisions, parallel=False
        ),
        repeats,
        min_time,
    )
    if threads:
        out["threaded"], out["threaded_floor"] = threaded, threaded_floor
    if sb3:
        vec = BatchedSharedPolicyVecEnv(venv)
        vec.seed(0)
        vec.reset()
        flat = acts.reshape(8, B * n, 2).astype(np.float32)

        def sb3_step() -> None:
            vec.step_async(flat[next(it) % 8])
            vec.step_wait()

        out["sb3"] = median_time(sb3_step, repeats, min_time)
    out["agents"] = float(B * n)
    return out


def measure_parallel(kwargs: dict[str, Any], steps: int = 300, repeats: int = 5) -> float:
    """CPU seconds per step of the PettingZoo parallel env (``benchmarks.env``'s loop)."""
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(**kwargs)
    rng = np.random.default_rng(0)
    try:
        from benchmarks.env import _time_parallel

        _time_parallel(env, 20, rng)
        cpu = []
        for _ in range(repeats):
            c0 = time.process_time()
            _time_parallel(env, steps, rng)  # its own wall-clock result is not used here
            cpu.append((time.process_time() - c0) / steps)
        return float(np.median(cpu))
    except ImportError:  # pragma: no cover - the env benchmark is optional
        env.reset(seed=0)
        names = env.possible_agents
        a = rng.uniform(-1, 1, size=(len(names), 2))
        return median_time(lambda: env.step(dict(zip(names, a))), repeats, 0.2)


def table(batches=BATCHES, repeats: int = 5, min_time: float = 0.2) -> list[dict[str, Any]]:
    """Rows of the batched-env table (and print it)."""
    import numba

    from coverage_env import geometry

    geometry.warmup()
    head = (
        f"{'density':9s} {'B':>4s} {'1 thread':>10s} {'us/agent':>9s} {'floor':>10s} "
        f"{'of floor':>8s} {'threads':>10s} {'floor':>10s} {'SB3 VecEnv':>11s} "
        f"{'parallel env':>12s}"
    )
    print(
        f"VectorCoverageEnv, n = {N_AGENTS}, random actions, agent-steps/s: 1 thread per CPU "
        f"second, {numba.config.NUMBA_NUM_THREADS} threads per wall second ({load_note()})"
    )
    print(head)
    print("-" * len(head))
    rows = []
    for name, kw in cases():
        par = measure_parallel(kw, repeats=repeats)
        for B in batches:
            m = measure_batched(kw, B, repeats, min_time, threads=True)
            rate = m["agents"] / m["step"]
            floor = m["agents"] / m["floor"]
            trate = m["agents"] / m["threaded"]
            tfloor = m["agents"] / m["threaded_floor"]
            sb3 = m["agents"] / m["sb3"]
            prate = N_AGENTS / par
            print(
                f"{name:9s} {B:4d} {rate:10.3e} {1e6 / rate:9.2f} {floor:10.3e} "
                f"{rate / floor:8.0%} {trate:10.3e} {tfloor:10.3e} {sb3:11.3e} "
                f"{prate if B == 1 else float('nan'):12.3e}"
            )
            rows.append({"density": name, "B": B, "rate": rate, "floor": floor, "sb3": sb3,
                         "threaded": trate, "threaded_floor": tfloor,
                         "parallel": prate})  # fmt: skip
    return rows


TEAM_CASES: dict[str, dict[str, Any]] = {
    "fixed team": {},
    "scheduled": {
        "arrival_schedule": {20: [12, 13], 60: [14, 15]},
        "failure_schedule": {100: [0, 1], 150: [2]},
    },
    "failure_prob": {"arrival_schedule": {20: [12, 13], 60: [14, 15]}, "failure_prob": 0.002},
}


def measure_teams(
    kwargs: dict[str, Any], B: int, steps: int = 400, repeats: int = 3
) -> dict[str, float]:
    """CPU seconds per step and per agent-step (live agents, summed over the steps) of the
    vector env (one thread) under random actions over ``steps`` steps with auto-resets,
    the median over ``repeats`` runs; and the mean number of team-size groups per step."""
    from coverage_env.vector import VectorCoverageEnv

    venv = VectorCoverageEnv(B, parallel=False, **kwargs)
    n = venv.num_agents
    acts = np.random.default_rng(0).uniform(-1, 1, size=(8, B, n, 2))
    per_step, per_agent, groups = [], [], []
    for _ in range(repeats):
        venv.reset(seed=0)
        agents, g = 0, 0
        c0 = time.process_time()
        for i in range(steps):
            agents += int(venv.alive.sum())
            venv.step(acts[i % 8])
            gs = getattr(venv._core, "groups", None)
            if gs is not None:
                g += len({id(x) for x in gs if x is not None})
        dt = time.process_time() - c0
        per_step.append(dt / steps)
        per_agent.append(dt / agents)
        groups.append(g / steps)
    return {
        "step": float(np.median(per_step)),
        "agent_step": float(np.median(per_agent)),
        "groups": float(np.median(groups)),
    }


def teams_table(B: int = 16, steps: int = 400, repeats: int = 3) -> list[dict[str, Any]]:
    """Changing teams (failures, arrivals) beside a fixed team in one run: the vector env
    at B envs of n = 16 possible agents on the Figure-1 Gaussian (12 at reset when agents
    arrive), CPU time per step and per agent-step, and the ratio to the fixed team's time
    per agent-step (the goal: at most 1.3). Rows are measured interleaved, round by
    round."""
    from coverage_env import geometry

    geometry.warmup()
    base = dict(cases()[0][1], max_cycles=200)
    print(
        f"VectorCoverageEnv B = {B}, n = {N_AGENTS} possible agents, Figure-1 Gaussian, one "
        f"thread, {steps} steps with auto-resets, CPU time ({load_note()})"
    )
    head = (
        f"{'team':14s} {'ms/step':>8s} {'us/agent-step':>14s} {'groups/step':>12s} {'x fixed':>8s}"
    )
    print(head)
    print("-" * len(head))
    runs: dict[str, list[dict[str, float]]] = {k: [] for k in TEAM_CASES}
    for _ in range(repeats):
        for name, extra in TEAM_CASES.items():
            runs[name].append(measure_teams({**base, **extra}, B, steps, 1))
    rows = []
    fixed = float(np.median([r["agent_step"] for r in runs["fixed team"]]))
    for name, rs in runs.items():
        row = {k: float(np.median([r[k] for r in rs])) for k in rs[0]}
        row["ratio"] = row["agent_step"] / fixed
        print(
            f"{name:14s} {row['step'] * 1e3:8.3f} {row['agent_step'] * 1e6:14.2f} "
            f"{row['groups']:12.2f} {row['ratio']:8.2f}"
        )
        rows.append({"team": name, **row})
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.vector", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--batches", type=int, nargs="+", default=list(BATCHES))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--min-time", type=float, default=0.2, help="seconds per timed loop")
    ap.add_argument(
        "--teams",
        action="store_true",
        help="changing teams (failures, arrivals) beside a fixed team at B = 16 instead",
    )
    args = ap.parse_args(argv)
    if args.teams:
        teams_table(repeats=args.repeats)
        return
    table(tuple(args.batches), args.repeats, args.min_time)


if __name__ == "__main__":
    main()
