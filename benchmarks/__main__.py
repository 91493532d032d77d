"""The benchmark suite: ``python -m benchmarks`` (about 2 minutes; ``--quick``: under 1).

Prints one table: the geometry engine, ``env.step`` through the PettingZoo parallel API, the
batched env, rendering, PPO training throughput end to end and the partial-knowledge
baselines, each beside its floor or reference measured in the same run:

============== ============================================= ===============================
section        measured                                      floor / reference
============== ============================================= ===============================
geometry       ``geometry.partition`` (n = 16 Gaussian,       qhull Delaunay of the same
               n = 1024 uniform)                              points (triangulation only)
env.step       parallel API step, n = 16 ``paper-fig1``       the array core alone (dynamics,
                                                              partition, observations,
                                                              rewards: what a batched env
                                                              pays), ``benchmarks.env``
batched env    ``VectorCoverageEnv`` agent-steps/s, n = 16    ``batched_partition`` alone on
                                                              the same B n agents
scale          env step, n = 1024 uniform (parallel env and    qhull Delaunay (n = 1024)
               ``VectorCoverageEnv`` with B = 1)
rendering      ``render()`` rgb_array frame, 512 x 512        an empty pygame frame (fill,
                                                              blit, copy out)
PPO            SB3 PPO agent-steps/s end to end through       the same VecEnv stepped with
               ``BatchedSharedPolicyVecEnv`` (and, without    random actions (no learning);
               ``--quick``, the dict-based                    the batched VecEnv's PPO run
               ``SharedPolicyVecEnv``)
lpac           each knowledge baseline + ``env.step`` on      CoverageControl 1.3.1's
               ``lpac`` (32 agents), wall time (goals: 1/10   ClairvoyantCVT, CentralizedCVT,
               of DecentralizedCVT's, 1/20 of                 DecentralizedCVT, interleaved
               ClairvoyantCVT's)                              rounds (where coverage_control
                                                              is installed; else the row says
                                                              so)
============== ============================================= ===============================

Times are this process's CPU time (``time.process_time``; on a shared machine it leaves out
the time spent waiting for a core), medians of repeats, except the threaded batched-env rows
(``VectorCoverageEnv(parallel=True)``) and the CoverageControl rows (its controllers run on
OpenMP threads), which are wall time; torch runs on one thread so that
CPU time is also the PPO figure. The sections have their own scripts with larger tables:
``benchmarks.geometry``, ``benchmarks.env``, ``benchmarks.vector``, ``benchmarks.scale``,
``benchmarks.memory``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from benchmarks.vector import cases, load_note, measure_batched, timed


def _fmt_time(sec: float) -> str:
    if sec < 1e-3:
        return f"{sec * 1e6:.1f} us"
    if sec < 1.0:
        return f"{sec * 1e3:.2f} ms"
    return f"{sec:.2f} s"


class Table:
    """Rows of (section, case, measured, floor/reference, ratio) printed at the end."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, str, str, str, str]] = []

    def add(self, section: str, case: str, value: str, ref: str, ratio: str) -> None:
        self.rows.append((section, case, value, ref, ratio))
        print(f"  done: {section} / {case}: {value} (ref {ref})", flush=True)

    def print(self) -> None:
        head = ("section", "case", "measured", "floor / reference (same run)", "ratio")
        w = [max(len(h), *(len(r[k]) for r in self.rows)) for k, h in enumerate(head)]
        line = "| " + " | ".join(h.ljust(w[k]) for k, h in enumerate(head)) + " |"
        print(line)
        print("|" + "|".join("-" * (x + 2) for x in w) + "|")
        for r in self.rows:
            print("| " + " | ".join(c.ljust(w[k]) for k, c in enumerate(r)) + " |")


def geometry_rows(tab: Table, quick: bool) -> None:
    from scipy.spatial import Delaunay

    from coverage_env.geometry import partition

    try:
        from benchmarks.geometry import scenarios

        table = {name: (dom, dens) for name, dom, dens in scenarios()}
    except ImportError:  # pragma: no cover
        table = {}
        for name, kw in cases():
            table[name] = (kw["domain"], kw["density"])
    rng = np.random.default_rng(0)
    reps = 3 if quick else 5
    for name, n in (("gaussian", 16), ("uniform", 1024)):
        dom, dens = table[name]
        p = dom.sample_uniform(rng, n)

        def geo(p: np.ndarray = p, q: Any = dom, f: Any = dens) -> Any:
            return partition(p, q, f)

        def tri(p: np.ndarray = p) -> Any:
            return Delaunay(p)

        _, t = timed(geo, reps, 0.1)
        _, d = timed(tri, reps, 0.1)
        tab.add("geometry", f"partition n={n} {name}", _fmt_time(t),
                f"Delaunay {_fmt_time(d)}", f"{t / d:.1f}x")  # fmt: skip


