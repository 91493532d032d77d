"""Parameter-shared PPO with Ray RLlib's multi-agent API on a coverage scenario.

All agents map to one RLlib module (``"shared"``), so the team shares one policy, as in
:mod:`training.train_ppo`. The env reaches RLlib through
:class:`~coverage_env.wrappers.rllib.RLlibParallelEnv`.

Usage
-----
Locally (starts a private Ray instance with 2 CPUs; env stepping in the driver)::

    python -m training.train_rllib --scenario paper-fig1 --n-agents 8 --iterations 50

On an existing cluster (``ray start --head`` on the head node, then)::

    python -m training.train_rllib --address auto --num-env-runners 8 --iterations 500

Install: ``ray[rllib]`` pins ``gymnasium==1.2.2``, so it is best kept in its own virtual
environment (``pip install 'ray[rllib]==2.60.*' torch==2.13.0 -e .``). Ray writes an auth
token under the home folder unless ``RAY_AUTH_MODE=disabled``; this script sets that
default for local runs.

Every argument (the env's included: the env is built and reset once) and the run folder are
checked before Ray starts; the run folder is printed first and an existing non-empty one is
never overwritten unless ``--overwrite`` is given.

Writes ``runs/{scenario}__rllib_ppo__{seed}__{unix time}/`` with ``config.json``,
``progress.csv`` (per iteration: env steps, agent steps, mean episode return per agent,
mean final H_V, seconds) and, with ``--checkpoint``, an RLlib checkpoint.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from training.cli import (
    check_env_kwargs,
    check_run_dir,
    make_run_dir,
    parse_args,
    registry_choice,
    reward_choices,
    scenario_choices,
    usage_error,
)

__all__ = ["Args", "build_config", "make_rllib_env", "train", "main", "ENV_NAME"]

ENV_NAME = "coverage_env/voronoi_coverage-v0"


@dataclass
class Args:
    """Train a parameter-shared PPO policy with Ray RLlib on a coverage scenario."""

    scenario: str = registry_choice("paper-fig1", scenario_choices)
    """named scenario of coverage_env: {choices}"""
    n_agents: int = 8
    """number of agents per env"""
    reward: str = registry_choice("team", reward_choices)
    """reward kind of the env: {choices}"""
    max_cycles: int | None = None
    """episode length in steps (none: the scenario's default)"""
    env_kwargs: str = "{}"
    """extra env keyword arguments as a JSON object"""
    iterations: int = 20
    """RLlib training iterations"""
    train_batch_size: int = 4000
    """env steps per iteration (agent steps = this times the number of agents)"""
    minibatch_size: int = 1024
    """SGD minibatch size (agent steps)"""
    num_epochs: int = 5
    """passes over each batch"""
    lr: float = 3e-4
    """learning rate"""
    gamma: float = 0.99
    """discount factor"""
    hidden: str = "64,64"
    """hidden layer sizes of the shared MLP, comma separated"""
    num_env_runners: int = 0
    """remote env runner actors (0: step envs in the driver process)"""
    num_envs_per_env_runner: int = 1
    """env copies per env runner"""
    address: str | None = None
    """address of an existing Ray cluster (e.g. auto); none starts a local instance"""
    num_cpus: int = 2
    """CPUs of the local Ray instance (ignored with --address)"""
    seed: int = 0
    """seed of RLlib and the envs"""
    runs_dir: str = "runs"
    """parent folder of the run directory"""
    run_name: str | None = None
    """run directory name (none: {scenario}__rllib_ppo__{seed}__{unix time})"""
    overwrite: bool = False
    """replace an existing run folder of the same name (default: refuse)"""
    checkpoint: bool = False
    """save an RLlib checkpoint at the end"""


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--hidden must be comma-separated ints, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise ValueError(f"--hidden must list positive layer sizes, got {text!r}")
    return sizes


def env_kwargs_from_args(args: Args) -> dict[str, Any]:
    """Keyword arguments of ``voronoi_coverage_v0.parallel_env`` for these arguments."""
    from training.train_ppo import env_kwargs_from_args as ppo_kwargs

    return ppo_kwargs(args)


def _check(args: Args) -> dict[str, Any]:
    """Validate every argument without Ray (the env's by building and resetting it)."""
    for name in ("iterations", "train_batch_size", "minibatch_size", "num_epochs", "n_agents"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    for name in ("num_env_runners",):
        if getattr(args, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if args.num_envs_per_env_runner < 1 or args.num_cpus < 1:
        raise ValueError(
            "--num-envs-per-env-runner and --num-cpus must be >= 1, got "
            f"{args.num_envs_per_env_runner} and {args.num_cpus}"
        )
    if not (0 < args.gamma <= 1):
        raise ValueError(f"--gamma must be in (0, 1], got {args.gamma}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    _sizes(args.hidden)
    kwargs = env_kwargs_from_args(args)
    check_env_kwargs(kwargs)
    return kwargs


def make_rllib_env(config: dict[str, Any]) -> Any:
    """RLlib env creator: ``config`` holds the keyword arguments of ``parallel_env``."""
    from coverage_env import voronoi_coverage_v0
    from coverage_env.wrappers.rllib import RLlibParallelEnv

    return RLlibParallelEnv(voronoi_coverage_v0.parallel_env(**dict(config)))


def _final_metrics_callback() -> type:
    from ray.rllib.callbacks.callbacks import RLlibCallback

    class FinalCost(RLlibCallback):
        """Log the final H_V of each episode (from any agent's last info) as ``final_H_V``."""

        def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
            if metrics_logger is None:
                return
            try:
                infos = episode.get_infos(-1)
            except Exception:  # an episode without infos: nothing to log
                return
            for info in (infos or {}).values():
                if isinstance(info, dict) and "cost" in info:
                    metrics_logger.log_value("final_H_V", float(info["cost"]), reduce="mean")
                    return

    return FinalCost


def build_config(args: Args) -> Any:
    """The ``PPOConfig`` of a run (parameter sharing: every agent maps to ``"shared"``)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    env_kwargs = _check(args)
    register_env(ENV_NAME, make_rllib_env)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_kwargs)
        .multi_agent(
            policies={"shared"},
            policy_mapping_fn=lambda agent_id, episode, **kwargs: "shared",
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()}),
            model_config=DefaultModelConfig(fcnet_hiddens=_sizes(args.hidden)),
        )
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_env_runner,
        )
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=args.train_batch_size,
            minibatch_size=args.minibatch_size,
            num_epochs=args.num_epochs,
            lr=args.lr,
            gamma=args.gamma,
        )
        .callbacks(_final_metrics_callback())
        .debugging(seed=args.seed)
    )


def _get(result: dict, *keys: str) -> float:
    node: Any = result
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            return math.nan
        node = node[k]
    try:
        return float(node)
    except (TypeError, ValueError):
        return math.nan


def train(args: Args) -> Path:
    """Run ``args.iterations`` RLlib PPO iterations; return the run directory."""
    env_kwargs = _check(args)
    scenario = env_kwargs.get("scenario", args.scenario)
    run_name = args.run_name or f"{scenario}__rllib_ppo__{args.seed}__{int(time.time())}"
    run_dir = check_run_dir(args.runs_dir, run_name, args.overwrite)
    print(f"run folder: {run_dir}", flush=True)
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    import ray

    config = build_config(args)
    make_run_dir(run_dir, args.overwrite)
    started = not ray.is_initialized()
    if started:
        if args.address is not None:
            ray.init(address=args.address)
        else:
            # address="local": always a fresh private instance, never a cluster found on the host
            ray.init(
                address="local",
                num_cpus=args.num_cpus,
                include_dashboard=False,
                log_to_driver=False,
            )
    meta = {
        "args": dataclasses.asdict(args),
        "env_kwargs": env_kwargs,
        "ray": ray.__version__,
    }
    (run_dir / "config.json").write_text(json.dumps(meta, indent=2, default=str))
    algo = config.build_algo()
    t0 = time.perf_counter()
    try:
        with open(run_dir / "progress.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(
                ["iteration", "env_steps", "agent_steps", "agent_return_mean", "final_H_V", "s"]
            )
            for it in range(1, args.iterations + 1):
                result = algo.train()
                runners = result.get("env_runners", {})
                agent_steps = runners.get("num_agent_steps_sampled_lifetime", {})
                agent_returns = list(runners.get("agent_episode_returns_mean", {}).values())
                row = [
                    it,
                    int(_get(result, "num_env_steps_sampled_lifetime")),
                    int(sum(agent_steps.values())) if isinstance(agent_steps, dict) else -1,
                    round(sum(agent_returns) / len(agent_returns), 4) if agent_returns else "nan",
                    round(_get(result, "env_runners", "final_H_V"), 6),
                    round(time.perf_counter() - t0, 1),
                ]
                writer.writerow(row)
                fh.flush()
                print(
                    f"iter {it}: env_steps={row[1]} agent_return_mean={row[3]} "
                    f"final_H_V={row[4]} ({row[5]} s)",
                    flush=True,
                )
        if args.checkpoint:
            algo.save_to_path(str((run_dir / "checkpoint").resolve()))
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    return run_dir


def main(argv: list[str] | None = None) -> Path:
    args = parse_args(Args, argv)
    try:
        return train(args)
    except ValueError as e:
        usage_error(Args, e)


if __name__ == "__main__":
    main()
