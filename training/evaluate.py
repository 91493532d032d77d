"""Score trained policies beside the paper's controllers, on the baselines' seeds and metric.

Usage
-----
    python -m training.evaluate --model runs/paper-fig1__ppo__0__1700000000/model.zip
    python -m training.evaluate --model runs/.../model.zip --n-agents 32   # transfer
    python -m training.evaluate --model training/models/lloyd_clone/model.zip \
        --scenario uniform --sizes 16,32,64 --env-kwargs '{"max_cycles": 300}'
    python -m training.evaluate --model runs/paper-fig1__rllib_ppo__0__1700000000/checkpoint
    python -m training.evaluate --model A/model.zip,B/model.zip --scenario line --sizes 8,16

``--model`` takes an SB3 ``model.zip`` (``training.train_ppo``, ``training.imitate``) or an
RLlib checkpoint folder (``training.train_rllib --checkpoint``: ``RUN/checkpoint`` or
``RUN``; ``--rllib-checkpoint`` is the same), several comma-separated. RLlib checkpoints
load through :class:`training.rllib_policy.RLlibPolicy` (new or old API stack) and need
``ray[rllib]``, which is imported only then. Each policy is labelled by its model: the
folder name of the ``model.zip`` (``lloyd_clone``), ``rllib:<run folder>`` for RLlib, or
``--label``; so tables of several models merge.

The learned policies (deterministic actions) and the controllers ``lloyd``, ``pcenter`` and
``random`` run through the same harness, :func:`baselines.rollout`, on seeds
``seed_offset .. seed_offset + seeds - 1`` (by default 0..9, the seeds of
``python -m baselines.evaluate``). A policy's env is its training env (the ``config.json``
beside the model, or of the RLlib run: scenario, observation options, ...) with
``--env-kwargs``, ``--scenario``, ``--n-agents`` (or each of ``--sizes``) and
``--max-cycles`` overriding, and always ``reward="team"`` so that every policy's episode
return is the same quantity (the scaled ``-H_V`` summed over the episode; the cost metrics
do not depend on the reward). The controllers run in the first model's env; the envs of
several models may differ only in their observation options (:data:`OBSERVATION_KWARGS`).

Metrics, for each n (over the seeds):

- final ``H_V`` (mean and std);
- ``gap = (H_V - H*) / H*`` of the mean final H_V, with H* from
  :func:`baselines.optimal_cost` (printed in %; not computed when the scenario draws a new
  density every episode, as ``lpac`` does unless ``density`` is given);
- ``S = (H_random - H_policy) / (H_random - H*)``: the share of the possible improvement
  over random actions that a policy achieves (1 at H*, 0 at random);
- ``return``: the team episode return per agent;
- with ``knowledge="sensed"`` (``lpac``, ``lpac-small``): the normalized cost
  ``H_V(end) / H_V(0)`` and the exploration ratio (share of the density's mass the team has
  sensed) at the end, the env's ``normalized_cost`` and ``exploration_ratio``;
- the wall time of each policy's episodes and of H*.

Prints a table per n, writes ``eval__{scenario}__n{n}.json`` / ``.csv`` (one row per run)
and a PNG of H_V over time (mean over seeds, H* dashed; not with ``--no-plot``) in ``--out``
(default: ``results/evaluate/<label>``, ignored by git; never the model's own folder). Every argument, the envs of the policies and the
output folder are checked before any episode runs. :func:`evaluate_policy` and
:func:`evaluate_sizes` also take env keyword arguments as objects (``env_overrides``: a
``ConvexPolygon`` domain, a ``Density``), so a policy can be scored on any domain, density
and team size.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines._cli import RESULTS, check_output_dir, write_json
from baselines.controllers import Controller, make_controller, reference_controllers
from coverage_env.views import AgentView
from training.cli import check_env_kwargs, parse_args, usage_error

__all__ = [
    "Args",
    "LoadedPolicy",
    "OBSERVATION_KWARGS",
    "ObservationTap",
    "PolicyController",
    "improvement_share",
    "load_policy",
    "evaluate_policy",
    "evaluate_sizes",
    "default_out",
    "format_table",
    "main",
]

OBSERVATION_KWARGS = (
    "observation",
    "max_vertices",
    "max_neighbors",
    "patch_size",
    "patch_extent",
    "include_mass_centroid",
    "observation_scale",
    "map_size",
    "map_window",
)
"""Env arguments that change only what a policy observes (the envs of several scored
models may differ in these, nothing else)."""


def __getattr__(name: str) -> Any:
    # FULL_CONTROLLERS (default baselines under full knowledge: lloyd, pcenter, random) and
    # SENSED_CONTROLLERS (on sensed scenarios: the knowledge-aware ones and random), read
    # from the controller registry on each access (baselines.reference_controllers)
    if name == "FULL_CONTROLLERS":
        return reference_controllers("full")
    if name == "SENSED_CONTROLLERS":
        return reference_controllers("sensed")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class Args:
    """Score trained policies (SB3 or RLlib) beside lloyd, pcenter, random and H*."""

    model: str = ""
    """model.zip of training.train_ppo / training.imitate, or an RLlib checkpoint folder
    (training.train_rllib --checkpoint); several comma-separated"""
    rllib_checkpoint: str = ""
    """RLlib checkpoint folder(s), comma-separated (the same as giving them to --model)"""
    label: str | None = None
    """names of the policies in tables, comma-separated (none: the model's folder name;
    rllib:<run folder> for an RLlib checkpoint)"""
    n_agents: int | None = None
    """agents in the evaluation env (none: as in training); use it to test transfer"""
    sizes: str | None = None
    """comma-separated team sizes, one table per n (replaces --n-agents)"""
    max_cycles: int | None = None
    """episode length (none: as in training)"""
    scenario: str | None = None
    """scenario of the evaluation env (none: as in training)"""
    env_kwargs: str = "{}"
    """env keyword arguments overriding the training env's, as a JSON object"""
    torch_threads: int = 1
    """torch CPU threads (on CPUs shared with other work, more make each policy step far slower)"""
    seeds: int = 10
    """number of seeds (the same for every policy)"""
    seed_offset: int = 0
    """first seed"""
    controllers: str | None = None
    """baseline controllers to run beside the policy (random is needed for S; none:
    lloyd,pcenter,random, and on sensed scenarios the knowledge-aware
    clairvoyant,centralized_cvt,decentralized_cvt,random)"""
    optimal_starts: int = 8
    """starts of the H* optimiser"""
    out: str | None = None
    """output folder (none: results/evaluate/<label of the first model>)"""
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
    """A trained policy as a baselines ``Controller`` (deterministic actions).

    Parameters
    ----------
    model : an SB3 model, or anything with its ``predict(obs, deterministic=True)``
        (:class:`training.rllib_policy.RLlibPolicy`).
    tap : the :class:`ObservationTap` around the env it acts in; the policy reads each
        agent's current observation there (the ``AgentView`` only names the agent).
    name : label in tables.

    It acts in the action space, so on any dynamics model (``needs`` of the base class).
    """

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
    """S = (H_random - H_policy) / (H_random - H*); NaN if H_random <= H* or H* is NaN."""
    denom = h_random - h_star
    if not (np.isfinite(denom) and denom > 0):
        return math.nan
    return float((h_random - h_policy) / denom)