def env_rows(tab: Table, quick: bool) -> None:
    from coverage_env import voronoi_coverage_v0

    steps = 300 if quick else 2000
    env = voronoi_coverage_v0.parallel_env(scenario="paper-fig1", n_agents=16, max_cycles=10**9)
    rng = np.random.default_rng(0)
    try:
        from benchmarks.env import _time_core, _time_parallel
    except ImportError:  # pragma: no cover
        tab.add("env.step", "parallel n=16 paper-fig1", "n/a", "benchmarks.env missing", "")
        return

    def cpu(fn: Any) -> float:
        fn(env, 20, rng)
        out = []
        for _ in range(3):
            c0 = time.process_time()
            fn(env, steps, rng)
            out.append((time.process_time() - c0) / steps)
        return float(np.median(out))

    par, core = cpu(_time_parallel), cpu(_time_core)
    tab.add("env.step", "parallel API, n=16 paper-fig1", _fmt_time(par),
            f"array core {_fmt_time(core)}", f"{par / core:.2f}x")  # fmt: skip


def batched_rows(tab: Table, quick: bool) -> None:
    want = {"gaussian": (64,) if quick else (16, 64, 256), "uniform": () if quick else (64, 256),
            "ring": () if quick else (16,)}  # fmt: skip
    for name, kw in cases():
        for B in want[name]:
            reps, span = (3, 0.1) if quick else (5, 0.4)
            threads = B >= 64 and name != "ring"
            m = measure_batched(kw, B, repeats=reps, min_time=span, sb3=False, threads=threads)
            rate, floor = m["agents"] / m["step"], m["agents"] / m["floor"]
            tab.add("batched env", f"B={B} n=16 {name}, 1 thread", f"{rate:.3g} agent-steps/s",
                    f"geometry {floor:.3g} agent-steps/s", f"{rate / floor:.0%} of floor")  # fmt: skip
            if threads:
                import numba

                k = numba.config.NUMBA_NUM_THREADS
                tr, tf = m["agents"] / m["threaded"], m["agents"] / m["threaded_floor"]
                tab.add("batched env", f"B={B} n=16 {name}, {k} threads (wall)",
                        f"{tr:.3g} agent-steps/s", f"geometry {tf:.3g} agent-steps/s",
                        f"{tr / tf:.0%} of floor")  # fmt: skip


def scale_rows(tab: Table, quick: bool) -> None:
    from benchmarks.scale import measure

    for n in (1024,) if quick else (64, 1024):
        r = measure(n, repeats=3)
        ref = f"Delaunay {_fmt_time(r['delaunay'])}"
        for key, what in (("parallel", "parallel env"), ("vector", "VectorCoverageEnv B=1")):
            tab.add("scale", f"env step n={n} uniform, {what}", _fmt_time(r[key]), ref,
                    f"{r[key] / r['delaunay']:.1f}x")  # fmt: skip


def render_rows(tab: Table, quick: bool) -> None:
    try:
        import pygame  # noqa: F401
    except ImportError:
        tab.add("rendering", "rgb_array 512x512", "n/a", "pygame-ce not installed", "")
        return
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(
        scenario="paper-fig1", render_mode="rgb_array", render_size=512
    )
    env.reset(seed=0)
    for _ in range(10):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    _, frame = timed(env.render, 3, 0.2)
    pg = env._renderer.pygame if env._renderer is not None else None
    if pg is None:  # pragma: no cover
        tab.add("rendering", "rgb_array 512x512", _fmt_time(frame), "n/a", "")
        return
    canvas = pg.Surface((512, 512))
    layer = pg.Surface((512, 512))

    def empty() -> np.ndarray:
        canvas.fill((255, 255, 255))
        canvas.blit(layer, (0, 0))
        return np.frombuffer(pg.image.tobytes(canvas, "RGB"), dtype=np.uint8).copy()

    _, floor = timed(empty, 3, 0.2)
    env.close()
    tab.add("rendering", "rgb_array frame 512x512, n=16", _fmt_time(frame),
            f"empty frame {_fmt_time(floor)}", f"{frame / floor:.1f}x")  # fmt: skip


