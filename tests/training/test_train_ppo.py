"""Training scripts on the real coverage env: smoke run, determinism, learning, CLI."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "stable_baselines3", reason="training needs stable-baselines3 (the train extra)"
)

from coverage_env import voronoi_coverage_v0  # noqa: E402
from training.cli import field_docs, parse_args  # noqa: E402
from training.train_ppo import Args, train  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SMALL = dict(n_agents=4, max_cycles=32, n_copies=2, n_steps=64, batch_size=128, n_epochs=2)


def _params(model) -> np.ndarray:
    return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])


@pytest.mark.slow
def test_train_ppo__smoke_run_writes_model_config_and_log(tmp_path):
    env = dict(os.environ)  # the kernel cache of the package's rule (NUMBA_CACHE_DIR if set)
    cmd = [
        sys.executable,
        "-m",
        "training.train_ppo",
        "--n-agents=4",
        "--max-cycles=16",
        "--n-copies=2",
        "--n-steps=32",
        "--batch-size=64",
        "--total-timesteps=2048",
        f"--runs-dir={tmp_path}",
        "--no-progress",
        "--no-tensorboard",
    ]
    out = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    (run_dir,) = tmp_path.iterdir()
    assert run_dir.name.startswith("paper-fig1__ppo__0__")
    assert (run_dir / "model.zip").stat().st_size > 0
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["env_kwargs"] == {
        "scenario": "paper-fig1",
        "n_agents": 4,
        "reward": "team",
        "max_cycles": 16,
    }
    assert cfg["agent_steps"] >= 2048 and cfg["n_slots"] == 8
    rows = list(csv.DictReader((run_dir / "episodes.csv").open()))
    # 2048 agent-steps = 256 steps of each of 2 copies = 16 episodes of 16 steps per copy
    assert len(rows) == 2 * (2048 // 8 // 16)
    for row in rows:
        assert int(row["episode_length"]) == 16 and int(row["n_alive"]) == 4
        assert np.isfinite(float(row["final_H_V"])) and float(row["final_H_V"]) > 0
        assert float(row["episode_return"]) < 0  # team reward is -H_V (scaled), never positive


def test_train_ppo__same_seed_same_model(tmp_path):
    from stable_baselines3 import PPO

    def run(seed, name):
        args = Args(
            **SMALL,
            total_timesteps=1024,
            seed=seed,
            runs_dir=str(tmp_path),
            run_name=name,
            progress=False,
            tensorboard=False,
        )
        return _params(PPO.load(train(args) / "model.zip", device="cpu"))

    a, b = run(3, "a"), run(3, "b")
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(4, "c"))


def test_train_ppo__agent_failures_train_and_are_counted(tmp_path):
    args = Args(
        **SMALL,
        total_timesteps=1024,
        runs_dir=str(tmp_path),
        run_name="f",
        env_kwargs='{"failure_schedule": {"5": ["agent_1"]}}',
        progress=False,
        tensorboard=False,
    )
    cfg = json.loads((train(args) / "config.json").read_text())
    # agent_1 of each copy is dead for 27 of every 32 steps: 1/4 * 27/32 of the slot-steps
    assert cfg["dead_slot_fraction"] == pytest.approx(27 / 128, abs=0.01)


def _mean_return(policy, seeds, **env_kwargs) -> float:
    totals = []
    for seed in seeds:
        env = voronoi_coverage_v0.parallel_env(**env_kwargs)
        obs, _ = env.reset(seed=seed)
        total = 0.0
        while env.agents:
            obs, rew, _, _, _ = env.step(policy(env, obs))
            total += float(np.mean(list(rew.values())))
        totals.append(total)
    return float(np.mean(totals))


@pytest.mark.slow
def test_train_ppo__short_training_beats_random_actions(tmp_path):
    from stable_baselines3 import PPO

    from baselines import make_controller

    kw = dict(scenario="paper-fig1", n_agents=4, max_cycles=40)
    args = Args(
        scenario="paper-fig1",
        n_agents=4,
        max_cycles=40,
        total_timesteps=20_000,
        n_copies=2,
        n_steps=128,
        batch_size=256,
        seed=0,
        runs_dir=str(tmp_path),
        progress=False,
        tensorboard=False,
    )
    model = PPO.load(train(args) / "model.zip", device="cpu")
    rand = make_controller("random")
    rand.reset(0)
    seeds = range(100, 104)
    learned = _mean_return(
        lambda env, obs: {a: model.predict(o, deterministic=True)[0] for a, o in obs.items()},
        seeds,
        **kw,
    )
    random_ = _mean_return(lambda env, obs: rand.act(env.agent_views()), seeds, **kw)
    # From the clustered start, random actions barely spread the team in 40 steps.
    assert learned > random_ + 0.2 * abs(random_), (learned, random_)


def test_train_ppo__bad_arguments_exit_with_the_bad_value():
    from training.train_ppo import main

    with pytest.raises(SystemExit, match="n-agents must be >= 1, got 0"):
        main(["--n-agents=0", "--no-progress"])
    with pytest.raises(SystemExit, match="env-kwargs is not valid JSON"):
        main(["--env-kwargs={oops", "--no-progress"])
    with pytest.raises(SystemExit, match="net-arch"):
        main(["--net-arch=64,x", "--no-progress"])


def test_cli__docstrings_become_help_and_types_are_parsed():
    docs = field_docs(Args)
    assert docs["n_agents"] == "number of agents per env copy"
    args = parse_args(
        Args,
        ["--n-agents", "12", "--max-cycles", "none", "--no-progress", "--learning-rate", "1e-3"],
    )
    assert args.n_agents == 12 and args.max_cycles is None and args.progress is False
    assert args.learning_rate == pytest.approx(1e-3)
    with pytest.raises(SystemExit):
        parse_args(Args, ["--n-agents", "many"])


def test_improvement_share__closed_form():
    from training.evaluate import improvement_share

    assert improvement_share(0.1, 0.5, 0.1) == pytest.approx(1.0)
    assert improvement_share(0.5, 0.5, 0.1) == pytest.approx(0.0)
    assert improvement_share(0.3, 0.5, 0.1) == pytest.approx(0.5)
    assert np.isnan(improvement_share(0.3, 0.1, 0.1))  # no room to improve: undefined


def test_evaluate__policy_scored_beside_baselines_on_the_same_seeds(tmp_path, monkeypatch):
    from training.evaluate import Args as EvalArgs
    from training.evaluate import evaluate_policy, format_table

    args = Args(
        **SMALL,
        total_timesteps=512,
        runs_dir=str(tmp_path),
        run_name="m",
        progress=False,
        tensorboard=False,
    )
    run_dir = train(args)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    res = evaluate_policy(
        EvalArgs(
            model=str(run_dir / "model.zip"),
            seeds=2,
            max_cycles=8,
            n_agents=5,
            optimal_starts=2,
            progress=False,
            plot=False,
        )
    )
    assert res["n_agents"] == 5 and res["trained_n_agents"] == 4 and res["seeds"] == [0, 1]
    rows = {r["policy"]: r for r in res["summary"]}
    assert set(rows) == {"m", "lloyd", "pcenter", "random"}  # labelled by the run folder
    assert res["label"] == "m" and {r["policy"] for r in res["runs"]} == set(rows)
    assert rows["random"]["S"] == pytest.approx(0.0)
    h_star = res["H_star"]
    for r in res["runs"]:
        assert r["final_cost"] >= h_star * (1 - 1e-6)  # nothing beats the optimum
    for name, row in rows.items():
        h_random = rows["random"]["final_H_V_mean"]
        expect = (h_random - row["final_H_V_mean"]) / (h_random - h_star)
        assert row["S"] == pytest.approx(expect), name
    # Same seeds: every policy starts from the same clustered positions.
    assert len({round(float(c[0]), 12) for c in res["curves_mean"].values()}) == 1
    assert "| m |" in format_table(res)
    out = work / "results" / "evaluate" / "m"  # not the run folder: results/ by default
    assert (out / "eval__paper-fig1__n5.json").exists()
    assert not (run_dir / "eval__paper-fig1__n5.json").exists()
    # --no-plot: no PNG written, and none reported
    assert not (out / "eval__paper-fig1__n5.png").exists()
    assert [Path(f).suffix for f in res["out_files"]] == [".json", ".csv"]


def test_policy_controller__acts_on_the_env_observations(make_env):
    from stable_baselines3 import PPO

    from baselines.rollout import rollout
    from coverage_env.wrappers.sb3 import SharedPolicyVecEnv
    from training.evaluate import ObservationTap, PolicyController

    kw = dict(scenario="paper-fig1", n_agents=3, max_cycles=5)
    model = PPO(
        "MlpPolicy",
        SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**kw)]),
        seed=0,
        n_steps=8,
        batch_size=8,
    )
    tap = ObservationTap(make_env(**kw))
    r = rollout(tap, PolicyController(model, tap), seed=4)
    ref = make_env(**kw)
    obs, _ = ref.reset(seed=4)
    for t in range(5):
        stacked = np.stack([obs[a] for a in ref.possible_agents])
        act = np.clip(model.predict(stacked, deterministic=True)[0], -1, 1)
        np.testing.assert_allclose(r.actions[t], act, rtol=1e-6)
        obs, *_ = ref.step({a: act[k] for k, a in enumerate(ref.possible_agents)})
    assert r.controller == "ppo" and r.steps == 5


@pytest.mark.parametrize(
    "env_kwargs",
    ["{}", '{"failure_schedule": {"5": [1]}, "arrival_schedule": {"3": [2], "9": [3]}}'],
    ids=["fixed-team", "failures-and-arrivals"],
)
def test_train_ppo__batched_and_dict_bridges_train_the_same_model(tmp_path, env_kwargs):
    from stable_baselines3 import PPO

    def run(vec_env):
        args = Args(
            **{**SMALL, "env_kwargs": env_kwargs},
            total_timesteps=1024,
            seed=1,
            vec_env=vec_env,
            runs_dir=str(tmp_path),
            run_name=vec_env,
            progress=False,
            tensorboard=False,
        )
        run_dir = train(args)
        cfg = json.loads((run_dir / "config.json").read_text())
        return _params(PPO.load(run_dir / "model.zip", device="cpu")), cfg["vec_env"]

    (a, name_a), (b, name_b) = run("dict"), run("batched")
    assert (name_a, name_b) == ("SharedPolicyVecEnv", "BatchedSharedPolicyVecEnv")
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def test_train_ppo__unknown_bridge_is_a_value_error():
    with pytest.raises(ValueError, match="--vec-env must be"):
        train(Args(vec_env="fast", progress=False))


def test_train_ppo__mixed_team_sizes_share_one_policy(tmp_path):
    args = Args(
        mixed_n_agents="3,5",
        max_cycles=10,
        n_steps=32,
        batch_size=64,
        n_epochs=1,
        total_timesteps=1024,
        runs_dir=str(tmp_path),
        run_name="mix",
        progress=False,
        tensorboard=False,
    )
    run_dir = train(args)
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["n_slots"] == 8 and cfg["n_agents_per_copy"] == [3, 5]
    rows = list(csv.DictReader((run_dir / "episodes.csv").open()))
    assert {(r["copy"], r["n_alive"]) for r in rows} == {("0", "3"), ("1", "5")}
    with pytest.raises(ValueError, match="mixed-n-agents needs"):
        train(Args(mixed_n_agents="3,5", vec_env="batched", progress=False))


# ------------------------------------------------------------ CLI: validate first, then work


def _run_main(argv, tmp_path, capsys=None):
    """The exit message of train_ppo's main (and what it wrote to stderr, with ``capsys``)."""
    from training.train_ppo import main

    with pytest.raises(SystemExit) as err:
        main([*argv, f"--runs-dir={tmp_path / 'runs'}", "--no-progress", "--no-tensorboard"])
    return str(err.value) + ("" if capsys is None else capsys.readouterr().err)


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--env-kwargs", '{"unknown_kw": 3}'],
            "the env takes no argument 'unknown_kw' (given in --env-kwargs); it takes",
        ),
        (["--scenario", "nope"], "argument --scenario: invalid choice: 'nope'"),
        (["--env-kwargs", '{"dynamics": "teleport"}'], "teleport"),
        (["--env-kwargs", '{"failure_prob": "often"}'], "failure_prob"),
        (["--run-name", "../elsewhere"], "--run-name must be a plain folder name"),
    ],
)
def test_train_ppo__bad_env_arguments_are_named_and_leave_no_folder(
    tmp_path, capsys, argv, message
):
    assert message in _run_main(argv, tmp_path, capsys)
    assert not (tmp_path / "runs").exists()  # nothing was created