@dataclass
class LoadedPolicy:
    """A trained policy ready to score.

    Attributes
    ----------
    model : has ``predict(obs, deterministic=True)`` and ``observation_space``.
    env_kwargs : the env arguments of its training run (``config.json``).
    label : its name in tables.
    path : the model file or checkpoint folder.
    kind : ``"sb3"``, ``"rllib"`` or ``"lpac"`` (a ``model.pt`` of :mod:`training.lpac`).
    trained_sizes : the team sizes it was trained at (``sizes`` of ``training.imitate``,
        ``--mixed-n-agents`` of ``training.train_ppo``, else the env's ``n_agents``).
    """

    model: Any
    env_kwargs: dict[str, Any]
    label: str
    path: Path
    kind: str
    trained_sizes: list[int] = dataclasses.field(default_factory=list)


def _load_config(cfg_path: Path, what: str) -> tuple[dict[str, Any], list[int]]:
    if not cfg_path.exists():
        raise ValueError(f"no config.json beside the {what}")
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{str(cfg_path)!r} is not valid JSON ({e})") from None
    if not isinstance(cfg, dict) or not isinstance(cfg.get("env_kwargs"), dict):
        raise ValueError(f"{str(cfg_path)!r} holds no env_kwargs object (not a training run?)")
    env_kwargs = dict(cfg["env_kwargs"])
    if isinstance(env_kwargs.get("failure_schedule"), dict):
        env_kwargs["failure_schedule"] = {
            int(k): v for k, v in env_kwargs["failure_schedule"].items()
        }
    sizes = cfg.get("sizes") or (cfg.get("args") or {}).get("mixed_n_agents")
    if isinstance(sizes, str):
        sizes = [int(x) for x in sizes.split(",") if x.strip()]
    if not sizes and env_kwargs.get("n_agents") is not None:
        sizes = [env_kwargs["n_agents"]]
    return env_kwargs, [int(x) for x in (sizes or [])]


