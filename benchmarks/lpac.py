"""Time the partial-knowledge task: ``lpac`` (32 agents, 32 features, maps updated every
step) with each of its three baselines acting, beside CoverageControl 1.3.1's own figures
measured on this kind of machine (DESIGN.md: 14-22, 14-16 and 20-45 ms per step).

``python -m benchmarks.lpac [--steps 200] [--scenario lpac]`` prints, per baseline, the
wall milliseconds per step of the controller alone, of ``env.step`` alone and of both
(median over 3 repeats of ``--steps`` steps, after a warm-up episode), and the target of
the partial-knowledge issue (1/10 of CoverageControl: <= 1.5 ms for the centralized and
<= 3.5 ms for the decentralized baseline). ``--maps`` instead times ``env.step`` with and
without the egocentric maps (``observation="maps_flat"``), in the parallel env and per env in
a vector env of 8.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

PEER = {  # CoverageControl 1.3.1, controller + step, ms (DESIGN.md)
    "clairvoyant": "14-22",
    "centralized_cvt": "14-16",
    "decentralized_cvt": "20-45",
}
TARGET = {"centralized_cvt": 1.5, "decentralized_cvt": 3.5}


def measure(name: str, scenario: str, steps: int, **env_kwargs: object) -> tuple[float, float]:
    from baselines import make_controller
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(
        scenario=scenario,
        max_cycles=steps + 1,
        **env_kwargs,  # type: ignore[arg-type]
    )
    t_ctrl, t_step, _ = timed_episode(env, make_controller(name), steps, seed=0)
    return t_ctrl, t_step


def timed_episode(
    env: Any, ctrl: Any, steps: int, *, seed: int = 0, options: dict[str, Any] | None = None
) -> tuple[float, float, list[float]]:
    """Reset ``env`` (``seed``, ``options``), bind ``ctrl`` and run ``steps`` steps (fewer if
    the episode ends): wall ms per step of ``ctrl.act`` and of ``env.step``, and H_V after
    the reset and after each step (the infos' ``cost``)."""
    ctrl.reset(seed)
    _, infos = env.reset(seed=seed, options=options)
    ctrl.bind(env)
    cost = [float(next(iter(infos.values()))["cost"])]
    t_ctrl = t_step = 0.0
    done = 0
    for _ in range(steps):
        if not env.agents:
            break
        t0 = time.perf_counter()
        act = ctrl.act(env.agent_views())
        t1 = time.perf_counter()
        _, _, _, _, infos = env.step(act)
        t2 = time.perf_counter()
        t_ctrl += t1 - t0
        t_step += t2 - t1
        done += 1
        cost.append(float(next(iter(infos.values()))["cost"]))
    n = max(done, 1)
    return t_ctrl / n * 1e3, t_step / n * 1e3, cost


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.lpac", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--scenario", default="lpac")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--maps",
        action="store_true",
        help="time env.step with and without the egocentric maps (observation='maps_flat')",
    )
    a = ap.parse_args(argv)
    if a.maps:
        maps_table(a.scenario, a.steps, a.repeats)
        return
    for name in PEER:  # warm-up: compile or load every kernel
        measure(name, a.scenario, 5)
    print(f"{a.scenario}: ms per step (median of {a.repeats} x {a.steps} steps)")
    print("| baseline | controller | env.step | both | CoverageControl | target |")
    print("|---|---|---|---|---|---|")
    for name in PEER:
        runs = [measure(name, a.scenario, a.steps) for _ in range(a.repeats)]
        c = statistics.median(r[0] for r in runs)
        s = statistics.median(r[1] for r in runs)
        tgt = f"<= {TARGET[name]}" if name in TARGET else "-"
        print(f"| {name} | {c:.2f} | {s:.2f} | {c + s:.2f} | {PEER[name]} | {tgt} |")


def measure_vector(scenario: str, steps: int, num_envs: int, observation: str) -> float:
    """ms per env and step of a VectorCoverageEnv of ``num_envs`` envs (random actions)."""
    import numpy as np

    from coverage_env.vector import VectorCoverageEnv

    venv = VectorCoverageEnv(num_envs, scenario=scenario, observation=observation)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, num_envs, venv.num_agents, 2))
    t0 = time.perf_counter()
    for k in range(steps):
        venv.step(acts[k])
    return (time.perf_counter() - t0) / steps / num_envs * 1e3


def maps_table(scenario: str, steps: int, repeats: int) -> None:
    """env.step with ``observation="flat"`` and ``"maps_flat"`` side by side (runs
    alternated), the centralized baseline acting, and the vector env of 8 envs."""
    modes = ("flat", "maps_flat")
    for obs in modes:  # warm-up
        measure("centralized_cvt", scenario, 5, observation=obs)
        measure_vector(scenario, 3, 2, obs)
    one: dict[str, list[float]] = {m: [] for m in modes}
    vec: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(repeats):
        for obs in modes:
            one[obs].append(measure("centralized_cvt", scenario, steps, observation=obs)[1])
            vec[obs].append(measure_vector(scenario, max(steps // 4, 10), 8, obs))
    print(f"{scenario}: ms per env.step, centralized_cvt acting (median of {repeats} x {steps})")
    print("| observation | parallel env (B = 1) | vector env, per env (B = 8) |")
    print("|---|---|---|")
    for obs in modes:
        print(f"| {obs} | {statistics.median(one[obs]):.2f} | {statistics.median(vec[obs]):.2f} |")


if __name__ == "__main__":
    main()