def test_train_ppo__unwritable_runs_dir_fails_before_training(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    from training.train_ppo import main

    with pytest.raises(SystemExit, match="--runs-dir .* cannot be created: .* is a file"):
        main([f"--runs-dir={blocker / 'runs'}", "--no-progress"])


def test_train_ppo__env_kwargs_n_agents_recorded_budget_rounded_and_said(tmp_path, capsys):
    args = Args(
        **{**SMALL, "n_steps": 32, "max_cycles": 8},
        total_timesteps=100,
        env_kwargs='{"n_agents": 3}',
        runs_dir=str(tmp_path),
        run_name="r3",
        progress=False,
        tensorboard=False,
    )
    run_dir = train(args)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"run folder: {run_dir}"  # printed first
    # 2 copies x 3 agents = 6 slots; a rollout is 32 x 6 = 192 agent-steps
    assert lines[1].startswith("--total-timesteps 100 rounded up to 192: PPO trains whole")
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["n_agents_per_copy"] == [3, 3] and cfg["n_slots"] == 6
    assert cfg["env_kwargs"]["n_agents"] == 3
    assert cfg["total_timesteps_requested"] == 100 and cfg["total_timesteps"] == 192
    assert cfg["agent_steps"] == 192


def test_train_ppo__reused_run_name_refuses_unless_overwrite(tmp_path, capsys):
    kw = dict(
        **SMALL, total_timesteps=512, runs_dir=str(tmp_path), run_name="same", progress=False,
        tensorboard=False,
    )  # fmt: skip
    run_dir = train(Args(**kw))
    (run_dir / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="run folder .*same.* exists; pass --overwrite"):
        train(Args(**kw))
    assert (run_dir / "notes.txt").exists() and (run_dir / "model.zip").exists()
    assert "rounded" not in capsys.readouterr().out  # 512 is whole rollouts (64 x 8)
    assert train(Args(**kw, overwrite=True)) == run_dir
    assert not (run_dir / "notes.txt").exists()  # replaced, not mixed
    assert (run_dir / "model.zip").exists()


def test_evaluate__bad_out_and_bad_model_fail_before_any_episode(tmp_path):
    from training.evaluate import Args as EvalArgs
    from training.evaluate import evaluate_policy

    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"not a zip")
    (run / "config.json").write_text(json.dumps({"env_kwargs": {"scenario": "uniform"}}))
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    base = dict(model=str(run / "model.zip"), seeds=1, progress=False, plot=False)
    with pytest.raises(ValueError, match="--out .* cannot be created"):
        evaluate_policy(EvalArgs(**base, out=str(blocker / "out")))
    with pytest.raises(ValueError, match="cannot load the SB3 model"):
        evaluate_policy(EvalArgs(**base))
    (run / "config.json").write_text(json.dumps({"env_kwargs": {"unknown_kw": 1}}))
    with pytest.raises(ValueError, match="the env takes no argument 'unknown_kw'"):
        evaluate_policy(EvalArgs(**base))
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "model.zip"]