def load_policy(
    path: str | Path, label: str | None = None, *, rllib: bool | None = None
) -> LoadedPolicy:
    """Load an SB3 ``model.zip`` or an RLlib checkpoint folder with its training env.

    Parameters
    ----------
    path : the ``model.zip`` (its ``config.json`` beside it) or the RLlib checkpoint
        (``RUN/checkpoint`` or ``RUN``, with ``RUN/config.json``).
    label : name in tables (default: the model's folder name, ``rllib:<run folder>``).
    rllib : True: it must be an RLlib checkpoint; False: an SB3 zip; None: detect
        (a folder is an RLlib checkpoint).

    Raises
    ------
    ValueError
        If the path is missing or of the other kind, the config is missing or damaged,
        the model cannot be loaded, or ``ray[rllib]`` (for a checkpoint) or
        ``stable-baselines3`` (for a zip) is not installed (saying what to install).
    """
    pol = _locate(path, label, rllib)
    pol.model = _load_model(pol.path, pol.kind)
    return pol


def _locate(path: str | Path, label: str | None, rllib: bool | None) -> LoadedPolicy:
    """The policy's kind, path, label and training env, without loading the model."""
    from training.rllib_policy import find_rllib_checkpoint

    p = Path(path)
    if not p.exists():
        raise ValueError(f"model {str(p)!r} does not exist")
    if rllib is None:
        rllib = p.is_dir()
    if rllib:
        ckpt = find_rllib_checkpoint(p)
        env_kwargs, sizes = _load_config(
            ckpt.parent / "config.json", f"RLlib checkpoint {str(ckpt)!r}"
        )
        name = label or f"rllib:{ckpt.parent.name}"
        return LoadedPolicy(None, env_kwargs, name, ckpt, "rllib", sizes)
    if p.is_dir():
        raise ValueError(f"{str(p)!r} is a folder, not an SB3 model.zip")
    env_kwargs, sizes = _load_config(p.parent / "config.json", f"model {str(p)!r}")
    kind = "lpac" if p.suffix == ".pt" else "sb3"
    return LoadedPolicy(None, env_kwargs, label or p.parent.name, p, kind, sizes)


def _load_model(path: Path, kind: str) -> Any:
    if kind == "lpac":
        from training.lpac import LPACPolicy

        return LPACPolicy.load(path)
    if kind == "rllib":
        from training.rllib_policy import RLlibPolicy

        return RLlibPolicy(path)
    try:
        from stable_baselines3 import PPO
    except ImportError as e:
        raise ValueError(
            f"scoring the SB3 model {str(path)!r} needs stable-baselines3 ({e}); install with "
            "pip install -e '.[train]'"
        ) from None
    try:
        return PPO.load(path, device="cpu")
    except Exception as e:  # a damaged or foreign zip: say which file
        raise ValueError(f"cannot load the SB3 model {str(path)!r}: {e}") from None


