"""The PettingZoo parallel step of the coverage env beside MPE2's ``simple_spread``.

Run ``python -m benchmarks.mpe`` (``--rounds``, ``--steps``). Each round times ``steps``
parallel steps of ``voronoi_coverage_v0`` (n = 16, ``paper-fig1``, the default fixed-shape
infos, random actions) and then as many steps of MPE2's ``simple_spread_v3`` (N = 8, its
default discrete actions, random; ``simple_spread_v4`` where mpe2 >= 1.2 names it so), both
through ``parallel_env(...).step(dict)`` with the action dicts built before the clock starts
and a reset (outside the clock) when an episode ends. The rounds interleave the two envs so that a change in the machine's load reaches
both; the table gives every round's CPU time per step (``time.process_time``) and their
ratio, then the median ratio. The goal is a ratio <= 1/16. Without the ``mpe2`` package the
script says so and times the coverage env alone.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

GOAL = 1.0 / 16.0


def _stepper(env: Any, actions: list[dict[str, Any]]) -> Callable[[], float]:
    """A function that runs ``len(actions)`` steps of ``env`` and returns the CPU seconds
    per step (resets, when an episode ends, are not timed)."""

    def run() -> float:
        total = 0.0
        t0 = time.process_time()
        for d in actions:
            if not env.agents:
                total += time.process_time() - t0
                env.reset()
                t0 = time.process_time()
            env.step(d)
        total += time.process_time() - t0
        return total / len(actions)

    return run


def coverage_case(steps: int, seed: int = 0) -> Callable[[], float]:
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(scenario="paper-fig1", n_agents=16, max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-1, 1, size=(steps, 16, 2)).astype(np.float32)
    return _stepper(env, [dict(zip(env.possible_agents, a)) for a in acts])


def mpe_case(steps: int, seed: int = 0) -> Callable[[], float] | None:
    try:
        from mpe2 import simple_spread_v3 as spread
    except ImportError:  # mpe2 >= 1.2 names it simple_spread_v4
        try:
            from mpe2 import simple_spread_v4 as spread  # type: ignore[no-redef]
        except ImportError:
            return None
    env = spread.parallel_env(N=8, max_cycles=25)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n_act = int(env.action_space(env.possible_agents[0]).n)
    acts = rng.integers(0, n_act, size=(steps, 8))
    return _stepper(env, [dict(zip(env.possible_agents, a.tolist())) for a in acts])


def rounds(n_rounds: int = 7, steps: int = 2000) -> list[tuple[float, float | None]]:
    """(coverage seconds per step, MPE2 seconds per step or None) for every round."""
    cov = coverage_case(steps)
    mpe = mpe_case(steps)
    cov()  # warm-up: compiled kernels loaded, caches filled
    if mpe is not None:
        mpe()
    out: list[tuple[float, float | None]] = []
    for _ in range(n_rounds):
        c = cov()
        m = None if mpe is None else mpe()
        out.append((c, m))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.mpe", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds (default: 7)")
    ap.add_argument("--steps", type=int, default=2000, help="steps per round (default: 2000)")
    args = ap.parse_args(argv)
    res = rounds(args.rounds, args.steps)
    print("round  coverage n=16 (us/step)  simple_spread N=8 (us/step)  ratio")
    ratios = []
    for k, (c, m) in enumerate(res):
        if m is None:
            print(f"{k:5d}  {c * 1e6:23.1f}  {'n/a (mpe2 not installed)':>27}")
            continue
        ratios.append(c / m)
        print(f"{k:5d}  {c * 1e6:23.1f}  {m * 1e6:27.1f}  {c / m:.4f}")
    if ratios:
        med = float(np.median(ratios))
        verdict = "met" if med <= GOAL else "not met"
        print(
            f"median ratio {med:.4f} (rounds {min(ratios):.4f}-{max(ratios):.4f}); "
            f"goal <= {GOAL:.4f}: {verdict}"
        )
    else:
        print("mpe2 is not installed (pip install mpe2): no ratio")


if __name__ == "__main__":
    main()