def test_train_rllib__arguments_checked_before_ray_and_the_run_folder(tmp_path):
    from training import train_rllib

    for kw, match in [
        ({"env_kwargs": '{"unknown_kw": 3}'}, "takes no argument 'unknown_kw'"),
        ({"scenario": "nope"}, "unknown scenario"),
        ({"iterations": 0}, "--iterations must be >= 1"),
        ({"hidden": "64,x"}, "--hidden"),
    ]:
        with pytest.raises(ValueError, match=match):
            train_rllib.train(train_rllib.Args(runs_dir=str(tmp_path / "runs"), **kw))
    assert not (tmp_path / "runs").exists()


def _tiny_clone(tmp_path):
    from training.imitate import main as imitate_main

    return imitate_main(
        [
            "--scenarios", "uniform", "--sizes", "4", "--episodes", "1", "--dagger-rounds", "0",
            "--epochs", "2", "--max-cycles", "16", "--validation-episodes", "0",
            "--out", str(tmp_path / "clone"),
        ]
    )  # fmt: skip


def test_train_ppo__attention_policy_trains_and_loads(tmp_path):
    from stable_baselines3 import PPO

    from training.policies import CoverageSetExtractor, SetActorCriticPolicy

    args = Args(
        **SMALL,
        total_timesteps=512,
        policy="attention",
        env_kwargs='{"include_mass_centroid": true}',
        runs_dir=str(tmp_path),
        run_name="att",
        progress=False,
        tensorboard=False,
    )
    run_dir = train(args)
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["args"]["policy"] == "attention"
    model = PPO.load(run_dir / "model.zip", device="cpu")
    assert isinstance(model.policy, SetActorCriticPolicy)
    assert isinstance(model.policy.features_extractor, CoverageSetExtractor)
    # the same policy acts for a team of another size
    env = voronoi_coverage_v0.parallel_env(n_agents=12, include_mass_centroid=True)
    obs, _ = env.reset(seed=0)
    actions, _ = model.predict(np.stack([obs[a] for a in env.agents]), deterministic=True)
    assert actions.shape == (12, 2) and np.all(np.linalg.norm(actions, axis=1) <= 1 + 1e-6)


