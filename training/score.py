"""Score a trained policy beside the scripted controllers on several scenarios and team sizes.

Usage
-----
    python -m training.score --model training/models/lloyd_clone/model.zip \\
        --scenarios paper-fig1,uniform --sizes 8,16,32,64
    python -m training.score --model .../model.zip --scenarios paper-fig2 \\
        --env-kwargs '{"max_cycles": 300}'

For every (scenario, n) the env is the policy's training env (``config.json`` beside the
model: observation options, ...) with the scenario, the team size and ``--env-kwargs``
overriding, and ``reward="team"`` so that returns compare. The policy (deterministic
actions) and the controllers (default ``lloyd`` and ``random``) run through
:func:`baselines.rollout` on seeds ``seed_offset .. seed_offset + seeds - 1`` (default
0..9, the seeds of ``training.evaluate`` and ``baselines.evaluate``). Per policy it reports
the final H_V (mean and std over the seeds), the gap to H* (``H / H* - 1``, H* from
:func:`baselines.optimal_cost`), ``S = (H_random - H) / (H_random - H*)`` and the team
episode return per agent, and whether the policy meets ``gap <= max(2 x gap(lloyd), 2 %)``.

:func:`score_policy` takes any env keyword arguments (a ``ConvexPolygon`` domain, a
``Density`` object), so a policy can be scored on any domain, density and team size.

Writes ``score.json`` (every run), ``score.md`` (the table) and one PNG per scenario of H_V
over time (policy beside lloyd, mean over the seeds, H* dashed) in ``--out`` (default:
``results/score/<label>``, ignored by git; never the model's own folder).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines._cli import RESULTS, check_output_dir, write_json
from training.cli import check_env_kwargs, parse_args, usage_error

__all__ = ["Args", "load_policy", "score_policy", "format_score_table", "goal_met", "main"]


@dataclass
class Args:
    """Score an SB3 policy beside lloyd and random on several scenarios and team sizes."""

    model: str = ""
    """path to model.zip (training.train_ppo or training.imitate; required)"""
    scenarios: str = "paper-fig1,uniform"
    """comma-separated scenarios"""
    sizes: str = "8,16,32,64"
    """comma-separated team sizes"""
    env_kwargs: str = "{}"
    """env keyword arguments overriding the policy's training env, as a JSON object"""
    seeds: int = 10
    """number of seeds (the same for every policy)"""
    seed_offset: int = 0
    """first seed"""
    controllers: str = "lloyd,random"
    """baseline controllers beside the policy (random is needed for S, lloyd for the goal)"""
    optimal_starts: int = 8
    """starts of the H* optimiser"""
    label: str | None = None
    """name of the policy in tables (none: the model's folder name, e.g. lloyd_clone)"""
    out: str | None = None
    """output folder (none: results/score/<label>)"""
    plot: bool = True
    """write the PNGs of H_V over time"""
    torch_threads: int = 1
    """torch CPU threads (1: a policy acting for a few dozen agents gains nothing from more,
    and on CPUs shared with other work a second thread makes each step up to 25 times slower)"""


def goal_met(gap_policy: float, gap_lloyd: float) -> bool:
    """Goal (a) of the learned-policy task: gap <= max(2 x Lloyd's gap, 2 %) (gaps in %)."""
    return bool(gap_policy <= max(2.0 * gap_lloyd, 2.0))


def load_policy(model_path: str | Path) -> tuple[Any, dict[str, Any]]:
    """The SB3 PPO model at ``model_path`` and the ``env_kwargs`` of its ``config.json``."""
    from stable_baselines3 import PPO

    p = Path(model_path)
    if not p.exists():
        raise ValueError(f"model {str(p)!r} does not exist")
    cfg_path = p.parent / "config.json"
    if not cfg_path.exists():
        raise ValueError(f"no config.json beside the model {str(p)!r}")
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{str(cfg_path)!r} is not valid JSON ({e})") from None
    if not isinstance(cfg, dict) or not isinstance(cfg.get("env_kwargs"), dict):
        raise ValueError(f"{str(cfg_path)!r} holds no env_kwargs object")
    try:
        model = PPO.load(p, device="cpu")
    except Exception as e:  # a damaged or foreign zip: say which file
        raise ValueError(f"cannot load the SB3 model {str(p)!r}: {e}") from None
    return model, dict(cfg["env_kwargs"])


