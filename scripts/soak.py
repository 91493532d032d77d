"""Soak test of the coverage env: many random configurations, random (often extreme) actions.

Run ``python scripts/soak.py`` (about 1e6 agent-steps by default; ``--agent-steps`` to
change). Every episode draws a scenario, team size, dynamics, sensing, observation options,
reward, failure rate, failure schedule, arrivals (sometimes in the step in which every agent
present at reset fails) and speed, and on top sensed knowledge (sensor, range, shared maps,
raster, egocentric maps), power weights or a performance ``("power", alpha)``; team events
also run in the vector env. Actions mix uniform values, huge values (clipped) and zeros. After every step it checks that observations lie in their spaces and are finite,
rewards and infos are finite, the state lies in the state space, and agents are inside Q.
It also fires a few invalid steps (NaN actions, wrong agents) that must raise ValueError
and leave the env unchanged.

Hostile inputs beyond the scenarios: domains moved far from the origin and scaled by
1e-5 .. 1e5 (offsets up to 1e5 diameters, lon/lat-sized fields, UTM-sized offsets),
slivers (aspect 1e-6 .. 1e-2), polygons of up to 400 vertices, numpy scalars for every
numeric argument (which must be accepted as the Python numbers they equal), and bad seeds
(bools, floats, strings, negatives: ``ValueError``, env unchanged; numpy integers: the same
episode as the Python int). Every construction, reset and step runs under an alarm: one
that takes longer than ``--hang-seconds`` counts as a hang.

Prints a summary (crashes, hangs, non-finite outputs, failed checks); exit status 1 if any
check failed. ``--budget-seconds`` stops early (a bounded run for the test suite:
``pytest -m slow tests/test_soak.py``). The release check is 1e7 agent-steps::

    python scripts/soak.py --agent-steps 10000000 --hang-seconds 120 --seed 2026

(1e6 agent-steps took 19 minutes on a shared core, so about three hours).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
import traceback
from collections import Counter

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from coverage_env import ConvexPolygon, voronoi_coverage_v0  # noqa: E402
from coverage_env.densities import Gaussian, Uniform  # noqa: E402
from coverage_env.vector import VectorCoverageEnv  # noqa: E402

SCENARIOS = ["paper-fig1", "paper-fig2", "paper-fig3", "line", "moving-target", "uniform"]
DYNAMICS = ["single_integrator", "double_integrator", "unicycle"]


LONLAT = np.array([-122.4194, 37.7749])
BAD_SEEDS = [True, 1.5, "1", -1, np.float64(2.0), [3]]


class Hang(Exception):
    """A call ran past --hang-seconds."""


def _alarm(signum, frame):  # noqa: ARG001 - signal handler signature
    raise Hang()


def _base_polygon(rng: np.random.Generator) -> ConvexPolygon:
    """A random convex polygon of diameter about 2 near the origin."""
    while True:
        k = int(rng.integers(3, 13))
        ang = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
        if k >= 3 and np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) > 0.05:
            radii = rng.uniform(0.7, 1.0)
            try:
                return ConvexPolygon(np.c_[np.cos(ang), radii * np.sin(ang)])
            except ValueError:
                continue


def random_domain(rng: np.random.Generator) -> tuple[str, ConvexPolygon | None]:
    """None (the scenario's own domain) or a hostile one: moved and scaled, a sliver, many
    vertices, a small lon/lat field."""
    kind = str(
        rng.choice(["scenario", "moved", "sliver", "many", "lonlat"], p=[0.4, 0.3, 0.1, 0.1, 0.1])
    )
    if kind == "scenario":
        return kind, None
    if kind == "lonlat":
        return kind, ConvexPolygon(
            ConvexPolygon.paper_fig1().vertices * 10.0 ** rng.uniform(-5, -3) + LONLAT
        )
    s = 10.0 ** rng.uniform(-5.0, 5.0)
    ang = rng.uniform(0.0, 2.0 * np.pi)
    rel = float(rng.choice([0.0, 1.0, 10.0 ** rng.uniform(-1.0, 5.0)]))
    t = rel * s * np.array([np.cos(ang), np.sin(ang)])
    if kind == "moved":
        return kind, ConvexPolygon(_base_polygon(rng).vertices * s + t)
    if kind == "sliver":
        aspect = 10.0 ** rng.uniform(-6.0, -2.0)
        c, d = np.cos(ang), np.sin(ang)
        box = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0 * aspect], [0.0, 2.0 * aspect]])
        return kind, ConvexPolygon(box @ np.array([[c, d], [-d, c]]) * s + t)
    return kind, ConvexPolygon.regular(int(rng.integers(50, 401)), s, center=tuple(t), phase=ang)


def numpy_scalars(cfg: dict, rng: np.random.Generator) -> dict:
    """The same configuration with numpy scalars for its numbers (and bools kept)."""
    out = dict(cfg)
    for key, value in cfg.items():
        if isinstance(value, bool) or value is None:
            continue
        if isinstance(value, int):
            out[key] = rng.choice([np.int64, np.int32, np.uint16])(value)
        elif isinstance(value, float):
            out[key] = (
                rng.choice([np.float64, np.float32])(value) if value != 0 else np.float32(0.0)
            )
    return out


def arrivals(rng: np.random.Generator, n: int) -> dict | None:
    """A quarter of the teams of two or more start short: up to half of the agents join at
    random steps, at positions drawn by the env."""
    if n < 2 or rng.random() >= 0.25:
        return None
    late = rng.choice(n, size=int(rng.integers(1, n // 2 + 1)), replace=False)
    steps = rng.integers(1, 60, size=late.size)
    out: dict[int, list[int]] = {}
    for i, k in zip(late.tolist(), steps.tolist()):
        out.setdefault(int(k), []).append(int(i))
    return out


def failures(rng: np.random.Generator, n: int, arrive: dict | None) -> dict | None:
    """A fifth of the teams get a failure schedule: some agents present at reset fail at
    random steps; one time in four every agent present at reset fails in the very step in
    which an arrival joins (the team is then only the newcomers)."""
    if rng.random() >= 0.2:
        return None
    late = {i for g in (arrive or {}).values() for i in g}
    start = [i for i in range(n) if i not in late]
    if arrive and rng.random() < 0.25:
        return {int(min(arrive)): start}
    pick = rng.choice(start, size=int(rng.integers(1, len(start) + 1)), replace=False)
    out: dict[int, list[int]] = {}
    for i in pick.tolist():
        out.setdefault(int(rng.integers(1, 60)), []).append(int(i))
    return out


def knowledge_options(rng: np.random.Generator, cfg: dict, diameter: float) -> dict:
    """Half of the episodes on a static density sense it (``knowledge="sensed"``): sensor,
    range, shared maps, raster resolution, and a third of them egocentric maps."""
    if rng.random() >= 0.5:
        return {}
    r = None if rng.random() < 0.3 else float(rng.uniform(0.1, 0.6)) * diameter
    out: dict = {
        "knowledge": "sensed",
        "sensor_size": float(rng.choice([1e-6, 0.05, 0.2, 10.0])) * diameter,
        "sensor_shape": str(rng.choice(["square", "disk"])),
        "communication_range": r,
        "share_maps": bool(r is not None and rng.random() < 0.5),
        "map_resolution": int(rng.choice([16, 64, 128])),
        "sensing_radius": None,
    }
    if rng.random() < 0.35:
        out["observation"] = str(rng.choice(["maps", "maps_flat"]))
        out["map_size"] = int(rng.choice([4, 8, 16]))
        if rng.random() < 0.3:
            out["map_window"] = float(10.0 ** rng.uniform(-1.0, 2.0)) * diameter
    return out


def weights_and_performance(rng: np.random.Generator, cfg: dict, diameter: float) -> dict:
    """A fifth of the episodes use power weights (exact cells, f = d^2), another fifth a
    performance ``("power", alpha)``."""
    u = rng.random()
    exact = cfg.get("sensing_radius") is None and cfg.get("communication_range") is None
    if u < 0.2 and exact:
        w = rng.uniform(-0.05, 0.05, cfg["n_agents"]) * diameter**2
        return {"weights": w.tolist()}
    if u < 0.4:
        return {"performance": ("power", float(rng.choice([1.0, 3.0, 4.0])))}
    return {}


def random_config(rng: np.random.Generator) -> dict:
    sensing = rng.choice(["none", "radius", "adaptive"], p=[0.6, 0.25, 0.15])
    n = int(rng.integers(1, 33))
    arrive = arrivals(rng, n)
    return {
        "scenario": str(rng.choice(SCENARIOS)),
        "n_agents": n,
        "arrival_schedule": arrive,
        "failure_schedule": failures(rng, n, arrive),
        "dynamics": str(rng.choice(DYNAMICS)),
        "sensing_radius": None
        if sensing == "none"
        else ("adaptive" if sensing == "adaptive" else float(rng.uniform(0.05, 2.5))),
        "observation": str(rng.choice(["flat", "dict"], p=[0.8, 0.2])),
        "include_mass_centroid": bool(rng.random() < 0.3),
        "patch_size": int(rng.choice([0, 3, 5])),
        "max_vertices": int(rng.integers(3, 16)),
        "max_neighbors": int(rng.integers(0, 12)),
        "reward": str(rng.choice(["team", "local", "improvement", "difference"])),
        "failure_prob": float(rng.choice([0.0, 0.0, 0.002, 0.02])),
        "max_speed": float(rng.choice([0.1, 1.0, 5.0, 50.0])),
        "initial_positions": str(rng.choice(["uniform", "clustered"])),
        "max_cycles": int(rng.choice([50, 200])),
    }


def hostile_config(rng: np.random.Generator) -> tuple[str, dict]:
    """A random configuration, on a hostile domain 60 % of the time (with a density and
    speeds in the domain's own units), with sensed knowledge (and maps), power weights or a
    performance ``("power", alpha)`` drawn on top (:func:`knowledge_options`,
    :func:`weights_and_performance`)."""
    cfg = random_config(rng)
    kind, dom = random_domain(rng)
    if dom is not None:
        d = dom.diameter
        cfg["domain"] = dom
        cfg["density"] = Uniform() if rng.random() < 0.5 else Gaussian(dom.centroid, (0.3 * d) ** 2)
        cfg["max_speed"] = cfg["max_speed"] * d / 2.5
        if cfg["sensing_radius"] is not None and cfg["sensing_radius"] != "adaptive":
            cfg["sensing_radius"] = cfg["sensing_radius"] * d / 2.5
        if cfg["dynamics"] == "double_integrator":
            cfg["max_accel"] = 2.0 * cfg["max_speed"]
    else:
        d = ConvexPolygon_of(cfg["scenario"]).diameter
    static = cfg["scenario"] != "moving-target" or dom is not None
    if static and kind != "sliver":
        cfg.update(knowledge_options(rng, cfg, d))
    cfg.update(weights_and_performance(rng, cfg, d))
    return kind, cfg


def ConvexPolygon_of(scenario: str) -> ConvexPolygon:  # noqa: N802 - reads as a type
    """The domain of a named scenario."""
    from coverage_env.scenarios import get_scenario

    return get_scenario(scenario).make_domain()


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


def check_bad_seeds(env, rng: np.random.Generator, problems: Counter) -> None:
    """Bad seeds raise ValueError and leave the env as it was; numpy integers seed as the
    Python int they equal."""
    before = env.positions
    bad = BAD_SEEDS[int(rng.integers(len(BAD_SEEDS)))]
    try:
        env.reset(seed=bad)
        problems[f"bad seed {bad!r} accepted"] += 1
    except ValueError:
        pass
    except Exception as e:  # noqa: BLE001
        problems[f"bad seed {bad!r} raised {type(e).__name__}"] += 1
    if not np.array_equal(before, env.positions):
        problems["rejected reset changed the state"] += 1
    seed = int(rng.integers(2**31))
    a, _ = env.reset(seed=seed)
    pa = env.positions
    try:
        b, _ = env.reset(seed=rng.choice([np.int64, np.uint32])(seed))
    except Exception as e:  # noqa: BLE001
        problems[f"numpy integer seed raised {type(e).__name__}"] += 1
        return
    if not np.array_equal(pa, env.positions):
        problems["numpy integer seed gave another episode"] += 1


def _make_env(cfg: dict, rng: np.random.Generator, problems: Counter):
    """The env of ``cfg``; 30 % of the time built from numpy scalars (which must work)."""
    if rng.random() < 0.3:
        try:
            return voronoi_coverage_v0.parallel_env(**numpy_scalars(cfg, rng))
        except ValueError as e:
            problems["numpy scalar argument rejected"] += 1
            if problems["numpy scalar argument rejected"] == 1:
                print(f"  numpy scalar argument rejected: {e}", flush=True)
    return voronoi_coverage_v0.parallel_env(**cfg)


def vector_episode(cfg: dict, rng: np.random.Generator, steps: int, problems: Counter) -> int:
    """Run ``cfg`` (a team that changes: failures or arrivals) as a vector env of 2-4 envs
    with auto-resets; check the padded arrays against the ``alive`` mask. Returns the
    agent-steps run (live agents only)."""
    B = int(rng.integers(2, 5))
    kw = {k: v for k, v in cfg.items() if k != "observation"}
    if cfg.get("observation") in ("maps", "maps_flat"):
        kw["observation"] = "maps_flat"  # one array per env
    venv = VectorCoverageEnv(B, **kw)
    obs, infos = venv.reset(seed=int(rng.integers(2**31)))
    done = 0
    for _ in range(steps):
        alive = infos["alive"]
        a = rng.uniform(-1.0, 1.0, (B, venv.num_agents, 2))
        a[~alive] = np.nan  # absent agents' actions are ignored
        obs, rew, term, trunc, infos = venv.step(a)
        done += int(alive.sum())
        now = infos["alive"]
        ended = infos.get("_final_obs", np.zeros(B, dtype=bool))
        just_failed = term & ~now & ~ended[:, None]
        if not (np.isfinite(obs).all() and np.isfinite(rew).all()):
            problems["vector env: non-finite observation or reward"] += 1
        if obs[~now & ~just_failed].any():
            problems["vector env: an absent agent's row is not zero"] += 1
        # rewards and ends belong to the step's team: for an env that ended (and was reset)
        # that is the final team, which holds an agent that arrived in the last step
        team = now.copy()
        if ended.any():
            team[ended] = infos["final_info"]["alive"][ended]
        if rew[~alive & ~team].any():
            problems["vector env: an absent agent has a reward"] += 1
        if (term & ~alive & ~team).any() or (trunc & ~alive & ~team).any():
            problems["vector env: an absent agent terminated"] += 1
        for key in ("mass", "cost_i", "centroid"):
            if not np.isfinite(infos[key]).all():
                problems[f"vector env: non-finite info {key}"] += 1
        if not np.isfinite(infos["cost"]).all():
            problems["vector env: non-finite cost"] += 1
    return done


def _from_hang(e: BaseException) -> bool:
    """Whether ``e`` was raised because of a :class:`Hang` (numba turns an exception raised
    in a signal handler during a compiled call into a ``SystemError`` caused by it)."""
    seen = 0
    cur: BaseException | None = e
    while cur is not None and seen < 20:
        if isinstance(cur, Hang):
            return True
        cur = cur.__cause__ or cur.__context__
        seen += 1
    return False


def _features(cfg: dict) -> list[str]:
    """The drawn features of ``cfg`` that the summary counts agent-steps of."""
    out = []
    sensed = cfg.get("knowledge") == "sensed"
    if sensed:
        out.append("sensed")
    if str(cfg.get("observation", "")).startswith("maps"):
        out.append("maps")
    if cfg.get("weights") is not None:
        out.append("weights")
    if "performance" in cfg:
        out.append("performance")
    teams = bool(cfg.get("arrival_schedule") or cfg.get("failure_schedule"))
    teams = teams or cfg.get("failure_prob", 0) > 0
    if teams:
        out.append("team events")
        if sensed:
            out.append("team events + sensed")
    return out


def _short(cfg: dict) -> str:
    out = {}
    for k, v in cfg.items():
        if isinstance(v, ConvexPolygon):
            out[k] = f"ConvexPolygon(k={v.n_vertices}, bounds={v.bounds}, area={v.area:.3g})"
        else:
            out[k] = v
    return repr(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent-steps", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-episode-steps", type=int, default=200)
    ap.add_argument(
        "--hang-seconds", type=float, default=60.0, help="a call taking longer is a hang"
    )
    ap.add_argument(
        "--budget-seconds", type=float, default=0.0, help="stop after this long (0: no limit)"
    )
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    problems: Counter = Counter()
    crashes: list[str] = []
    hangs: list[str] = []
    agent_steps = steps = episodes = vector_steps = 0
    per_dyn: Counter = Counter()
    per_scn: Counter = Counter()
    per_dom: Counter = Counter()
    per_feat: Counter = Counter()
    # compile (or load) the kernels before any call is timed
    warm = voronoi_coverage_v0.parallel_env(n_agents=3)
    warm.reset(seed=0)
    warm.step({a: np.zeros(2, np.float32) for a in warm.agents})
    has_alarm = hasattr(signal, "setitimer")
    if has_alarm:
        signal.signal(signal.SIGALRM, _alarm)

    def arm() -> None:
        if has_alarm:
            signal.setitimer(signal.ITIMER_REAL, args.hang_seconds)

    t0 = time.perf_counter()
    last = t0
    while agent_steps < args.agent_steps:
        if args.budget_seconds and time.perf_counter() - t0 > args.budget_seconds:
            break
        kind, cfg = hostile_config(rng)
        episodes += 1
        where = "construction"
        try:
            arm()
            env = _make_env(cfg, rng, problems)
            where = "reset"
            arm()
            env.reset(seed=int(rng.integers(2**31)))
            if episodes % 7 == 0:
                where = "reset with bad seeds"
                arm()
                check_bad_seeds(env, rng, problems)
            team_changes = (
                cfg.get("arrival_schedule")
                or cfg.get("failure_schedule")
                or cfg.get("failure_prob", 0) > 0
            )
            if team_changes and episodes % 5 == 0:
                where = "vector env with team changes"
                arm()
                m = vector_episode(cfg, rng, args.max_episode_steps, problems)
                agent_steps += m
                vector_steps += m
            for k in range(args.max_episode_steps):
                if not env.agents:
                    break
                where = f"step {k}"
                arm()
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
                per_dom[kind] += m
                for feat in _features(cfg):
                    per_feat[feat] += m
        except Hang:
            hangs.append(f"{where} took over {args.hang_seconds:g} s; domain {kind}, config "
                         f"{_short(cfg)}")  # fmt: skip
        except Exception as e:  # noqa: BLE001 - a soak test counts every crash
            if _from_hang(e):  # the alarm fired inside compiled code, which wrapped it
                hangs.append(f"{where} took over {args.hang_seconds:g} s; domain {kind}, "
                             f"config {_short(cfg)}")  # fmt: skip
            else:
                crashes.append(
                    f"{where}; domain {kind}, config {_short(cfg)}\n{traceback.format_exc()}"
                )
        finally:
            if has_alarm:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
        now = time.perf_counter()
        if now - last > 30:
            print(
                f"  {agent_steps:>9,} agent-steps, {episodes} episodes, {len(crashes)} crashes, "
                f"{len(hangs)} hangs, {sum(problems.values())} problems, {now - t0:.0f} s",
                flush=True,
            )
            last = now
    dt = time.perf_counter() - t0
    print(
        f"soak: {agent_steps:,} agent-steps in {steps:,} env steps, {episodes} episodes, {dt:.0f} s"
    )
    print("  by dynamics: " + ", ".join(f"{k} {v:,}" for k, v in sorted(per_dyn.items())))
    print("  by scenario: " + ", ".join(f"{k} {v:,}" for k, v in sorted(per_scn.items())))
    print(f"  of which in vector envs with team changes: {vector_steps:,}")
    print("  by domain: " + ", ".join(f"{k} {v:,}" for k, v in sorted(per_dom.items())))
    print("  by feature: " + ", ".join(f"{k} {v:,}" for k, v in sorted(per_feat.items())))
    print(f"  crashes: {len(crashes)}")
    print(f"  hangs: {len(hangs)}")
    nonfinite = sum(v for k, v in problems.items() if "non-finite" in k)
    print(f"  non-finite outputs: {nonfinite}")
    print(f"  failed checks (all, non-finite included): {sum(problems.values())}")
    for k, v in sorted(problems.items()):
        print(f"    {k}: {v}")
    for c in hangs[:5] + crashes[:5]:
        print(c)
    return 1 if crashes or hangs or problems else 0


if __name__ == "__main__":
    sys.exit(main())