def test_train_ppo__init_from_an_imitation_model(tmp_path):
    from stable_baselines3 import PPO

    clone = _tiny_clone(tmp_path)
    start = PPO.load(clone / "model.zip", device="cpu")
    args = Args(
        n_agents=4, max_cycles=16, n_copies=2, n_steps=32, batch_size=64, n_epochs=1,
        scenario="uniform", total_timesteps=256, init_from=str(clone / "model.zip"),
        env_kwargs='{"include_mass_centroid": true}', learning_rate=0.0,
        runs_dir=str(tmp_path), run_name="ft", progress=False, tensorboard=False,
    )  # fmt: skip
    run_dir = train(args)
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["args"]["init_from"] == str(clone / "model.zip")
    tuned = PPO.load(run_dir / "model.zip", device="cpu")
    assert tuned.num_timesteps == 256
    # learning rate 0: PPO ran from the clone's weights and left them as they were
    np.testing.assert_array_equal(_params(tuned), _params(start))
    # a model whose observation length does not match is refused before training
    bad = Args(
        n_agents=4, scenario="uniform", init_from=str(clone / "model.zip"),
        runs_dir=str(tmp_path), run_name="bad", progress=False, tensorboard=False,
    )  # fmt: skip
    with pytest.raises(ValueError, match="observation"):
        train(bad)
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ValueError, match="init-from"):
        train(Args(init_from=str(tmp_path / "nope.zip"), runs_dir=str(tmp_path), run_name="x"))
    with pytest.raises(ValueError, match="--policy"):
        train(Args(policy="gnn", runs_dir=str(tmp_path), run_name="y"))