def score_policy(
    model: Any,
    base_env_kwargs: dict[str, Any],
    scenarios: list[str],
    sizes: list[int],
    *,
    seeds: list[int] | None = None,
    controllers: tuple[str, ...] = ("lloyd", "random"),
    env_overrides: dict[str, Any] | None = None,
    optimal_starts: int = 8,
    label: str = "policy",
) -> dict[str, Any]:
    """Run ``model`` (deterministic) and ``controllers`` on every (scenario, n).

    Parameters
    ----------
    model : an SB3 model (``predict``); its observation length must match each env's.
    base_env_kwargs : the policy's training env arguments (scenario and n are replaced).
    env_overrides : any further env keyword arguments (objects allowed).
    seeds : reset seeds (default 0..9).

    Returns
    -------
    dict with ``rows`` (one per scenario, n and policy: final H_V mean/std, gap_pct, S,
    return mean/std, goal_met for the policy), ``runs`` (one per seed), ``H_star`` per
    (scenario, n), ``curves`` (mean H_V over time per scenario, n and policy) and
    ``times`` per scenario.
    """
    from baselines.controllers import make_controller
    from baselines.optimal import optimal_cost
    from baselines.rollout import rollout
    from coverage_env import voronoi_coverage_v0
    from training.evaluate import ObservationTap, PolicyController, improvement_share

    seeds = list(range(10)) if seeds is None else [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    if "random" not in controllers:
        raise ValueError(f"controllers must include random (S needs it), got {controllers}")
    ctrls = [make_controller(c) for c in controllers]
    if not scenarios or not sizes or min(sizes) < 1:
        raise ValueError(f"need scenarios and positive sizes, got {scenarios}, {sizes}")
    overrides = dict(env_overrides or {})
    for key in ("scenario", "n_agents"):
        if key in overrides:
            raise ValueError(f"env overrides must not set {key!r} (use scenarios / sizes)")
    plans = []
    for sc in scenarios:
        for n in sizes:
            kw = {**base_env_kwargs, **overrides, "scenario": sc, "n_agents": n, "reward": "team"}
            check_env_kwargs(kw, flag="the env arguments")
            probe = voronoi_coverage_v0.parallel_env(**kw)
            shape = probe.observation_space(probe.possible_agents[0]).shape
            if shape != model.observation_space.shape:
                raise ValueError(
                    f"the policy takes observations of shape {model.observation_space.shape}, "
                    f"the env of {sc!r} with n = {n} gives {shape}"
                )
            plans.append((sc, n, kw, probe))

    rows: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    h_star: dict[str, float] = {}
    curves: dict[str, dict[str, list[float]]] = {}
    times: dict[str, list[float]] = {}
    for sc, n, kw, probe in plans:
        cfg = probe.config
        t_opt = 0.0 if cfg.density.is_static else probe.max_cycles * cfg.dt
        t0 = time.perf_counter()
        hs = float(optimal_cost(cfg.domain, cfg.density, n, t=t_opt, n_starts=optimal_starts).cost)
        t_h = time.perf_counter() - t0
        key = f"{sc}/n{n}"
        h_star[key] = hs
        probe.close()
        finals: dict[str, np.ndarray] = {}
        rets: dict[str, np.ndarray] = {}
        curves[key] = {}
        for name, ctrl in [(label, None), *[(c.name, c) for c in ctrls]]:
            env: Any = voronoi_coverage_v0.parallel_env(**kw)
            if ctrl is None:
                env = ObservationTap(env)
                ctrl = PolicyController(model, env, name=label)
            fc, rt, series = [], [], []
            t1 = time.perf_counter()
            for s in seeds:
                r = rollout(env, ctrl, seed=s)
                fc.append(r.final_cost)
                rt.append(float(np.mean(r.rewards.sum(axis=0))))
                series.append(r.cost)
                runs.append(
                    {
                        "scenario": sc,
                        "n_agents": n,
                        "policy": name,
                        "seed": s,
                        "final_cost": r.final_cost,
                        "episode_return": rt[-1],
                        "steps_to_1pct": r.steps_to_within(0.01),
                    }
                )
                times[sc] = r.times.tolist()
            env.close()
            width = max(c.size for c in series)
            curves[key][name] = (
                np.mean([np.pad(c, (0, width - c.size), mode="edge") for c in series], axis=0)
            ).tolist()
            finals[name], rets[name] = np.array(fc), np.array(rt)
            rows.append(
                {
                    "scenario": sc,
                    "n_agents": n,
                    "policy": name,
                    "H_star": hs,
                    "final_H_V_mean": float(np.mean(fc)),
                    "final_H_V_std": float(np.std(fc)),
                    "gap_pct": 100.0 * (float(np.mean(fc)) - hs) / hs,
                    "episode_return_mean": float(np.mean(rt)),
                    "episode_return_std": float(np.std(rt)),
                    "wall_s": round(time.perf_counter() - t1, 1),
                }
            )
        h_rand = float(finals["random"].mean())
        block = [row for row in rows if row["scenario"] == sc and row["n_agents"] == n]
        gap_lloyd = next((b["gap_pct"] for b in block if b["policy"] == "lloyd"), math.nan)
        for row in block:
            row["S"] = improvement_share(row["final_H_V_mean"], h_rand, hs)
            row["H_star_s"] = round(t_h, 1)
            if row["policy"] == label and math.isfinite(gap_lloyd):
                row["goal_met"] = goal_met(row["gap_pct"], gap_lloyd)
    return {
        "seeds": seeds,
        "label": label,
        "rows": rows,
        "runs": runs,
        "H_star": h_star,
        "curves": curves,
        "times": times,
    }


def format_score_table(result: dict[str, Any]) -> str:
    """Markdown table: one line per (scenario, n) with the policy's and Lloyd's numbers."""
    label = result["label"]
    seeds = result["seeds"]
    lines = [
        f"seeds {seeds[0]}..{seeds[-1]}, deterministic policy; gap = H / H* - 1; goal: gap <= "
        "max(2 x Lloyd's gap, 2 %)",
        "",
        f"| scenario | n | H* | {label} final H_V | {label} gap | Lloyd final H_V | Lloyd gap "
        f"| {label} S | Lloyd S | {label} return | Lloyd return | goal |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    keys = sorted({(r["scenario"], r["n_agents"]) for r in result["rows"]}, key=lambda k: k)
    order = {s: i for i, s in enumerate(dict.fromkeys(r["scenario"] for r in result["rows"]))}
    for sc, n in sorted(keys, key=lambda k: (order[k[0]], k[1])):
        block = {
            r["policy"]: r for r in result["rows"] if r["scenario"] == sc and r["n_agents"] == n
        }
        p, ll = block[label], block.get("lloyd")

        def fmt(r: dict[str, Any] | None, field: str, spec: str) -> str:
            return "" if r is None else format(r[field], spec)

        goal = p.get("goal_met")
        lines.append(
            f"| {sc} | {n} | {p['H_star']:.5g} | {p['final_H_V_mean']:.5f} ± "
            f"{p['final_H_V_std']:.5f} | {p['gap_pct']:.2f} % | "
            + ("" if ll is None else f"{ll['final_H_V_mean']:.5f} ± {ll['final_H_V_std']:.5f}")
            + f" | {fmt(ll, 'gap_pct', '.2f')} % | {p['S']:.4f} | {fmt(ll, 'S', '.4f')} | "
            f"{p['episode_return_mean']:.2f} | {fmt(ll, 'episode_return_mean', '.2f')} | "
            + ("" if goal is None else ("yes" if goal else "no"))
            + " |"
        )
    return "\n".join(lines)


def _plot(result: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    label = result["label"]
    for sc in dict.fromkeys(r["scenario"] for r in result["rows"]):
        keys = [k for k in result["curves"] if k.startswith(sc + "/")]
        fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
        t = np.array(result["times"][sc])
        for i, key in enumerate(keys):
            color = f"C{i}"
            n = key.split("/n")[1]
            for name, ls in ((label, "-"), ("lloyd", ":")):
                c = result["curves"][key].get(name)
                if c is not None:
                    ax.plot(t[: len(c)], c, ls, color=color, label=f"{name} n={n}")
            ax.axhline(result["H_star"][key], ls="--", color=color, lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("t")
        ax.set_ylabel("H_V (mean over seeds); dashed: H*")
        ax.set_title(f"{sc}: {label} (solid) and Lloyd (dotted)")
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        path = out / f"score__{sc}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written


def _csv(text: str, flag: str, conv: Any) -> list[Any]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    try:
        vals = [conv(s) for s in items]
    except ValueError:
        raise ValueError(f"{flag}: cannot read {text!r}") from None
    if not vals:
        raise ValueError(f"{flag} must list at least one value, got {text!r}")
    return vals


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(Args, argv)
    try:
        if not args.model:
            raise ValueError("--model is required (path to a model.zip)")
        if args.seeds < 1 or args.seed_offset < 0:
            raise ValueError(f"--seeds must be >= 1 and --seed-offset >= 0, got {args}")
        if args.optimal_starts < 1:
            raise ValueError(f"--optimal-starts must be >= 1, got {args.optimal_starts}")
        if args.torch_threads < 1:
            raise ValueError(f"--torch-threads must be >= 1, got {args.torch_threads}")
        import torch

        torch.set_num_threads(args.torch_threads)
        scenarios = _csv(args.scenarios, "--scenarios", str)
        sizes = _csv(args.sizes, "--sizes", int)
        try:
            overrides = json.loads(args.env_kwargs)
        except json.JSONDecodeError as e:
            raise ValueError(f"--env-kwargs is not valid JSON ({e})") from None
        if not isinstance(overrides, dict):
            raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
        label = args.label or Path(args.model).parent.name
        out = check_output_dir(args.out if args.out else RESULTS / "score" / label)
        model, base = load_policy(args.model)
        ctrls = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        result = score_policy(
            model,
            base,
            scenarios,
            sizes,
            seeds=list(range(args.seed_offset, args.seed_offset + args.seeds)),
            controllers=ctrls,
            env_overrides=overrides,
            optimal_starts=args.optimal_starts,
            label=label,
        )
    except ValueError as e:
        usage_error(Args, e)
    result["model"] = args.model
    result["env_overrides"] = overrides
    table = format_score_table(result)
    out.mkdir(parents=True, exist_ok=True)
    stem = "score__" + "_".join(scenarios)
    write_json(out / f"{stem}.json", result)  # null where a value is undefined
    (out / f"{stem}.md").write_text(table + "\n")
    written = [out / f"{stem}.json", out / f"{stem}.md"]
    if args.plot:
        written += _plot(result, out)
    print(table)
    print("wrote " + ", ".join(str(p) for p in written))
    return result


if __name__ == "__main__":
    main()
