"""Clone a scripted controller into the set policy of :mod:`training.policies` (DAgger).

Usage
-----
    python -m training.imitate --scenarios paper-fig1,uniform --sizes 8,16,32 --seed 0
    python -m training.imitate --help
    python -m training.imitate --policy lpac --scenarios lpac --seed 0   # CNN + GNN policy

``--policy set`` (the default) clones into the set policy below; ``--policy lpac`` hands the
rest of the command line to :mod:`training.lpac` (an LPAC-class CNN + GNN policy of the
partial-knowledge task; ``python -m training.imitate --policy lpac --help``).

The expert is a controller of :mod:`baselines.controllers` (``lloyd`` by default); its action
for each agent is what it outputs for that agent's ``env.agent_views()`` entry, and the
learner sees only the agent's flat observation. Data come from episodes over every
(scenario, team size) pair:

- round 0: the expert drives (plain behaviour cloning data);
- round r = 1 .. ``--dagger-rounds``: each agent's executed action at each step is the
  expert's with probability ``beta ** r`` and the current learner's (deterministic)
  otherwise; every visited state is labelled with the expert's action (DAgger, Ross et al.
  2011), so the learner also sees the states its own mistakes lead to.

After each round the policy is fitted on all data so far: the action head's mean to the
expert's action (``--loss relative``, the default: squared error weighted by
``1 / (|a_expert|^2 + delta^2)``, which weights the small actions near a centroidal
configuration, where the final cost is decided, as much as the saturated ones; or plain
``mse``), and the
value head to the discounted return of the episode's rewards (``--reward``; its loss is
divided by the return's variance; the critic has its own extractor, so this fit leaves the
actor untouched). The value head is a warm start for PPO only.

Episode seeds are ``10**6 * (seed + 1) + k`` (k counts episodes), never the evaluation
seeds 0..9 of ``training.evaluate`` and ``baselines.evaluate``.

Writes, in ``--out``:

- ``model.zip``: an SB3 PPO model (``PPO.load``; ``training.policies`` must be importable),
  so it is both a learned baseline (``python -m training.evaluate --model .../model.zip``)
  and PPO's warm start (``PPO.load(path, env=venv).learn(...)``). Its PPO hyperparameters are
  ``training.train_ppo``'s defaults;
- ``config.json``: these arguments, the env arguments (``env_kwargs``: the first scenario
  and size, as ``training.evaluate`` reads them), the exact command, wall times, data size
  and a validation on fresh episodes (the learner acting alone: correlation and R^2 of its
  actions with the expert's on the states it visits, its final H_V beside the expert's);
- ``imitation.csv``: the loss after each round and epoch.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from training.cli import (
    check_env_kwargs,
    check_run_dir,
    make_run_dir,
    parse_args,
    registry_choice,
    reward_choices,
    usage_error,
)
from training.policies import SetActorCriticPolicy, saturate

__all__ = ["Args", "Dataset", "collect_episode", "imitate", "action_agreement", "main"]

_SEED_BASE = 10**6


@dataclass
class Args:
    """Clone a scripted controller (DAgger) into the set policy; save an SB3 PPO model."""

    scenarios: str = "paper-fig1,uniform"
    """comma-separated scenarios the data come from"""
    sizes: str = "8,16,32"
    """comma-separated team sizes (every scenario with every size)"""
    expert: str = "lloyd"
    """controller of baselines.controllers to clone"""
    env_kwargs: str = '{"include_mass_centroid": true}'
    """extra env keyword arguments as a JSON object (observation options: the policy is
    built for them)"""
    reward: str = registry_choice("team", reward_choices)
    """reward kind of the saved env and of the value targets: {choices}"""
    max_cycles: int | None = None
    """episode length (none: the scenario's)"""
    episodes: int = 2
    """episodes per (scenario, size) in each round"""
    dagger_rounds: int = 3
    """DAgger rounds after the expert round (0: plain behaviour cloning)"""
    beta: float = 0.5
    """in DAgger round r the expert's action is executed with probability beta**r"""
    epochs: int = 10
    """passes over all data so far after each round"""
    batch_size: int = 512
    """minibatch size"""
    learning_rate: float = 1e-3
    """Adam learning rate at the start of each round (decays linearly to a tenth of it, in
    the last round to a hundredth)"""
    loss: str = "relative"
    """action loss: relative (squared error weighted by 1 / (|a_expert|^2 + delta^2)) or mse"""
    delta: float = 0.1
    """action scale of the relative loss"""
    value_coef: float = 0.5
    """weight of the (variance-normalised) value loss"""
    gamma: float = 0.99
    """discount of the value targets (and of the saved PPO model)"""
    log_std_init: float = -1.0
    """log standard deviation of the saved Gaussian policy (PPO's exploration)"""
    pooling: str = "attention"
    """set pooling of the policy: attention or mean"""
    embed_dim: int = 32
    """width of the element embeddings"""
    hidden: int = 64
    """hidden width of the policy's MLPs"""
    heads: int = 4
    """attention heads"""
    validation_episodes: int = 1
    """fresh episodes per (scenario, size) with the learner acting, for the report"""
    seed: int = 0
    """seed of torch, the DAgger coin flips and the episode seeds"""
    out: str = "runs/imitate"
    """output folder (model.zip, config.json, imitation.csv)"""
    overwrite: bool = False
    """replace a non-empty output folder"""
    torch_threads: int = 1
    """torch CPU threads"""
    progress: bool = True
    """print one line per round"""


def _csv_list(text: str, flag: str, conv: Any) -> list[Any]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise ValueError(f"{flag} must list at least one value, got {text!r}")
    try:
        return [conv(s) for s in items]
    except ValueError:
        raise ValueError(f"{flag}: cannot read {text!r}") from None


@dataclass
class Dataset:
    """Observations (N, D) float32, expert actions (N, 2), discounted returns (N,)."""

    obs: NDArray[np.float32]
    actions: NDArray[np.float32]
    returns: NDArray[np.float32]

    @classmethod
    def empty(cls, dim: int) -> Dataset:
        z = np.zeros
        return cls(z((0, dim), np.float32), z((0, 2), np.float32), z(0, np.float32))

    def extend(self, other: Dataset) -> Dataset:
        return Dataset(
            np.concatenate([self.obs, other.obs]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.returns, other.returns]).astype(np.float32),
        )

    def __len__(self) -> int:
        return int(self.obs.shape[0])