def test_evaluate__scores_an_imitation_model_at_another_team_size(tmp_path):
    from training.evaluate import Args as EvalArgs
    from training.evaluate import evaluate_policy

    clone = _tiny_clone(tmp_path)
    res = evaluate_policy(
        EvalArgs(
            model=str(clone / "model.zip"), seeds=2, n_agents=9, scenario="paper-fig1",
            env_kwargs='{"max_cycles": 8}', optimal_starts=2, progress=False, plot=False,
            out=str(tmp_path / "ev"),
        )
    )  # fmt: skip
    assert res["n_agents"] == 9 and res["trained_n_agents"] == 4
    assert res["env_kwargs"]["scenario"] == "paper-fig1" and res["env_kwargs"]["max_cycles"] == 8
    assert len(res["curves_mean"]["lloyd"]) == 9  # 8 steps after the reset
    rows = {r["policy"]: r for r in res["summary"]}
    assert rows["random"]["S"] == pytest.approx(0.0)
    assert np.isfinite(rows["clone"]["final_H_V_mean"])  # labelled by the model's folder
    for bad, msg in (("[1]", "JSON object"), ("{", "not valid JSON")):
        with pytest.raises(ValueError, match=msg):
            evaluate_policy(EvalArgs(model=str(clone / "model.zip"), env_kwargs=bad))
