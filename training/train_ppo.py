"""Train one PPO policy shared by all agents (stable-baselines3) on a coverage scenario.

Every agent of every env copy is one slot of a :class:`~coverage_env.wrappers.sb3.SharedPolicyVecEnv`,
so one MLP policy acts for the whole team from each agent's local observation.

Usage
-----
    python -m training.train_ppo --scenario paper-fig1 --n-agents 8 --total-timesteps 2000000
    python -m training.train_ppo --policy attention --env-kwargs '{"include_mass_centroid": true}'
    python -m training.train_ppo --init-from training/models/lloyd_clone/model.zip \
        --env-kwargs '{"include_mass_centroid": true}' --reward difference
    python -m training.train_ppo --help

``--policy attention`` uses the set policy of :mod:`training.policies` (any team size);
``--init-from`` warm-starts PPO from a saved model, e.g. one cloned from Lloyd by
``python -m training.imitate``.

Every argument (the env's included: the env is built and reset once) is checked before the
run folder is created, and the run folder is printed first. ``--total-timesteps`` is rounded
up to whole rollouts (``n_steps`` x slots agent-steps; PPO trains no less), and the script
says so when it rounds. An existing non-empty run folder is never overwritten unless
``--overwrite`` is given.

Writes ``runs/{scenario}__ppo__{seed}__{unix time}/`` holding ``model.zip`` (the SB3 model),
``config.json`` (these arguments, the env arguments and library versions), ``episodes.csv``
(one row per finished episode of an env copy: agent-steps so far, mean episode return over
the copy's agents, final H_V, live agents at the end) and, if ``tensorboard`` is installed,
SB3's TensorBoard logs. ``python -m training.evaluate --model runs/.../model.zip`` scores it.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from training.cli import (
    check_env_kwargs,
    check_run_dir,
    make_run_dir,
    parse_args,
    registry_choice,
    reward_choices,
    rounded_budget,
    scenario_choices,
    usage_error,
)

__all__ = ["Args", "make_env_fn", "make_vec_env", "env_kwargs_from_args", "train", "main"]


@dataclass
class Args:
    """Train a parameter-shared PPO policy (stable-baselines3) on a coverage scenario."""

    scenario: str = registry_choice("paper-fig1", scenario_choices)
    """named scenario of coverage_env: {choices}"""
    n_agents: int = 8
    """number of agents per env copy"""
    reward: str = registry_choice("team", reward_choices)
    """reward kind of the env: {choices}"""
    max_cycles: int | None = None
    """episode length in steps (none: the scenario's default)"""
    env_kwargs: str = "{}"
    """extra env keyword arguments as a JSON object, e.g. '{"include_mass_centroid": true}'"""
    n_copies: int = 4
    """env copies stepped in one VecEnv (slots = n_copies * n_agents)"""
    mixed_n_agents: str = ""
    """comma-separated team sizes, one env copy each (e.g. 8,16,32): trains one policy on
    several team sizes at once through the dict bridge; overrides n_agents and n_copies"""
    vec_env: str = "auto"
    """SB3 bridge: batched (array path, coverage_env.vector; agent failures and arrivals with
    dead slots), dict (per-agent PettingZoo dicts) or auto (batched, dict for mixed sizes)"""
    total_timesteps: int = 1_000_000
    """training budget in agent-steps (one slot for one step), rounded up to whole rollouts
    (n_steps x slots)"""
    learning_rate: float = 3e-4
    """Adam learning rate"""
    n_steps: int = 256
    """steps per slot in one rollout (rollout size = n_steps * n_copies * n_agents)"""
    batch_size: int = 1024
    """minibatch size in agent-steps"""
    n_epochs: int = 5
    """passes over each rollout"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_range: float = 0.2
    """PPO clipping parameter"""
    ent_coef: float = 0.0
    """entropy bonus coefficient"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 0.5
    """gradient clipping norm"""
    log_std_init: float = -0.5
    """initial log standard deviation of the Gaussian policy"""
    net_arch: str = "64,64"
    """hidden layer sizes of policy and value MLPs, comma separated (--policy attention: of
    the value MLP only)"""
    policy: str = "mlp"
    """policy network: mlp (SB3 MlpPolicy on the flat observation) or attention
    (training.policies: a set policy over the cell's edges and the Voronoi neighbours,
    invariant to their order and number, for any team size)"""
    init_from: str | None = None
    """start from this SB3 PPO model.zip (e.g. written by training.imitate) instead of a
    fresh policy: its network (and its log-std) is kept, the PPO settings come from these
    arguments; its observation length must match the env's"""
    normalize_reward: bool = True
    """scale rewards by a running estimate of the return's std (VecNormalize, obs untouched)"""
    seed: int = 0
    """seed of torch, the policy and the env copies (copy c is reset with seed + c)"""
    torch_threads: int = 1
    """torch CPU threads"""
    runs_dir: str = "runs"
    """parent folder of the run directory"""
    run_name: str | None = None
    """run directory name (none: {scenario}__ppo__{seed}__{unix time})"""
    overwrite: bool = False
    """replace an existing run folder of the same name (default: refuse)"""
    checkpoint_every: int = 1_000_000
    """save model.zip every this many agent-steps during training (0: only at the end)"""
    tensorboard: bool = True
    """write TensorBoard logs when the tensorboard package is installed"""
    progress: bool = True
    """show a tqdm progress bar"""
    verbose: int = 0
    """SB3 verbosity (0 quiet, 1 training stats)"""


def _check(args: Args) -> tuple[dict[str, Any], list[int]]:
    """Validate every argument (the env's by building and resetting it); returns the env
    keyword arguments and the number of agents of each env copy."""
    positive = (
        "n_agents",
        "n_copies",
        "total_timesteps",
        "n_steps",
        "batch_size",
        "n_epochs",
        "torch_threads",
    )
    for name in positive:
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.checkpoint_every < 0:
        raise ValueError(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise ValueError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    if not (0 < args.gamma <= 1):
        raise ValueError(f"--gamma must be in (0, 1], got {args.gamma}")
    _check_ppo_numbers(args)
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.vec_env not in ("auto", "batched", "dict"):
        raise ValueError(f"--vec-env must be auto, batched or dict, got {args.vec_env!r}")
    if args.policy not in POLICIES:
        raise ValueError(f"--policy must be one of {', '.join(POLICIES)}, got {args.policy!r}")
    if args.init_from is not None and not Path(args.init_from).is_file():
        raise ValueError(f"--init-from {args.init_from!r} is not a file")
    _net_arch(args.net_arch)
    kwargs = env_kwargs_from_args(args)
    sizes = _mixed_sizes(args.mixed_n_agents)
    if sizes and args.vec_env == "batched":
        raise ValueError("--mixed-n-agents needs --vec-env dict or auto (copies differ in n)")
    if sizes:
        per_copy = [check_env_kwargs({**kwargs, "n_agents": k}) for k in sizes]
    else:
        per_copy = [check_env_kwargs(kwargs)] * args.n_copies
    if args.init_from is not None:
        _check_init_from(args.init_from, kwargs)
    return kwargs, per_copy


POLICIES = ("mlp", "attention")

# the PPO settings' ranges: (low, low included, high, high included); all must be finite
_PPO_RANGES = {
    "learning_rate": (0.0, True, math.inf, False),  # 0: evaluate a warm start unchanged
    "gae_lambda": (0.0, True, 1.0, True),
    "clip_range": (0.0, False, math.inf, False),
    "ent_coef": (0.0, True, math.inf, False),
    "vf_coef": (0.0, True, math.inf, False),
    "max_grad_norm": (0.0, False, math.inf, False),
    "log_std_init": (-math.inf, False, math.inf, False),
}


def _check_ppo_numbers(args: Args) -> None:
    """Every float PPO setting finite and in its range (``_PPO_RANGES``), named."""
    for name, (lo, lo_in, hi, hi_in) in _PPO_RANGES.items():
        v = getattr(args, name)
        flag = "--" + name.replace("_", "-")
        ok = math.isfinite(v) and (v >= lo if lo_in else v > lo) and (v <= hi if hi_in else v < hi)
        if not ok:
            left = "[" if lo_in else "("
            right = "]" if hi_in else ")"
            where = f"in {left}{lo:g}, {hi:g}{right}" if math.isfinite(lo) else "finite"
            raise ValueError(f"{flag} must be {where}, got {v}")


def _obs_config(env_kwargs: dict[str, Any]) -> Any:
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(**env_kwargs)
    cfg = env.config.observation
    shape = env.observation_space(env.possible_agents[0]).shape
    env.close()
    return cfg, shape


def _check_init_from(path: str, env_kwargs: dict[str, Any]) -> None:
    """The model at ``path`` loads and takes the env's observations."""
    from stable_baselines3 import PPO

    try:
        model = PPO.load(path, device="cpu")
    except Exception as e:  # a damaged or foreign zip: say which file
        raise ValueError(f"--init-from: cannot load the SB3 PPO model {path!r}: {e}") from None
    _, shape = _obs_config(env_kwargs)
    if model.observation_space.shape != shape:
        raise ValueError(
            f"--init-from {path!r} takes observations of shape {model.observation_space.shape}, "
            f"the env gives {shape} (pass the observation options it was trained with in "
            "--env-kwargs)"
        )


def _policy(args: Args, env_kwargs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """SB3 policy class (or name) and policy_kwargs for ``--policy``."""
    if args.policy == "attention":
        from training.policies import SetActorCriticPolicy, attention_policy_kwargs

        cfg, _ = _obs_config(env_kwargs)
        kwargs = attention_policy_kwargs(
            cfg, value_arch=tuple(_net_arch(args.net_arch)), log_std_init=args.log_std_init
        )
        return SetActorCriticPolicy, kwargs
    return "MlpPolicy", {"net_arch": _net_arch(args.net_arch), "log_std_init": args.log_std_init}


def _net_arch(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--net-arch must be comma-separated ints, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise ValueError(f"--net-arch must list positive layer sizes, got {text!r}")
    return sizes


def env_kwargs_from_args(args: Any) -> dict[str, Any]:
    """Keyword arguments of ``voronoi_coverage_v0.parallel_env`` for these arguments."""
    try:
        extra = json.loads(args.env_kwargs)
    except json.JSONDecodeError as e:
        raise ValueError(f"--env-kwargs is not valid JSON ({e}): {args.env_kwargs!r}") from None
    if not isinstance(extra, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    kwargs: dict[str, Any] = {
        "scenario": args.scenario,
        "n_agents": args.n_agents,
        "reward": args.reward,
    }
    if args.max_cycles is not None:
        kwargs["max_cycles"] = args.max_cycles
    for key in ("failure_schedule", "arrival_schedule"):
        schedule = extra.get(key)
        if isinstance(schedule, dict):
            # JSON object keys are strings; the env counts steps with ints.
            try:
                extra[key] = {int(k): v for k, v in schedule.items()}
            except ValueError:
                raise ValueError(
                    f"--env-kwargs {key} keys must be step numbers, got {list(schedule)}"
                ) from None
    kwargs.update(extra)
    return kwargs


def _mixed_sizes(text: str) -> list[int]:
    if not text.strip():
        return []
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--mixed-n-agents must be comma-separated ints, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise ValueError(f"--mixed-n-agents must list positive team sizes, got {text!r}")
    return sizes


def make_vec_env(vec_env: str, env_kwargs: dict[str, Any], n_copies: int) -> Any:
    """The SB3 parameter-sharing VecEnv of ``n_copies`` envs built from ``env_kwargs``.

    ``vec_env="batched"`` steps the copies together on arrays
    (:class:`~coverage_env.wrappers.sb3_vector.BatchedSharedPolicyVecEnv`, agent failures and
    arrivals included); ``"dict"`` steps PettingZoo envs one by one
    (:class:`~coverage_env.wrappers.sb3.SharedPolicyVecEnv`); ``"auto"`` picks batched. Both
    train the same model from the same seed.
    """
    if vec_env == "auto":
        vec_env = "batched"
    if vec_env == "batched":
        from coverage_env.wrappers.sb3_vector import make_vec_env as make_batched

        return make_batched(n_copies, **env_kwargs)
    if vec_env == "dict":
        from coverage_env.wrappers.sb3 import SharedPolicyVecEnv

        return SharedPolicyVecEnv([make_env_fn(env_kwargs)] * n_copies)
    raise ValueError(f"vec_env must be auto, batched or dict, got {vec_env!r}")


def make_env_fn(env_kwargs: dict[str, Any]):
    """A zero-argument constructor of the PettingZoo parallel env with ``env_kwargs``."""
    from coverage_env import voronoi_coverage_v0

    def make() -> Any:
        return voronoi_coverage_v0.parallel_env(**env_kwargs)

    return make


def _episode_callback(
    csv_path: Path,
    venv: Any,
    total: int,
    progress: bool,
    checkpoint_every: int = 0,
    checkpoint_path: Path | None = None,
):
    """SB3 callback: one CSV row per finished copy episode, a tqdm bar, periodic saves."""
    from stable_baselines3.common.callbacks import BaseCallback

    copy_slots = [
        [i for i, (c, _) in enumerate(venv.slot_agents) if c == copy]
        for copy in range(venv.n_copies)
    ]

    class EpisodeLogger(BaseCallback):
        def _on_training_start(self) -> None:
            self._file = open(csv_path, "w", newline="")  # noqa: SIM115
            self._writer = csv.writer(self._file)
            self._writer.writerow(
                ["agent_steps", "copy", "episode_return", "episode_length", "final_H_V", "n_alive"]
            )
            self._returns: list[list[float]] = [[] for _ in copy_slots]
            self._last: tuple[float, float] | None = None
            self._next_checkpoint = checkpoint_every
            self._bar = None
            if progress:
                from tqdm.auto import tqdm

                self._bar = tqdm(total=total, unit="agent-step", smoothing=0.05)

        def _on_step(self) -> bool:
            infos = self.locals["infos"]
            dones = self.locals["dones"]
            for c, slots in enumerate(copy_slots):
                for i in slots:
                    ep = infos[i].get("episode")
                    if ep is not None:
                        self._returns[c].append(float(ep["r"]))
                if all(dones[i] for i in slots):
                    alive = [i for i in slots if "episode" in infos[i]]
                    h_v = float("nan")
                    for i in alive:
                        if "cost" in infos[i]:
                            h_v = float(infos[i]["cost"])
                            break
                    rets = self._returns[c]
                    ret = float(np.mean(rets)) if rets else float("nan")
                    length = max((int(infos[i]["episode"]["l"]) for i in alive), default=0)
                    self._writer.writerow(
                        [self.num_timesteps, c, f"{ret:.6g}", length, f"{h_v:.6g}", len(alive)]
                    )
                    self._file.flush()
                    self._returns[c] = []
                    self._last = (ret, h_v)
            due = checkpoint_every and self.num_timesteps >= self._next_checkpoint
            if due and checkpoint_path is not None:
                self.model.save(checkpoint_path)
                self._next_checkpoint += checkpoint_every
            if self._bar is not None:
                self._bar.update(self.training_env.num_envs)
                if self._last is not None:
                    self._bar.set_postfix(ret=f"{self._last[0]:.2f}", H_V=f"{self._last[1]:.4g}")
            return True

        def _on_training_end(self) -> None:
            self._file.close()
            if self._bar is not None:
                self._bar.close()

    return EpisodeLogger()


def train(args: Args) -> Path:
    """Train with ``args``; return the run directory (holds model.zip and config.json)."""
    env_kwargs, per_copy = _check(args)
    scenario = env_kwargs.get("scenario", args.scenario)
    run_name = args.run_name or f"{scenario}__ppo__{args.seed}__{int(time.time())}"
    run_dir = check_run_dir(args.runs_dir, run_name, args.overwrite)
    rollout = args.n_steps * sum(per_copy)
    budget = rounded_budget(args.total_timesteps, rollout)
    print(f"run folder: {run_dir}", flush=True)
    if budget != args.total_timesteps:
        print(
            f"--total-timesteps {args.total_timesteps} rounded up to {budget}: PPO trains whole "
            f"rollouts of {rollout} agent-steps (--n-steps {args.n_steps} x {sum(per_copy)} "
            "slots)",
            flush=True,
        )
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(args.torch_threads)
    make_run_dir(run_dir, args.overwrite)

    sizes = _mixed_sizes(args.mixed_n_agents)
    if sizes:
        from coverage_env.wrappers.sb3 import SharedPolicyVecEnv

        env_kwargs["n_agents"] = sizes[0]
        venv = SharedPolicyVecEnv([make_env_fn({**env_kwargs, "n_agents": k}) for k in sizes])
    else:
        venv = make_vec_env(args.vec_env, env_kwargs, args.n_copies)
    train_env: Any = venv
    if args.normalize_reward:
        train_env = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=args.gamma)

    tb_dir = None
    if args.tensorboard and importlib.util.find_spec("tensorboard") is not None:
        tb_dir = str(run_dir / "tb")
    assert venv.num_envs == sum(per_copy), (venv.num_envs, per_copy)
    batch_size = min(args.batch_size, rollout)
    ppo_kwargs: dict[str, Any] = {
        "learning_rate": args.learning_rate,
        "n_steps": args.n_steps,
        "batch_size": batch_size,
        "n_epochs": args.n_epochs,
        "gamma": args.gamma,
        "gae_lambda": args.gae_lambda,
        "clip_range": args.clip_range,
        "ent_coef": args.ent_coef,
        "vf_coef": args.vf_coef,
        "max_grad_norm": args.max_grad_norm,
        "tensorboard_log": tb_dir,
        "seed": args.seed,
        "device": "cpu",
        "verbose": args.verbose,
    }
    if args.init_from is not None:
        # the saved network (and log-std) is kept; PPO's settings are these arguments
        model = PPO.load(args.init_from, env=train_env, **ppo_kwargs)
        model.set_random_seed(args.seed)
    else:
        policy, policy_kwargs = _policy(args, env_kwargs)
        model = PPO(policy, train_env, policy_kwargs=policy_kwargs, **ppo_kwargs)
    config = {
        "args": dataclasses.asdict(args),
        "env_kwargs": env_kwargs,
        "algorithm": "PPO",
        "vec_env": type(venv).__name__,
        "n_slots": venv.num_envs,
        "n_agents_per_copy": per_copy,
        "rollout_agent_steps": rollout,
        "total_timesteps_requested": args.total_timesteps,
        "total_timesteps": budget,
        "command": " ".join([os.path.basename(sys.executable), "-m", "training.train_ppo"]),
        "argv": sys.argv[1:],
        "versions": _versions(),
    }
    (run_dir / "config.json").write_text(json.dumps(config, indent=2, default=str))
    callback = _episode_callback(
        run_dir / "episodes.csv",
        venv,
        budget,
        args.progress,
        checkpoint_every=args.checkpoint_every,
        checkpoint_path=run_dir / "model.zip",
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=budget, callback=callback, tb_log_name="ppo")
    wall = time.perf_counter() - t0
    model.save(run_dir / "model.zip")
    config["wall_time_s"] = round(wall, 1)
    config["agent_steps"] = int(model.num_timesteps)
    config["agent_steps_per_s"] = round(model.num_timesteps / wall, 1)
    config["dead_slot_fraction"] = venv.dead_fraction
    (run_dir / "config.json").write_text(json.dumps(config, indent=2, default=str))
    train_env.close()
    return run_dir


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for mod in ("numpy", "torch", "stable_baselines3", "gymnasium", "pettingzoo"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # pragma: no cover - informational only
            out[mod] = "?"
    return out


def main(argv: list[str] | None = None) -> Path:
    args = parse_args(Args, argv)
    try:
        run_dir = train(args)
    except ValueError as e:
        usage_error(Args, e)
    cfg = json.loads((run_dir / "config.json").read_text())
    print(
        f"saved {run_dir / 'model.zip'}  ({cfg['agent_steps']} agent-steps in "
        f"{cfg['wall_time_s']} s, {cfg['agent_steps_per_s']} agent-steps/s)"
    )
    return run_dir


if __name__ == "__main__":
    main()
