"""Score a trained policy beside the paper's controllers, on the baselines' seeds and metric.

Usage
-----
    python -m training.evaluate --model runs/paper-fig1__ppo__0__1700000000/model.zip
    python -m training.evaluate --model runs/.../model.zip --n-agents 32   # transfer
    python -m training.evaluate --model training/models/lloyd_clone/model.zip \
        --scenario uniform --n-agents 64 --env-kwargs '{"max_cycles": 300}'

The learned policy (deterministic actions) and the controllers ``lloyd``, ``pcenter`` and
``random`` run through the same harness, :func:`baselines.rollout`, on seeds
``seed_offset .. seed_offset + seeds - 1`` (by default 0..9, the seeds of
``python -m baselines.evaluate``). The env is the policy's training env (its
``config.json`` beside the model: scenario, observation options, ...) with ``--env-kwargs``,
``--scenario``, ``--n-agents`` and ``--max-cycles`` overriding, and always ``reward="team"`` so that every policy's episode
return is the same quantity (the scaled ``-H_V`` summed over the episode; the cost
metrics do not depend on the reward).

Metrics (final H_V averaged over the seeds):

- ``gap``: ``(H_V - H*) / H*`` with H* from :func:`baselines.optimal_cost`;
- ``S = (H_random - H_policy) / (H_random - H*)``: the share of the possible improvement
  over random actions that a policy achieves (1 at H*, 0 at random);
- ``return``: the team episode return per agent.

Prints a table, writes ``eval__{scenario}__n{n}.json`` / ``.csv`` (one row per run) and a
PNG of H_V over time (mean over seeds, H* dashed; not with ``--no-plot``) in ``--out``
(default: the model's folder). Every argument, the env of the policy and the output folder
are checked before any episode runs.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from baselines._cli import check_output_dir
from baselines.controllers import Controller, make_controller
from coverage_env.views import DYNAMICS_KINDS, AgentView
from training.cli import check_env_kwargs, parse_args

__all__ = [
    "Args",
    "ObservationTap",
    "PolicyController",
    "improvement_share",
    "evaluate_policy",
    "main",
]


@dataclass
class Args:
    """Score a trained SB3 policy beside lloyd, pcenter, random and H*."""

    model: str = ""
    """path to model.zip written by training.train_ppo (required)"""
    n_agents: int | None = None
    """agents in the evaluation env (none: as in training); use it to test transfer"""
    max_cycles: int | None = None
    """episode length (none: as in training)"""
    scenario: str | None = None
    """scenario of the evaluation env (none: as in training)"""
    env_kwargs: str = "{}"
    """env keyword arguments overriding the training env's, as a JSON object"""
    torch_threads: int = 1
    """torch CPU threads (more made each policy step far slower on a loaded machine)"""
    seeds: int = 10
    """number of seeds (the same for every policy)"""
    seed_offset: int = 0
    """first seed"""
    controllers: str = "lloyd,pcenter,random"
    """baseline controllers to run beside the policy (random is needed for S)"""
    optimal_starts: int = 8
    """starts of the H* optimiser"""
    out: str | None = None
    """output folder (none: the model's folder)"""
    plot: bool = True
    """write the PNG of H_V over time"""
    progress: bool = True
    """show a tqdm progress bar"""


class ObservationTap:
    """Env proxy that remembers the observations of the last ``reset`` / ``step``.

    Everything else is forwarded to the wrapped env, so :func:`baselines.rollout` drives it
    like the env itself while a :class:`PolicyController` reads ``last_obs``.
    """

    def __init__(self, env: Any) -> None:
        self.env = env
        self.last_obs: dict[str, NDArray[np.float32]] = {}

    def reset(self, *args: Any, **kwargs: Any) -> tuple[dict, dict]:
        obs, infos = self.env.reset(*args, **kwargs)
        self.last_obs = dict(obs)
        return obs, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        out = self.env.step(actions)
        self.last_obs = dict(out[0])
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)


class PolicyController(Controller):
    """A trained SB3 policy as a baselines ``Controller`` (deterministic actions).

    Parameters
    ----------
    model : an SB3 model (``predict(obs, deterministic=True)``).
    tap : the :class:`ObservationTap` around the env it acts in; the policy reads each
        agent's current observation there (the ``AgentView`` only names the agent).
    name : label in tables.
    """

    supported_dynamics: ClassVar[tuple[str, ...]] = DYNAMICS_KINDS

    def __init__(self, model: Any, tap: ObservationTap, name: str = "ppo") -> None:
        self.model = model
        self.tap = tap
        self.label = name

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.label

    def act(self, views: Mapping[str, AgentView]) -> dict[str, NDArray[np.float32]]:
        agents = list(views)
        if not agents:
            return {}
        missing = [a for a in agents if a not in self.tap.last_obs]
        if missing:
            raise ValueError(f"no observation for agents {missing} (was the env reset?)")
        obs = np.stack([self.tap.last_obs[a] for a in agents])  # (m, D)
        actions, _ = self.model.predict(obs, deterministic=True)  # (m, 2)
        actions = np.clip(np.asarray(actions, dtype=np.float32), -1.0, 1.0)
        return {a: actions[k] for k, a in enumerate(agents)}

    def __call__(self, view: AgentView) -> NDArray[np.float32]:
        return self.act({view.agent: view})[view.agent]


