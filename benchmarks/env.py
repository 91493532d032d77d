"""Time ``env.step`` of the coverage env with random actions.

Run ``python -m benchmarks.env`` (``--scenario``, ``--steps``, ``--n`` to change the case).
Prints a table of CPU microseconds per step (median of interleaved repeats; CPU time of this
process, so other jobs on the machine inflate it less than wall time) for n = 8, 16, 32 on
``paper-fig1``, split into the array core (dynamics + partition + observations + rewards,
the same core functions the env's step calls; the partition alone is shown too) and the
PettingZoo dict overhead, plus the step with ``info_level="minimal"`` and the AEC and
centralized envs for reference. The action dicts are built before the clock starts (they are
the caller's cost, a few us at n = 16). The target is <= 100 us per parallel step at
n = 16.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

# CPU time of this process: robust to other jobs sharing the machine (wall time is not)
_clock = time.process_time


def _time_parallel(env, steps: int, rng: np.random.Generator) -> float:
    env.reset(seed=0)
    acts = rng.uniform(-1, 1, size=(steps, len(env.possible_agents), 2)).astype(np.float32)
    names = env.possible_agents
    dicts = [dict(zip(names, a)) for a in acts]
    t0 = _clock()
    for d in dicts:
        if not env.agents:
            env.reset()
        env.step(d)
    return (_clock() - t0) / steps * 1e6


def _time_core(env, steps: int, rng: np.random.Generator) -> float:
    from coverage_env.envs import core

    env.reset(seed=0)
    cfg = env.config
    state = env._state
    acts = rng.uniform(-1, 1, size=(steps, state.positions.shape[0], 2))
    prev = None
    t0 = _clock()
    for k in range(steps):
        state, _ = core.advance_checked(cfg, state, acts[k])
        part = core.evaluate(cfg, state.positions, k * cfg.dt)
        total = float(part.mass.sum())
        core.observe(cfg, state, part, None, k * cfg.dt, total_mass=total)
        core.reward_values(cfg, part, prev, total_mass=total)
        prev = part.cost
    return (_clock() - t0) / steps * 1e6


def _time_geometry(env, steps: int, rng: np.random.Generator) -> float:
    from coverage_env.envs import core

    env.reset(seed=0)
    cfg = env.config
    pts = env.positions
    n = pts.shape[0]
    t0 = _clock()
    for k in range(steps):
        core.evaluate(cfg, pts, k * cfg.dt)
        if k % 8 == 7:  # fresh, clustered-ish configurations like those of the rollout
            pts = cfg.domain.project(pts + rng.normal(0.0, 0.02, (n, 2)))
    return (_clock() - t0) / steps * 1e6


def _time_aec(mod, n: int, scenario: str, steps: int) -> float:
    env = mod.env(scenario=scenario, n_agents=n, max_cycles=10**9)
    env.reset(seed=0)
    count = 0
    t0 = _clock()
    for agent in env.agent_iter(steps * n):
        env.step(env.action_space(agent).sample())
        count += 1
    return (_clock() - t0) / (count / n) * 1e6


def _time_centralized(n: int, scenario: str, steps: int) -> float:
    from coverage_env.centralized import CoverageCentralizedEnv

    env = CoverageCentralizedEnv(scenario=scenario, n_agents=n, max_cycles=10**9)
    env.reset(seed=0)
    a = env.action_space.sample()
    t0 = _clock()
    for _ in range(steps):
        env.step(a)
    return (_clock() - t0) / steps * 1e6


def _time_render(scenario: str, frames: int) -> float:
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(scenario=scenario, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(10):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    env.render()  # builds the renderer and the static heatmap
    t0 = _clock()
    for _ in range(frames):
        env.render()
    return (_clock() - t0) / frames * 1e3


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.env", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--scenario", default="paper-fig1")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--n", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--render", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args(argv)

    from coverage_env import geometry, voronoi_coverage_v0

    geometry.warmup()
    rng = np.random.default_rng(0)
    print(
        f"env.step, scenario={args.scenario}, random actions, median of {args.repeats} x "
        f"{args.steps} steps (CPU us per step)"
    )
    head = (
        "n",
        "parallel step",
        "array core",
        "of which partition",
        "dict overhead",
        "minimal infos",
        "AEC (per cycle)",
        "centralized",
    )
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for n in args.n:
        env = voronoi_coverage_v0.parallel_env(scenario=args.scenario, n_agents=n, max_cycles=10**9)
        slim = voronoi_coverage_v0.parallel_env(
            scenario=args.scenario, n_agents=n, max_cycles=10**9, info_level="minimal"
        )
        _time_parallel(env, 50, rng)  # warm caches
        _time_parallel(slim, 50, rng)
        # the four cases take turns, so a change in the machine's load hits them alike
        times: dict[str, list[float]] = {"par": [], "mini": [], "core": [], "geo": []}
        for _ in range(args.repeats):
            times["par"].append(_time_parallel(env, args.steps, rng))
            times["mini"].append(_time_parallel(slim, args.steps, rng))
            times["core"].append(_time_core(env, args.steps, rng))
            times["geo"].append(_time_geometry(env, args.steps, rng))
        par, mini, cor, geo = (float(np.median(times[k])) for k in ("par", "mini", "core", "geo"))
        short = max(50, args.steps // 4)
        aec = np.median([_time_aec(voronoi_coverage_v0, n, args.scenario, short) for _ in range(3)])
        cen = np.median([_time_centralized(n, args.scenario, short) for _ in range(3)])
        print(
            f"| {n} | {par:.1f} | {cor:.1f} | {geo:.1f} | {par - cor:.1f} | {mini:.1f} "
            f"| {aec:.1f} | {cen:.1f} |"
        )
    if args.render:
        print("\nrender_mode='rgb_array', 512 x 512, trails of 30 steps (CPU ms per frame)")
        print("| scenario | ms/frame |\n|---|---|")
        for sc in ("paper-fig1", "moving-target"):
            print(f"| {sc} | {np.median([_time_render(sc, 100) for _ in range(3)]):.2f} |")


if __name__ == "__main__":
    main()