def _split(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def _check_args(args: Args) -> tuple[list[tuple[str, bool]], list[str], list[str | None]]:
    """Validate everything that needs no model; return (paths, controllers, labels)."""
    paths = [(s, False) for s in _split(args.model)]
    paths += [(s, True) for s in _split(args.rllib_checkpoint)]
    if not paths:
        raise ValueError("--model (a model.zip or an RLlib checkpoint folder) is required")
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    if args.seed_offset < 0:
        raise ValueError(f"--seed-offset must be >= 0, got {args.seed_offset}")
    if args.n_agents is not None and args.n_agents < 1:
        raise ValueError(f"--n-agents must be >= 1, got {args.n_agents}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise ValueError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    if args.optimal_starts < 1:
        raise ValueError(f"--optimal-starts must be >= 1, got {args.optimal_starts}")
    names = _split(args.controllers) if args.controllers is not None else []
    if args.controllers is not None and "random" not in names:
        raise ValueError(
            f"--controllers must include random (S needs it), got {args.controllers!r}"
        )
    for c in names:
        make_controller(c)  # validates the names
    labels: list[str | None] = [None] * len(paths)
    if args.label is not None:
        given = _split(args.label)
        if len(given) != len(paths):
            raise ValueError(f"--label names {len(given)} policies, --model {len(paths)}")
        labels = list(given)
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise ValueError(
                "--plot needs matplotlib (pip install matplotlib), or pass --no-plot"
            ) from None
    return paths, names, labels


def _parse_overrides(text: str) -> dict[str, Any]:
    try:
        overrides = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"--env-kwargs is not valid JSON ({e}): {text!r}") from None
    if not isinstance(overrides, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {text!r}")
    return overrides


def _eval_kwargs(
    base: dict[str, Any], args: Args, overrides: dict[str, Any], objects: dict[str, Any]
) -> dict[str, Any]:
    kw = {**base, **overrides, **objects}
    if args.scenario is not None:
        kw["scenario"] = args.scenario
    kw["reward"] = "team"
    if args.n_agents is not None:
        kw["n_agents"] = args.n_agents
    if args.max_cycles is not None:
        kw["max_cycles"] = args.max_cycles
    return kw


def evaluate_policy(args: Args, env_overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the policies and the controllers on the same seeds, at one n; return the results.

    Parameters
    ----------
    args : the command line (``args.sizes`` must be None: see :func:`evaluate_sizes`).
    env_overrides : env keyword arguments applied after ``args.env_kwargs`` (objects
        allowed, e.g. a ``ConvexPolygon`` ``domain`` or a ``Density``).

    Returns
    -------
    dict with ``summary`` (one row per policy: ``final_H_V_mean`` / ``_std``, ``gap``,
    ``gap_pct``, ``S``, ``episode_return_mean`` / ``_std``, ``steps_to_1pct_mean``,
    ``wall_s`` and, when sensed, ``normalized_cost_*`` and ``exploration_ratio_*``),
    ``runs`` (one row per policy and seed), ``H_star``, ``models`` (label, path, kind),
    ``label`` (the first model's), ``S_over_S_lloyd`` per model, ``curves_mean``, ``times``
    and ``out_files``.
    """
    if args.sizes is not None:
        raise ValueError("evaluate_policy scores one n; use evaluate_sizes for --sizes")
    from baselines.optimal import optimal_cost
    from baselines.rollout import rollout
    from coverage_env import voronoi_coverage_v0

    paths, names, labels = _check_args(args)
    overrides = _parse_overrides(args.env_kwargs)
    objects = dict(env_overrides or {})
    policies = [_locate(p, lab, True if rl else None) for (p, rl), lab in zip(paths, labels)]
    out = check_output_dir(args.out if args.out else default_out(policies[0].label))
    taken = [pol.label for pol in policies]
    dup = sorted(
        {x for x in taken if taken.count(x) > 1}
        | (
            set(taken)
            & set(names or reference_controllers("full") + reference_controllers("sensed"))
        )
    )
    if dup:
        raise ValueError(f"policy labels {dup} repeat or name a controller; pass --label")
    kwargs = [_eval_kwargs(pol.env_kwargs, args, overrides, objects) for pol in policies]
    for pol, kw in zip(policies, kwargs):
        check_env_kwargs(kw, flag=f"the config.json of {str(pol.path)!r}")
    shared = {k: v for k, v in kwargs[0].items() if k not in OBSERVATION_KWARGS}
    for pol, kw in zip(policies[1:], kwargs[1:]):
        other = {k: v for k, v in kw.items() if k not in OBSERVATION_KWARGS}
        if other != shared:
            diff = sorted(k for k in set(shared) | set(other) if shared.get(k) != other.get(k))
            raise ValueError(
                f"the env of {pol.label!r} differs from {policies[0].label!r}'s in {diff}, "
                "not only in observation options: score them separately or set them with "
                "--env-kwargs / --n-agents"
            )
    for pol in policies:
        pol.model = _load_model(pol.path, pol.kind)

    probes = []
    for pol, kw in zip(policies, kwargs):
        probe = voronoi_coverage_v0.parallel_env(**kw)
        if pol.kind == "lpac":
            pol.model.check_env(probe)
            probes.append(probe)
            continue
        space = probe.observation_space(probe.possible_agents[0])
        wanted = pol.model.observation_space
        if space.shape is None or wanted.shape is None:  # a Dict space on either side
            if type(space) is not type(wanted) or space != wanted:
                raise ValueError(
                    f"the policy {pol.label!r} takes {_describe_space(wanted)}; its env "
                    f"(observation={kw.get('observation', 'flat')!r}) gives "
                    f"{_describe_space(space)}: set the env's observation option to the "
                    "one the policy was trained with (--env-kwargs)"
                )
        elif space.shape != wanted.shape:
            raise ValueError(
                f"the policy {pol.label!r} takes observations of shape "
                f"{wanted.shape}, its env gives {space.shape}"
            )
        probes.append(probe)
    probe = probes[0]
    n = len(probe.possible_agents)
    ecfg = probe.config
    sensed = bool(probe.task.knowledge.sensed)
    if not names:
        names = list(reference_controllers("sensed" if sensed else "full"))
    controllers = [make_controller(c) for c in names]
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    t0 = time.perf_counter()
    if probe.task.density_sampler is not None:
        h_star = math.nan  # a new density every episode: no single H*
    else:
        t_opt = 0.0 if ecfg.density.is_static else probe.max_cycles * ecfg.dt
        h_star = float(
            optimal_cost(ecfg.domain, ecfg.density, n, t=t_opt, n_starts=args.optimal_starts).cost
        )
    h_star_s = time.perf_counter() - t0
    for pr in probes:
        pr.close()

    bar = _progress(args.progress, (len(policies) + len(names)) * len(seeds), f"eval n={n}")
    runs: list[dict[str, Any]] = []
    curves: dict[str, NDArray[np.float64]] = {}
    wall: dict[str, float] = {}
    times = np.zeros(0)
    plan: list[tuple[str, Any, dict[str, Any]]] = [
        (pol.label, pol.model, kw) for pol, kw in zip(policies, kwargs)
    ] + [(c.name, c, kwargs[0]) for c in controllers]
    for label, actor, kw in plan:
        env: Any = ObservationTap(voronoi_coverage_v0.parallel_env(**kw))
        if isinstance(actor, Controller):
            ctrl = actor
        elif hasattr(actor, "controller"):  # a policy of the whole team (training.lpac)
            ctrl = actor.controller(env, label)
        else:
            ctrl = PolicyController(actor, env, label)
        series = []
        t1 = time.perf_counter()
        for s in seeds:
            r = rollout(env, ctrl, seed=s)
            alive_any = r.alive[1:].any(axis=0) | r.alive[0]
            row = {
                "policy": label,
                "seed": s,
                "final_cost": r.final_cost,
                "episode_return": float(np.mean(r.rewards.sum(axis=0)[alive_any])),
                "covering_radius": float(r.covering_radius[-1]),
                "steps_to_1pct": r.steps_to_within(0.01),
            }
            if sensed:
                c0 = float(r.cost[0])
                row["normalized_cost"] = r.final_cost / c0 if c0 > 0 else math.nan
                row["exploration_ratio"] = float(env.exploration_ratio)
            runs.append(row)
            series.append(r.cost)
            if r.times.size > times.size:
                times = r.times
            if bar is not None:
                bar.set_postfix_str(label)
                bar.update(1)
        wall[label] = time.perf_counter() - t1
        width = max(c.size for c in series)
        curves[label] = np.array([np.pad(c, (0, width - c.size), mode="edge") for c in series])
        env.close()
    if bar is not None:
        bar.close()

    summary = _summarise(runs, [p[0] for p in plan], h_star, wall, sensed)
    s_of = {row["policy"]: row["S"] for row in summary}
    ratio = {
        pol.label: (s_of[pol.label] / s_of["lloyd"]) if "lloyd" in s_of else math.nan
        for pol in policies
    }
    result = {
        "model": str(policies[0].path),
        "label": policies[0].label,
        "models": [
            {
                "label": p.label,
                "path": str(p.path),
                "kind": p.kind,
                "trained_n_agents": p.env_kwargs.get("n_agents"),
                "trained_sizes": p.trained_sizes,
            }
            for p in policies
        ],
        "env_kwargs": kwargs[0],
        "n_agents": n,
        "trained_n_agents": policies[0].env_kwargs.get("n_agents"),
        "seeds": seeds,
        "H_star": h_star,
        "H_star_s": round(h_star_s, 2),
        "sensed": sensed,
        "summary": summary,
        "S_over_S_lloyd": ratio,
        "S_ppo_over_S_lloyd": ratio[policies[0].label],
        "runs": runs,
        "times": times.tolist(),
        "curves_mean": {p: c.mean(axis=0).tolist() for p, c in curves.items()},
    }
    out.mkdir(parents=True, exist_ok=True)
    stem = f"eval__{kwargs[0].get('scenario', 'env')}__n{n}"
    write_json(out / f"{stem}.json", result)  # null where a value is undefined
    with open(out / f"{stem}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(runs[0]))
        w.writeheader()
        w.writerows(runs)
    written = ["json", "csv"]
    if args.plot:
        title = f"{kwargs[0].get('scenario')} n={n}"
        _plot(times, curves, h_star, out / f"{stem}.png", title, {p.label for p in policies})
        written.append("png")
    result["out_files"] = [str(out / f"{stem}.{ext}") for ext in written]
    return result


def _describe_space(space: Any) -> str:
    """A space in words: ``flat observations of shape (87,)`` or ``dict observations with
    keys [...]``."""
    if space.shape is not None:
        return f"flat observations of shape {space.shape}"
    keys = list(getattr(space, "spaces", {}) or {})
    return f"dict observations with keys {keys}"


def default_out(label: str) -> Path:
    """``results/evaluate/<label>``: where scores go without ``--out`` (never the model's
    own folder, which may be a shipped, tracked one)."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label) or "policy"
    return RESULTS / "evaluate" / safe


def evaluate_sizes(args: Args, env_overrides: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """:func:`evaluate_policy` at each of ``args.sizes`` (or at ``args.n_agents``)."""
    if args.sizes is None:
        return [evaluate_policy(args, env_overrides)]
    try:
        sizes = [int(s) for s in _split(args.sizes)]
    except ValueError:
        raise ValueError(f"--sizes must be comma-separated integers, got {args.sizes!r}") from None
    if not sizes or min(sizes) < 1:
        raise ValueError(f"--sizes must list team sizes >= 1, got {args.sizes!r}")
    if args.n_agents is not None:
        raise ValueError("give --sizes or --n-agents, not both")
    _check_args(args)
    return [
        evaluate_policy(dataclasses.replace(args, sizes=None, n_agents=n), env_overrides)
        for n in sizes
    ]


def _progress(enabled: bool, total: int, desc: str) -> Any:
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # the RLlib venv has no tqdm: run without a bar
        return None
    return tqdm(total=total, desc=desc, unit="run")


def _summarise(
    runs: list[dict[str, Any]],
    labels: list[str],
    h_star: float,
    wall: dict[str, float],
    sensed: bool,
) -> list[dict[str, Any]]:
    h_mean = {
        p: float(np.mean([r["final_cost"] for r in runs if r["policy"] == p])) for p in labels
    }
    summary = []
    for p in labels:
        rows = [r for r in runs if r["policy"] == p]
        fc = np.array([r["final_cost"] for r in rows])
        rt = np.array([r["episode_return"] for r in rows])
        gap = (h_mean[p] - h_star) / h_star if math.isfinite(h_star) and h_star > 0 else math.nan
        row = {
            "policy": p,
            "final_H_V_mean": h_mean[p],
            "final_H_V_std": float(fc.std()),
            "gap": gap,
            "gap_pct": 100.0 * gap,
            "S": improvement_share(h_mean[p], h_mean["random"], h_star),
            "episode_return_mean": float(rt.mean()),
            "episode_return_std": float(rt.std()),
            "steps_to_1pct_mean": float(np.mean([r["steps_to_1pct"] for r in rows])),
            "wall_s": round(wall[p], 2),
        }
        if sensed:
            for key in ("normalized_cost", "exploration_ratio"):
                v = np.array([r[key] for r in rows])
                row[f"{key}_mean"], row[f"{key}_std"] = float(v.mean()), float(v.std())
        summary.append(row)
    return summary


def _plot(times, curves, h_star, path: Path, title: str, learned: set[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    for label, c in curves.items():
        t = times[: c.shape[1]]
        mean = c.mean(axis=0)
        ax.plot(t, mean, label=label, lw=2.2 if label in learned else 1.5)
        ax.fill_between(t, c.min(axis=0), c.max(axis=0), alpha=0.15)
    if math.isfinite(h_star):
        ax.axhline(h_star, ls="--", color="k", lw=1, label="H*")
    ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel("H_V")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _num(v: float, spec: str, suffix: str = "") -> str:
    return format(v, spec) + suffix if math.isfinite(v) else "n/a"


def _trained(result: dict[str, Any]) -> str:
    models = result.get("models") or []
    if not models:
        return str(result["trained_n_agents"])
    text = [",".join(map(str, m.get("trained_sizes") or [m["trained_n_agents"]])) for m in models]
    if len(models) == 1:
        return text[0]
    return "; ".join(f"{m['label']}: {t}" for m, t in zip(models, text))


def format_table(result: dict[str, Any]) -> str:
    """The summary of one n as a Markdown table."""
    sensed = bool(result.get("sensed"))
    h = result["H_star"]
    h_text = f"{h:.5g}" if math.isfinite(h) else "not computed (a new density every episode)"
    head = "| policy | final H_V (mean ± std) | gap to H* | S | episode return |"
    rule = "|---|---|---|---|---|"
    if sensed:
        head += " normalized cost | exploration ratio |"
        rule += "---|---|"
    head += " wall s |"
    rule += "---|"
    lines = [
        f"{result.get('env_kwargs', {}).get('scenario', '')}, n = {result['n_agents']} "
        f"(trained at n = {_trained(result)}), seeds "
        f"{result['seeds'][0]}..{result['seeds'][-1]}, H* = {h_text} "
        f"({result.get('H_star_s', math.nan):.1f} s)",
        "",
        head,
        rule,
    ]
    for row in result["summary"]:
        line = (
            f"| {row['policy']} | {row['final_H_V_mean']:.5g} ± {row['final_H_V_std']:.2g} | "
            f"{_num(row['gap_pct'], '.2f', ' %')} | {_num(row['S'], '.4f')} | "
            f"{row['episode_return_mean']:.2f} ± {row['episode_return_std']:.2f} |"
        )
        if sensed:
            line += (
                f" {row['normalized_cost_mean']:.4f} ± {row['normalized_cost_std']:.4f} |"
                f" {row['exploration_ratio_mean']:.3f} ± {row['exploration_ratio_std']:.3f} |"
            )
        lines.append(line + f" {row.get('wall_s', math.nan):.1f} |")
    ratios = [
        f"S({k}) / S(lloyd) = {v:.4f}"
        for k, v in result.get("S_over_S_lloyd", {}).items()
        if math.isfinite(v)
    ]
    if ratios:
        lines += ["", "; ".join(ratios)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(Args, argv)
    try:
        if args.torch_threads < 1:
            raise ValueError(f"--torch-threads must be >= 1, got {args.torch_threads}")
        import torch

        torch.set_num_threads(args.torch_threads)
        results = evaluate_sizes(args)
    except ValueError as e:
        usage_error(Args, e)
    for result in results:
        print(format_table(result))
        print("wrote " + ", ".join(result["out_files"]))
        print()
    return results


if __name__ == "__main__":
    main()