def _discounted(rewards: NDArray[np.float64], gamma: float) -> NDArray[np.float64]:
    """Return-to-go along axis 0 of (T, n) rewards."""
    out = np.zeros_like(rewards)
    acc = np.zeros(rewards.shape[1:])
    for t in range(rewards.shape[0] - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out


def _policy_actions(policy: Any, obs: NDArray[np.float32]) -> NDArray[np.float32]:
    import torch

    with torch.no_grad():
        mean = _forward(policy, torch.as_tensor(obs), value=False)[0]
    return np.clip(mean.numpy(), -1.0, 1.0).astype(np.float32)


def _forward(policy: Any, obs: Any, value: bool = True) -> tuple[Any, Any]:
    """Mean action (B, 2) and value (B,) of an SB3 ActorCriticPolicy (value None when not
    asked for and the critic has its own extractor)."""
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(policy.extract_features(obs))
    else:
        latent_pi = policy.mlp_extractor.forward_actor(policy.pi_features_extractor(obs))
        latent_vf = (
            policy.mlp_extractor.forward_critic(policy.vf_features_extractor(obs))
            if value
            else None
        )
    mean = policy.action_net(latent_pi)
    if isinstance(policy, SetActorCriticPolicy):
        mean = saturate(mean)
    return mean, None if latent_vf is None else policy.value_net(latent_vf).squeeze(-1)


def collect_episode(
    env_kwargs: dict[str, Any],
    expert: Any,
    seed: int,
    *,
    policy: Any = None,
    expert_prob: float = 1.0,
    rng: np.random.Generator | None = None,
    gamma: float = 0.99,
) -> tuple[Dataset, dict[str, Any]]:
    """One episode; every visited (agent, step) is labelled with the expert's action.

    Parameters
    ----------
    env_kwargs : arguments of ``voronoi_coverage_v0.parallel_env``.
    expert : a baselines ``Controller`` (acts on ``env.agent_views()``).
    seed : reset seed of the env (and of the expert).
    policy : an SB3 ``ActorCriticPolicy``; each agent executes its deterministic action
        with probability ``1 - expert_prob`` (needs ``rng``), the expert's otherwise.
    gamma : discount of the returns.

    Returns
    -------
    (Dataset, stats) with stats ``final_cost`` (H_V at the end), ``steps``, and, when the
    policy acted, the learner's actions as ``learner_actions`` (N, 2).
    """
    from coverage_env import voronoi_coverage_v0

    if policy is not None and expert_prob < 1.0 and rng is None:
        raise ValueError("a mixed rollout needs rng")
    env = voronoi_coverage_v0.parallel_env(**env_kwargs)
    expert.bind(env)
    expert.reset(seed)
    obs, infos = env.reset(seed=seed)
    agents = list(env.possible_agents)
    obs_l, act_l, rew_l, learn_l = [], [], [], []
    cost = math.nan
    while env.agents:
        live = list(env.agents)
        if live != agents:
            raise ValueError("imitation needs a fixed team (no agent failures)")
        o = np.stack([obs[a] for a in agents]).astype(np.float32)
        ex = expert.act(env.agent_views())
        e = np.stack([np.asarray(ex[a], dtype=np.float32) for a in agents])
        run = e
        if policy is not None and expert_prob < 1.0:
            la = _policy_actions(policy, o)
            learn_l.append(la)
            assert rng is not None
            use_expert = rng.random(len(agents)) < expert_prob
            run = np.where(use_expert[:, None], e, la)
        obs, rewards, _, _, infos = env.step({a: run[k] for k, a in enumerate(agents)})
        obs_l.append(o)
        act_l.append(e)
        rew_l.append([float(rewards[a]) for a in agents])
        cost = float(infos[agents[0]]["cost"])
    env.close()
    ret = _discounted(np.array(rew_l, dtype=np.float64), gamma)
    data = Dataset(np.concatenate(obs_l), np.concatenate(act_l), ret.reshape(-1).astype(np.float32))
    stats: dict[str, Any] = {"final_cost": cost, "steps": len(obs_l)}
    if learn_l:
        stats["learner_actions"] = np.concatenate(learn_l)
    return data, stats


def action_agreement(pred: NDArray[np.floating], target: NDArray[np.floating]) -> dict:
    """Pearson correlation (all components), R^2 and mean squared error of ``pred``
    against ``target`` (both (N, 2))."""
    p = np.asarray(pred, dtype=np.float64).ravel()
    t = np.asarray(target, dtype=np.float64).ravel()
    if p.shape != t.shape or p.size < 2:
        raise ValueError(f"need two arrays of the same shape, got {pred.shape}, {target.shape}")
    sst = float(np.sum((t - t.mean()) ** 2))
    sse = float(np.sum((p - t) ** 2))
    corr = float(np.corrcoef(p, t)[0, 1]) if p.std() > 0 and t.std() > 0 else math.nan
    return {
        "correlation": corr,
        "r2": 1.0 - sse / sst if sst > 0 else math.nan,
        "mse": sse / p.size,
    }


def _fit(
    policy: Any,
    data: Dataset,
    args: Args,
    rng: np.random.Generator,
    optimizer: Any,
    log: list[dict[str, Any]],
    round_: int,
    final_lr_fraction: float = 0.1,
) -> None:
    import torch

    obs = torch.as_tensor(data.obs)
    act = torch.as_tensor(data.actions)
    ret = torch.as_tensor(data.returns, dtype=torch.float32)
    r_mean = float(ret.mean())
    r_var = max(float(ret.var()) if len(data) > 1 else 1.0, 1e-8)
    if args.loss == "relative":
        weight = 1.0 / (act.pow(2).sum(-1) + args.delta**2)
        weight = weight / weight.mean()
    else:
        weight = torch.ones(len(data))
    n = len(data)
    policy.train()
    for epoch in range(args.epochs):
        # the learning rate decays linearly to final_lr_fraction of it over the round
        frac = epoch / max(args.epochs - 1, 1)
        for group in optimizer.param_groups:
            group["lr"] = args.learning_rate * (1.0 - (1.0 - final_lr_fraction) * frac)
        perm = torch.as_tensor(rng.permutation(n))
        tot_a = tot_v = 0.0
        for start in range(0, n, args.batch_size):
            idx = perm[start : start + args.batch_size]
            mean, value = _forward(policy, obs[idx], value=args.value_coef > 0)
            loss_a = (weight[idx] * (mean - act[idx]).pow(2).sum(-1)).mean()
            loss = loss_a
            loss_v = torch.zeros(())
            if value is not None:
                loss_v = ((value - ret[idx]).pow(2)).mean() / r_var
                loss = loss_a + args.value_coef * loss_v
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optimizer.step()
            tot_a += float(loss_a.detach()) * len(idx)
            tot_v += float(loss_v.detach()) * len(idx)
        log.append(
            {
                "round": round_,
                "epoch": epoch,
                "samples": n,
                "action_loss": tot_a / n,
                "value_loss": tot_v / n,
                "return_mean": r_mean,
            }
        )
    policy.eval()


def _check(args: Args) -> tuple[list[str], list[int], dict[str, Any]]:
    from baselines.controllers import make_controller

    scenarios = _csv_list(args.scenarios, "--scenarios", str)
    sizes = _csv_list(args.sizes, "--sizes", int)
    if min(sizes) < 1:
        raise ValueError(f"--sizes must be positive team sizes, got {args.sizes!r}")
    for name in ("episodes", "epochs", "batch_size", "torch_threads", "embed_dim", "hidden"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    for name in ("dagger_rounds", "validation_episodes", "seed"):
        if getattr(args, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if not (0.0 <= args.beta <= 1.0):
        raise ValueError(f"--beta must be in [0, 1], got {args.beta}")
    if args.loss not in ("mse", "relative"):
        raise ValueError(f"--loss must be mse or relative, got {args.loss!r}")
    if not (args.delta > 0 and math.isfinite(args.delta)):
        raise ValueError(f"--delta must be a positive number, got {args.delta}")
    if not (args.learning_rate > 0 and math.isfinite(args.learning_rate)):
        raise ValueError(f"--learning-rate must be positive, got {args.learning_rate}")
    if not (args.value_coef >= 0 and math.isfinite(args.value_coef)):
        raise ValueError(f"--value-coef must be >= 0, got {args.value_coef}")
    if not (0 < args.gamma <= 1):
        raise ValueError(f"--gamma must be in (0, 1], got {args.gamma}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise ValueError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    if args.pooling not in ("attention", "mean"):
        raise ValueError(f"--pooling must be attention or mean, got {args.pooling!r}")
    if args.pooling == "attention" and args.embed_dim % args.heads:
        raise ValueError(f"--embed-dim {args.embed_dim} must be a multiple of --heads {args.heads}")
    try:
        extra = json.loads(args.env_kwargs)
    except json.JSONDecodeError as e:
        raise ValueError(f"--env-kwargs is not valid JSON ({e}): {args.env_kwargs!r}") from None
    if not isinstance(extra, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    for key in ("scenario", "n_agents"):
        if key in extra:
            raise ValueError(f"--env-kwargs must not set {key!r}; use --scenarios / --sizes")
    base = {**extra, "reward": args.reward}
    if args.max_cycles is not None:
        base["max_cycles"] = args.max_cycles
    make_controller(args.expert)  # a clear error for an unknown name
    dims = set()
    for sc in scenarios:
        for n in sizes:
            check_env_kwargs({**base, "scenario": sc, "n_agents": n})
            dims.add(_obs_dim({**base, "scenario": sc, "n_agents": n}))
    if len(dims) != 1:
        raise ValueError(f"the scenarios give observations of different lengths {sorted(dims)}")
    return scenarios, sizes, base


def _obs_dim(env_kwargs: dict[str, Any]) -> int:
    """The length of the flat observation the set policy reads.

    Raises
    ------
    ValueError
        Naming the ``observation`` option, when the env's observations are not the flat
        vector (``"dict"``, ``"maps"``, ``"maps_flat"``: the set policy reads the vector's
        layout only; ``--policy lpac`` learns from the maps).
    """
    from coverage_env import voronoi_coverage_v0

    mode = env_kwargs.get("observation", "flat")
    if mode != "flat":
        raise ValueError(
            f"--policy set reads the flat observation vector; --env-kwargs gives "
            f"observation={mode!r}: leave observation out (or 'flat'), or use --policy lpac "
            "for the egocentric maps"
        )
    env = voronoi_coverage_v0.parallel_env(**env_kwargs)
    shape = env.observation_space(env.possible_agents[0]).shape
    env.close()
    if shape is None or len(shape) != 1:
        raise ValueError(
            f"--policy set reads a flat observation vector; the env of {env_kwargs} gives "
            f"observations of shape {shape}"
        )
    return int(shape[0])


def make_model(args: Args, env_kwargs: dict[str, Any]) -> Any:
    """An untrained SB3 PPO model with the set policy for the env of ``env_kwargs``
    (``training.train_ppo``'s PPO defaults, this run's seed, gamma and log-std)."""
    from stable_baselines3 import PPO

    from coverage_env import voronoi_coverage_v0
    from coverage_env.wrappers.sb3_vector import make_vec_env
    from training.policies import attention_policy_kwargs

    probe = voronoi_coverage_v0.parallel_env(**env_kwargs)
    kwargs = attention_policy_kwargs(
        probe.config.observation,
        embed_dim=args.embed_dim,
        hidden=args.hidden,
        heads=args.heads,
        pooling=args.pooling,
        log_std_init=args.log_std_init,
    )
    probe.close()
    venv = make_vec_env(1, **env_kwargs)
    return PPO(
        SetActorCriticPolicy,
        venv,
        learning_rate=3e-4,
        n_steps=256,
        batch_size=1024,
        n_epochs=5,
        gamma=args.gamma,
        policy_kwargs=kwargs,
        seed=args.seed,
        device="cpu",
    )


def imitate(args: Args, argv: list[str] | None = None) -> Path:
    """Run the imitation with ``args``; return the output folder (model.zip, config.json).
    ``argv`` (default: ``sys.argv[1:]``) is recorded as the command."""
    scenarios, sizes, base = _check(args)
    out = check_run_dir(str(Path(args.out).parent), Path(args.out).name, args.overwrite)
    import torch

    from baselines.controllers import make_controller

    torch.set_num_threads(args.torch_threads)
    make_run_dir(out, args.overwrite)
    print(f"output folder: {out}", flush=True)
    t_start = time.perf_counter()
    first = {**base, "scenario": scenarios[0], "n_agents": sizes[0]}
    model = make_model(args, first)
    policy = model.policy
    policy.eval()
    optimizer = torch.optim.Adam(policy.parameters(), lr=args.learning_rate)
    rng = np.random.default_rng(args.seed)
    expert = make_controller(args.expert)
    data = Dataset.empty(int(model.observation_space.shape[0]))
    log: list[dict[str, Any]] = []
    episode = 0
    t_collect = t_fit = 0.0
    rounds: list[dict[str, Any]] = []
    for r in range(args.dagger_rounds + 1):
        p_expert = 1.0 if r == 0 else args.beta**r
        t0 = time.perf_counter()
        costs: list[float] = []
        for sc in scenarios:
            for n in sizes:
                for _ in range(args.episodes):
                    seed = _SEED_BASE * (args.seed + 1) + episode
                    episode += 1
                    d, st = collect_episode(
                        {**base, "scenario": sc, "n_agents": n},
                        expert,
                        seed,
                        policy=policy if r > 0 else None,
                        expert_prob=p_expert,
                        rng=rng,
                        gamma=args.gamma,
                    )
                    data = data.extend(d)
                    costs.append(st["final_cost"])
        t1 = time.perf_counter()
        last = r == args.dagger_rounds
        _fit(policy, data, args, rng, optimizer, log, r, 0.01 if last else 0.1)
        t2 = time.perf_counter()
        t_collect += t1 - t0
        t_fit += t2 - t1
        rounds.append(
            {
                "round": r,
                "expert_prob": p_expert,
                "samples": len(data),
                "collect_s": round(t1 - t0, 1),
                "fit_s": round(t2 - t1, 1),
                "action_loss": log[-1]["action_loss"],
            }
        )
        if args.progress:
            print(
                f"round {r}: expert p={p_expert:.3f}, {len(data)} samples, action loss "
                f"{log[-1]['action_loss']:.4g}, value loss {log[-1]['value_loss']:.4g} "
                f"(collect {t1 - t0:.0f} s, fit {t2 - t1:.0f} s)",
                flush=True,
            )
    wall_train = time.perf_counter() - t_start
    validation = []
    for sc in scenarios:
        for n in sizes:
            for _ in range(args.validation_episodes):
                seed = _SEED_BASE * (args.seed + 1) + episode
                episode += 1
                kw = {**base, "scenario": sc, "n_agents": n}
                d, st = collect_episode(
                    kw, expert, seed, policy=policy, expert_prob=0.0, rng=rng, gamma=args.gamma
                )
                _, st_e = collect_episode(kw, expert, seed, gamma=args.gamma)
                validation.append(
                    {
                        "scenario": sc,
                        "n_agents": n,
                        "seed": seed,
                        **action_agreement(st["learner_actions"], d.actions),
                        "final_cost_learner": st["final_cost"],
                        "final_cost_expert": st_e["final_cost"],
                    }
                )
    model.save(out / "model.zip")
    with open(out / "imitation.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(log[0]))
        w.writeheader()
        w.writerows(log)
    config = {
        "args": asdict(args),
        "algorithm": "imitation (DAgger) of " + args.expert,
        "policy": "training.policies.CoverageSetExtractor",
        "env_kwargs": first,
        "scenarios": scenarios,
        "sizes": sizes,
        "episode_seeds": [_SEED_BASE * (args.seed + 1), _SEED_BASE * (args.seed + 1) + episode - 1],
        "samples": len(data),
        "rounds": rounds,
        "wall_time_s": round(wall_train, 1),
        "collect_time_s": round(t_collect, 1),
        "fit_time_s": round(t_fit, 1),
        "validation": validation,
        "command": "python -m training.imitate "
        + shlex.join(sys.argv[1:] if argv is None else argv),
        "versions": _versions(),
        "cpu_count": os.cpu_count(),
    }
    (out / "config.json").write_text(json.dumps(config, indent=2, default=str))
    return out


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for mod in ("numpy", "torch", "stable_baselines3", "gymnasium", "pettingzoo"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # pragma: no cover - informational only
            out[mod] = "?"
    return out


def main(argv: list[str] | None = None) -> Path:
    rest = list(sys.argv[1:] if argv is None else argv)
    if "--policy" in rest:  # --policy set (default) or lpac (training.lpac's command line)
        k = rest.index("--policy")
        choice = rest[k + 1] if k + 1 < len(rest) else ""
        if choice not in ("set", "lpac"):
            usage_error(Args, f"--policy must be 'set' or 'lpac', got {choice!r}")
        rest = rest[:k] + rest[k + 2 :]
        if choice == "lpac":
            from training.lpac import main as lpac_main

            return lpac_main(rest)
        argv = rest
    args = parse_args(Args, argv)
    try:
        out = imitate(args, argv)
    except ValueError as e:
        usage_error(Args, e)
    cfg = json.loads((out / "config.json").read_text())
    print(f"saved {out / 'model.zip'} ({cfg['samples']} samples, {cfg['wall_time_s']} s)")
    for v in cfg["validation"]:
        print(
            f"  {v['scenario']} n={v['n_agents']}: corr {v['correlation']:.3f}, "
            f"R^2 {v['r2']:.3f}, final H_V {v['final_cost_learner']:.5g} "
            f"(expert {v['final_cost_expert']:.5g})"
        )
    return out


if __name__ == "__main__":
    main()