def improvement_share(h_policy: float, h_random: float, h_star: float) -> float:
    """S = (H_random - H_policy) / (H_random - H*); NaN if H_random <= H*."""
    denom = h_random - h_star
    if not (np.isfinite(denom) and denom > 0):
        return math.nan
    return float((h_random - h_policy) / denom)


def _load_config(model_path: Path) -> dict[str, Any]:
    cfg_path = model_path.parent / "config.json"
    if not cfg_path.exists():
        raise ValueError(f"no config.json beside the model {str(model_path)!r}")
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{str(cfg_path)!r} is not valid JSON ({e})") from None
    if not isinstance(cfg, dict) or not isinstance(cfg.get("env_kwargs"), dict):
        raise ValueError(f"{str(cfg_path)!r} holds no env_kwargs object (not a training run?)")
    return cfg


def evaluate_policy(args: Args) -> dict[str, Any]:
    """Run the policy and the controllers on the same seeds; return the results dict."""
    from stable_baselines3 import PPO

    from baselines.optimal import optimal_cost
    from baselines.rollout import rollout
    from coverage_env import voronoi_coverage_v0

    if not args.model:
        raise ValueError("--model is required (path to a model.zip)")
    model_path = Path(args.model)
    if not model_path.exists():
        raise ValueError(f"model {str(model_path)!r} does not exist")
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    if args.seed_offset < 0:
        raise ValueError(f"--seed-offset must be >= 0, got {args.seed_offset}")
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if "random" not in names:
        raise ValueError(
            f"--controllers must include random (S needs it), got {args.controllers!r}"
        )
    cfg = _load_config(model_path)
    env_kwargs = dict(cfg["env_kwargs"])
    if isinstance(env_kwargs.get("failure_schedule"), dict):
        env_kwargs["failure_schedule"] = {
            int(k): v for k, v in env_kwargs["failure_schedule"].items()
        }
    try:
        overrides = json.loads(args.env_kwargs)
    except json.JSONDecodeError as e:
        raise ValueError(f"--env-kwargs is not valid JSON ({e}): {args.env_kwargs!r}") from None
    if not isinstance(overrides, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    env_kwargs.update(overrides)
    if args.scenario is not None:
        env_kwargs["scenario"] = args.scenario
    env_kwargs["reward"] = "team"
    if args.n_agents is not None:
        if args.n_agents < 1:
            raise ValueError(f"--n-agents must be >= 1, got {args.n_agents}")
        env_kwargs["n_agents"] = args.n_agents
    if args.max_cycles is not None:
        if args.max_cycles < 1:
            raise ValueError(f"--max-cycles must be >= 1, got {args.max_cycles}")
        env_kwargs["max_cycles"] = args.max_cycles
    if args.optimal_starts < 1:
        raise ValueError(f"--optimal-starts must be >= 1, got {args.optimal_starts}")
    controllers = [make_controller(c) for c in names]  # validates the names
    out = check_output_dir(args.out if args.out else model_path.parent)
    check_env_kwargs(env_kwargs, flag=str(model_path.parent / "config.json"))

    try:
        model = PPO.load(model_path, device="cpu")
    except Exception as e:  # a damaged or foreign zip: say which file
        raise ValueError(f"cannot load the SB3 model {str(model_path)!r}: {e}") from None
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    probe = voronoi_coverage_v0.parallel_env(**env_kwargs)
    if probe.observation_space(probe.possible_agents[0]).shape != model.observation_space.shape:
        raise ValueError(
            f"the policy takes observations of shape {model.observation_space.shape}, the env "
            f"gives {probe.observation_space(probe.possible_agents[0]).shape}"
        )
    n = len(probe.possible_agents)
    ecfg = probe.config
    t_opt = 0.0 if ecfg.density.is_static else probe.max_cycles * ecfg.dt
    h_star = float(
        optimal_cost(ecfg.domain, ecfg.density, n, t=t_opt, n_starts=args.optimal_starts).cost
    )

    bar = None
    if args.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=(len(names) + 1) * len(seeds), desc=f"eval n={n}", unit="run")
    runs: list[dict[str, Any]] = []
    curves: dict[str, NDArray[np.float64]] = {}
    times = np.zeros(0)
    plan: list[tuple[str, Any]] = [("ppo", None)] + [(c.name, c) for c in controllers]
    for label, ctrl in plan:
        env: Any = voronoi_coverage_v0.parallel_env(**env_kwargs)
        if ctrl is None:
            tap = ObservationTap(env)
            ctrl, env = PolicyController(model, tap, name=label), tap
        series = []
        for s in seeds:
            r = rollout(env, ctrl, seed=s)
            alive_any = r.alive[1:].any(axis=0) | r.alive[0]
            ret = float(np.mean(r.rewards.sum(axis=0)[alive_any]))
            runs.append(
                {
                    "policy": label,
                    "seed": s,
                    "final_cost": r.final_cost,
                    "episode_return": ret,
                    "covering_radius": float(r.covering_radius[-1]),
                    "steps_to_1pct": r.steps_to_within(0.01),
                }
            )
            series.append(r.cost)
            if r.times.size > times.size:
                times = r.times
            if bar is not None:
                bar.set_postfix_str(label)
                bar.update(1)
        width = max(c.size for c in series)
        curves[label] = np.array([np.pad(c, (0, width - c.size), mode="edge") for c in series])
        env.close()
    if bar is not None:
        bar.close()

    summary: list[dict[str, Any]] = []
    h_mean = {
        p: float(np.mean([r["final_cost"] for r in runs if r["policy"] == p])) for p, _ in plan
    }
    for p, _ in plan:
        rows = [r for r in runs if r["policy"] == p]
        fc = np.array([r["final_cost"] for r in rows])
        rt = np.array([r["episode_return"] for r in rows])
        summary.append(
            {
                "policy": p,
                "final_H_V_mean": float(fc.mean()),
                "final_H_V_std": float(fc.std()),
                "gap_pct": 100.0 * (float(fc.mean()) - h_star) / h_star,
                "S": improvement_share(h_mean[p], h_mean["random"], h_star),
                "episode_return_mean": float(rt.mean()),
                "episode_return_std": float(rt.std()),
                "steps_to_1pct_mean": float(np.mean([r["steps_to_1pct"] for r in rows])),
            }
        )
    s_of = {row["policy"]: row["S"] for row in summary}
    result = {
        "model": str(model_path),
        "env_kwargs": env_kwargs,
        "n_agents": n,
        "trained_n_agents": cfg["env_kwargs"].get("n_agents"),
        "seeds": seeds,
        "H_star": h_star,
        "summary": summary,
        "S_ppo_over_S_lloyd": (s_of["ppo"] / s_of["lloyd"]) if "lloyd" in s_of else math.nan,
        "runs": runs,
        "times": times.tolist(),
        "curves_mean": {p: c.mean(axis=0).tolist() for p, c in curves.items()},
    }
    out.mkdir(parents=True, exist_ok=True)
    stem = f"eval__{env_kwargs.get('scenario', 'env')}__n{n}"
    (out / f"{stem}.json").write_text(json.dumps(result, indent=2))
    with open(out / f"{stem}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(runs[0]))
        w.writeheader()
        w.writerows(runs)
    written = ["json", "csv"]
    if args.plot:
        _plot(times, curves, h_star, out / f"{stem}.png", f"{env_kwargs.get('scenario')} n={n}")
        written.append("png")
    result["out_files"] = [str(out / f"{stem}.{ext}") for ext in written]
    return result


def _plot(times, curves, h_star, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    for label, c in curves.items():
        t = times[: c.shape[1]]
        mean = c.mean(axis=0)
        ax.plot(t, mean, label=label, lw=2.2 if label == "ppo" else 1.5)
        ax.fill_between(t, c.min(axis=0), c.max(axis=0), alpha=0.15)
    ax.axhline(h_star, ls="--", color="k", lw=1, label="H*")
    ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel("H_V")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def format_table(result: dict[str, Any]) -> str:
    """The summary as a Markdown table."""
    lines = [
        f"n = {result['n_agents']} (trained at n = {result['trained_n_agents']}), "
        f"seeds {result['seeds'][0]}..{result['seeds'][-1]}, H* = {result['H_star']:.5g}",
        "",
        "| policy | final H_V (mean ± std) | gap to H* | S | episode return |",
        "|---|---|---|---|---|",
    ]
    for row in result["summary"]:
        lines.append(
            f"| {row['policy']} | {row['final_H_V_mean']:.5f} ± {row['final_H_V_std']:.5f} | "
            f"{row['gap_pct']:.1f} % | {row['S']:.3f} | "
            f"{row['episode_return_mean']:.2f} ± {row['episode_return_std']:.2f} |"
        )
    if np.isfinite(result["S_ppo_over_S_lloyd"]):
        lines += ["", f"S(ppo) / S(lloyd) = {result['S_ppo_over_S_lloyd']:.3f}"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(Args, argv)
    try:
        if args.torch_threads < 1:
            raise ValueError(f"--torch-threads must be >= 1, got {args.torch_threads}")
        import torch

        torch.set_num_threads(args.torch_threads)
        result = evaluate_policy(args)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    print(format_table(result))
    print("wrote " + ", ".join(result["out_files"]))
    return result


if __name__ == "__main__":
    main()