def _ppo_rate(vec: Any, rollouts: int, n_steps: int = 32) -> tuple[float, float]:
    """(CPU, wall) agent-steps per second of a short SB3 PPO run on ``vec``."""
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=1024, n_epochs=5, seed=0,
                device="cpu")  # fmt: skip
    model.learn(total_timesteps=n_steps * vec.num_envs)  # warm-up rollout and update
    total = rollouts * n_steps * vec.num_envs
    c0, w0 = time.process_time(), time.perf_counter()
    model.learn(total_timesteps=total, reset_num_timesteps=False)
    return total / (time.process_time() - c0), total / (time.perf_counter() - w0)


def ppo_rows(tab: Table, quick: bool) -> None:
    import torch

    from coverage_env import voronoi_coverage_v0
    from coverage_env.wrappers.sb3 import SharedPolicyVecEnv
    from coverage_env.wrappers.sb3_vector import make_vec_env

    torch.set_num_threads(1)
    B = 8
    kw = {"scenario": "paper-fig1", "n_agents": 16, "max_cycles": 100}
    vec = make_vec_env(B, **kw)
    rate, wall = _ppo_rate(vec, 2 if quick else 6)
    vec.seed(0)
    vec.reset()
    acts = np.random.default_rng(0).uniform(-1, 1, size=(4, vec.num_envs, 2)).astype(np.float32)
    it = iter(range(10**12))
    _, step = timed(lambda: vec.step(acts[next(it) % 4]), 3, 0.2)
    env_rate = vec.num_envs / step
    case = f"SB3 PPO, B={B} x n=16 slots, paper-fig1"
    tab.add("PPO", case + ", BatchedSharedPolicyVecEnv", f"{rate:.3g} agent-steps/s",
            f"VecEnv alone {env_rate:.3g} agent-steps/s", f"{rate / env_rate:.0%} of env")  # fmt: skip
    if not quick:
        slow = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**kw)] * B)
        ref, _ = _ppo_rate(slow, 3)
        tab.add("PPO", case + ", SharedPolicyVecEnv (dicts)", f"{ref:.3g} agent-steps/s",
                f"batched VecEnv PPO {rate:.3g} agent-steps/s", f"{ref / rate:.0%}")  # fmt: skip


def coveragecontrol_rows(tab: Table, quick: bool) -> None:
    """The ``lpac`` baselines + step beside CoverageControl 1.3.1's controllers (wall time,
    interleaved rounds on an instance it draws; :func:`benchmarks.coveragecontrol.speed`)."""
    import tempfile
    from pathlib import Path

    from benchmarks import coveragecontrol as cc

    core, note = cc.load_coveragecontrol()
    if core is None:
        tab.add("lpac", "lpac, 32 agents, side by side", "n/a",
                f"{note} (python -m benchmarks.coveragecontrol says how to install it)", "")  # fmt: skip
        return
    steps, rounds = (50, 3) if quick else (100, 5)
    with tempfile.TemporaryDirectory() as d, cc.quiet_stdout():
        params = cc.cc_parameters(core, Path(d), steps)
        pairs = cc.draw_instances(core, params, Path(d) / "instances", 1)
        rows = cc.speed(core, params, pairs, steps, rounds)
    for r in rows:
        goal = cc.SPEED_GOAL.get(r.ours)
        tab.add("lpac", f"lpac 32 agents, {r.ours} + step (wall)",
                f"{r.ours_ms:.2f} ms", f"{r.cc} {r.cc_ms:.1f} ms",
                f"{r.ratio:.1f}x faster" + ("" if goal is None else f" (goal {goal:.0f}x)"))  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true", help="fewer cases and repeats (~1 minute)")
    args = ap.parse_args(argv)
    from coverage_env import geometry

    t0 = time.perf_counter()
    print(f"coverage-env benchmarks ({load_note()} at start)", flush=True)
    geometry.warmup()
    tab = Table()
    sections = (geometry_rows, env_rows, batched_rows, scale_rows, render_rows, ppo_rows,
                coveragecontrol_rows)  # fmt: skip
    for section in sections:
        section(tab, args.quick)
    print()
    print(
        f"coverage-env benchmarks{' (--quick)' if args.quick else ''}: CPU time of this "
        f"process, medians; {load_note()} at end; {time.perf_counter() - t0:.0f} s wall"
    )
    tab.print()


if __name__ == "__main__":
    main()
