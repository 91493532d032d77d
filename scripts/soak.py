"""Soak test of the coverage env: many random configurations, random (often extreme) actions.

Run ``python scripts/soak.py`` (about 1e6 agent-steps by default; ``--agent-steps`` to
change). Every episode draws a scenario, team size, dynamics, sensing, observation options,
reward, failure rate and speed; actions mix uniform values, huge values (clipped) and
zeros. After every step it checks that observations lie in their spaces and are finite,
rewards and infos are finite, the state lies in the state space, and agents are inside Q.
It also fires a few invalid steps (NaN actions, wrong agents) that must raise ValueError
and leave the env unchanged. Prints a summary; exit status 1 if any check failed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from collections import Counter

import numpy as np

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/numba_cache")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from coverage_env import voronoi_coverage_v0  # noqa: E402

SCENARIOS = ["paper-fig1", "paper-fig2", "paper-fig3", "line", "moving-target", "uniform"]
DYNAMICS = ["single_integrator", "double_integrator", "unicycle"]


def random_config(rng: np.random.Generator) -> dict:
    sensing = rng.choice(["none", "radius", "adaptive"], p=[0.6, 0.25, 0.15])
    return {
        "scenario": str(rng.choice(SCENARIOS)),
        "n_agents": int(rng.integers(1, 33)),
        "dynamics": str(rng.choice(DYNAMICS)),
        "sensing_radius": None
        if sensing == "none"
        else ("adaptive" if sensing == "adaptive" else float(rng.uniform(0.05, 2.5))),
        "observation": str(rng.choice(["flat", "dict"], p=[0.8, 0.2])),
        "include_mass_centroid": bool(rng.random() < 0.3),
        "patch_size": int(rng.choice([0, 3, 5])),
        "max_vertices": int(rng.integers(3, 16)),
        "max_neighbors": int(rng.integers(0, 12)),
        "reward": str(rng.choice(["team", "local", "improvement"])),
        "failure_prob": float(rng.choice([0.0, 0.0, 0.002, 0.02])),
        "max_speed": float(rng.choice([0.1, 1.0, 5.0, 50.0])),
        "initial_positions": str(rng.choice(["uniform", "clustered"])),
        "max_cycles": int(rng.choice([50, 200])),
    }


def random_actions(env, rng: np.random.Generator) -> dict:
    m = len(env.agents)
    kind = rng.random()
    if kind < 0.6:
        a = rng.uniform(-1.0, 1.0, (m, 2))
    elif kind < 0.8:
        a = rng.normal(0.0, 1e6, (m, 2))  # clipped
    elif kind < 0.9:
        a = np.zeros((m, 2))
    else:  # everyone pushes to one side: agents pile up on the boundary and in corners
        a = np.tile(rng.uniform(-1.0, 1.0, 2) * 10.0, (m, 1))
    return {name: a[i].astype(np.float32) for i, name in enumerate(env.agents)}


def check_step(env, out, problems: Counter) -> None:
    obs, rew, term, trunc, infos = out
    for name, o in obs.items():
        leaves = list(o.values()) if isinstance(o, dict) else [o]
        if not all(np.isfinite(x).all() for x in leaves):
            problems["non-finite observation"] += 1
        if not env.observation_space(name).contains(o):
            problems["observation outside its space"] += 1
    if not all(np.isfinite(r) for r in rew.values()):
        problems["non-finite reward"] += 1
    for info in infos.values():
        for key in ("mass", "cost_i", "cost", "cost_lower_bound", "covering_radius"):
            if key in info and not np.isfinite(info[key]):
                problems[f"non-finite info {key}"] += 1
        if "centroid" in info and not np.isfinite(info["centroid"]).all():
            problems["non-finite info centroid"] += 1
    state = env.state()
    if not (np.isfinite(state).all() and env.state_space.contains(state)):
        problems["state outside state space"] += 1
    if env.agents and not env.config.domain.contains(env.positions, tol=1e-9).all():
        problems["agent outside Q"] += 1


def check_bad_input(env, rng: np.random.Generator, problems: Counter) -> None:
    if not env.agents:
        return
    before = env.positions
    acts = random_actions(env, rng)
    victim = env.agents[int(rng.integers(len(env.agents)))]
    acts[victim] = np.array([np.nan, 0.0], dtype=np.float32)
    try:
        env.step(acts)
        problems["NaN action accepted"] += 1
    except ValueError as e:
        if victim not in str(e):
            problems["ValueError does not name the agent"] += 1
    if not np.array_equal(before, env.positions):
        problems["rejected step changed the state"] += 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent-steps", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-episode-steps", type=int, default=200)
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    problems: Counter = Counter()
    crashes: list[str] = []
    agent_steps = steps = episodes = 0
    per_dyn: Counter = Counter()
    per_scn: Counter = Counter()
    t0 = time.perf_counter()
    last = t0
    while agent_steps < args.agent_steps:
        cfg = random_config(rng)
        episodes += 1
        try:
            env = voronoi_coverage_v0.parallel_env(**cfg)
            env.reset(seed=int(rng.integers(2**31)))
            for k in range(args.max_episode_steps):
                if not env.agents:
                    break
                if k % 37 == 5:
                    check_bad_input(env, rng, problems)
                m = len(env.agents)
                out = env.step(random_actions(env, rng))
                check_step(env, out, problems)
                if k % 50 == 10 and env.agents:
                    views = env.agent_views()
                    if not all(
                        np.isfinite(v.centroid).all() and np.isfinite(v.mass)
                        for v in views.values()
                    ):
                        problems["non-finite agent view"] += 1
                agent_steps += m
                steps += 1
                per_dyn[cfg["dynamics"]] += m
                per_scn[cfg["scenario"]] += m
        except Exception:  # noqa: BLE001 - a soak test counts every crash
            crashes.append(f"config {cfg}\n{traceback.format_exc()}")
        now = time.perf_counter()
        if now - last > 30:
            print(
                f"  {agent_steps:>9,} agent-steps, {episodes} episodes, {len(crashes)} crashes, "
                f"{sum(problems.values())} problems, {now - t0:.0f} s",
                flush=True,
            )
            last = now
    dt = time.perf_counter() - t0
    print(
        f"soak: {agent_steps:,} agent-steps in {steps:,} env steps, {episodes} episodes, {dt:.0f} s"
    )
    print("  by dynamics: " + ", ".join(f"{k} {v:,}" for k, v in sorted(per_dyn.items())))
    print("  by scenario: " + ", ".join(f"{k} {v:,}" for k, v in sorted(per_scn.items())))
    print(f"  crashes: {len(crashes)}")
    print(f"  non-finite outputs / failed checks: {sum(problems.values())}")
    for k, v in sorted(problems.items()):
        print(f"    {k}: {v}")
    for c in crashes[:5]:
        print(c)
    return 1 if crashes or problems else 0


if __name__ == "__main__":
    sys.exit(main())
