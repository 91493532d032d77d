"""training.evaluate: the table's metrics against their definitions, labels, several models."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "stable_baselines3", reason="scoring SB3 models needs stable-baselines3 (the train extra)"
)

from coverage_env import voronoi_coverage_v0  # noqa: E402
from training.evaluate import Args, evaluate_policy, evaluate_sizes, format_table  # noqa: E402

FAST = dict(seeds=2, optimal_starts=2, progress=False, plot=False)


def _untrained_model(folder: Path, env_kwargs: dict) -> Path:
    """An (untrained, seeded) SB3 PPO model for ``env_kwargs`` with its config.json."""
    from stable_baselines3 import PPO

    from coverage_env.wrappers.sb3 import SharedPolicyVecEnv

    vec = SharedPolicyVecEnv([lambda: voronoi_coverage_v0.parallel_env(**env_kwargs)])
    model = PPO("MlpPolicy", vec, seed=0, n_steps=8, batch_size=8, policy_kwargs={"net_arch": [8]})
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    (folder / "config.json").write_text(json.dumps({"env_kwargs": env_kwargs}))
    return folder / "model.zip"


def _check_metrics(res: dict) -> None:
    """gap, S and the means of every summary row against the per-seed runs."""
    h_star = res["H_star"]
    rows = {r["policy"]: r for r in res["summary"]}
    h_random = np.mean([r["final_cost"] for r in res["runs"] if r["policy"] == "random"])
    for name, row in rows.items():
        finals = [r["final_cost"] for r in res["runs"] if r["policy"] == name]
        rets = [r["episode_return"] for r in res["runs"] if r["policy"] == name]
        assert len(finals) == len(res["seeds"])
        assert row["final_H_V_mean"] == pytest.approx(np.mean(finals), rel=1e-12)
        assert row["final_H_V_std"] == pytest.approx(np.std(finals), rel=1e-9, abs=1e-15)
        assert row["episode_return_mean"] == pytest.approx(np.mean(rets), rel=1e-12)
        assert row["gap"] == pytest.approx((np.mean(finals) - h_star) / h_star, rel=1e-12)
        assert row["gap_pct"] == pytest.approx(100 * row["gap"], rel=1e-12)
        s = (h_random - np.mean(finals)) / (h_random - h_star)
        assert row["S"] == pytest.approx(s, rel=1e-9, abs=1e-12)
        assert row["wall_s"] >= 0


def test_evaluate__table_per_n_has_gap_S_return_and_labels_by_model(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default output folder is results/ under the working one
    base = {"scenario": "uniform", "n_agents": 3, "max_cycles": 6}
    zip_a = _untrained_model(tmp_path / "my_policy", base)
    results = evaluate_sizes(Args(model=str(zip_a), sizes="3,5", **FAST))
    assert [r["n_agents"] for r in results] == [3, 5]
    for res in results:
        assert res["label"] == "my_policy" and res["trained_n_agents"] == 3
        assert [r["policy"] for r in res["summary"]] == ["my_policy", "lloyd", "pcenter", "random"]
        assert res["sensed"] is False and "normalized_cost_mean" not in res["summary"][0]
        _check_metrics(res)
        assert res["summary"][-1]["S"] == pytest.approx(0.0)
        table = format_table(res)
        row = res["summary"][0]
        assert f"| my_policy | {row['final_H_V_mean']:.5g} " in table
        assert f"| {row['gap_pct']:.2f} % | {row['S']:.4f} |" in table
        assert f"n = {res['n_agents']} (trained at n = 3)" in table
        assert "normalized cost" not in table
        # the files of each n are separate
        assert Path(res["out_files"][0]).name == f"eval__uniform__n{res['n_agents']}.json"
        saved = json.loads(Path(res["out_files"][0]).read_text())
        assert saved["summary"][0]["policy"] == "my_policy"
    # an explicit label
    res = evaluate_policy(Args(model=str(zip_a), label="mine", out=str(tmp_path / "o"), **FAST))
    assert res["summary"][0]["policy"] == "mine" and "| mine |" in format_table(res)


def test_evaluate__several_models_on_the_same_seeds_and_objects_as_env_overrides(
    tmp_path, make_env
):
    from baselines.optimal import optimal_cost
    from coverage_env.domain import ConvexPolygon

    base = {"scenario": "uniform", "n_agents": 3, "max_cycles": 5}
    zip_a = _untrained_model(tmp_path / "a", base)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    # b as training.imitate records it: the sizes it was trained at
    (tmp_path / "b" / "config.json").write_text(json.dumps({"env_kwargs": base, "sizes": [3, 6]}))
    tri = ConvexPolygon(np.array([[0.0, 0.0], [2.0, 0.0], [0.5, 1.5]]))
    res = evaluate_policy(
        Args(model=f"{zip_a},{tmp_path / 'b' / 'model.zip'}", controllers="lloyd,random", **FAST),
        env_overrides={"domain": tri},
    )
    rows = {r["policy"]: r for r in res["summary"]}
    assert list(rows) == ["a", "b", "lloyd", "random"]
    assert [m["label"] for m in res["models"]] == ["a", "b"]
    assert [m["trained_sizes"] for m in res["models"]] == [[3], [3, 6]]
    assert "(trained at n = a: 3; b: 3,6)" in format_table(res)
    # the same policy on the same seeds: the same episodes
    assert rows["a"]["final_H_V_mean"] == rows["b"]["final_H_V_mean"]
    assert res["S_over_S_lloyd"]["a"] == pytest.approx(rows["a"]["S"] / rows["lloyd"]["S"])
    env = make_env(**base, domain=tri)
    cfg = env.config
    assert res["H_star"] == pytest.approx(optimal_cost(cfg.domain, cfg.density, 3, n_starts=2).cost)
    _check_metrics(res)

    # envs differing in more than the observation: refused before any episode
    other = _untrained_model(tmp_path / "c", {**base, "max_speed": 0.3})
    with pytest.raises(ValueError, match=r"differs .* in \['max_speed'\]"):
        evaluate_policy(Args(model=f"{zip_a},{other}", **FAST))
    with pytest.raises(ValueError, match="repeat or name a controller"):
        evaluate_policy(Args(model=f"{zip_a},{zip_a}", **FAST))
    with pytest.raises(ValueError, match="repeat or name a controller"):
        evaluate_policy(Args(model=str(zip_a), label="lloyd", **FAST))
    with pytest.raises(ValueError, match="--label names 2 policies, --model 1"):
        evaluate_policy(Args(model=str(zip_a), label="x,y", **FAST))
    with pytest.raises(ValueError, match="not both"):
        evaluate_sizes(Args(model=str(zip_a), sizes="3", n_agents=3, **FAST))
    with pytest.raises(ValueError, match="--sizes must be comma-separated integers"):
        evaluate_sizes(Args(model=str(zip_a), sizes="3,x", **FAST))
    with pytest.raises(ValueError, match="use evaluate_sizes"):
        evaluate_policy(Args(model=str(zip_a), sizes="3", **FAST))
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["config.json", "model.zip"]


class _InfoTap:
    """Remembers the infos of the last step (an independent reading of the env's metrics)."""

    def __init__(self, env):
        self.env, self.last_infos = env, {}

    def step(self, actions):
        out = self.env.step(actions)
        self.last_infos = {a: i for a, i in out[4].items() if "normalized_cost" in i}
        return out

    def __getattr__(self, name):
        return getattr(self.env, name)


def test_evaluate__sensed_scenario_reports_the_envs_normalized_cost_and_exploration(tmp_path):
    from baselines.controllers import make_controller
    from baselines.rollout import rollout

    base = {"scenario": "lpac-small", "n_agents": 2, "max_cycles": 6}
    model = _untrained_model(tmp_path / "sensed_policy", base)
    res = evaluate_policy(Args(model=str(model), controllers="lloyd,random", **FAST))
    assert res["sensed"] is True
    assert math.isnan(res["H_star"])  # a new density every episode: no H*, no gap, no S
    rows = {r["policy"]: r for r in res["summary"]}
    assert list(rows) == ["sensed_policy", "lloyd", "random"]
    assert all(math.isnan(r["gap"]) and math.isnan(r["S"]) for r in rows.values())
    # Lloyd's numbers equal the env's own infos at the last step of the same episodes
    env = _InfoTap(voronoi_coverage_v0.parallel_env(**{**base, "reward": "team"}))
    norm, explored = [], []
    for s in res["seeds"]:
        rollout(env, make_controller("lloyd"), seed=s)
        (info, *_) = env.last_infos.values()
        norm.append(info["normalized_cost"])
        explored.append(info["exploration_ratio"])
    assert rows["lloyd"]["normalized_cost_mean"] == pytest.approx(np.mean(norm), rel=1e-9)
    assert rows["lloyd"]["exploration_ratio_mean"] == pytest.approx(np.mean(explored), rel=1e-9)
    for row in rows.values():
        assert 0 < row["normalized_cost_mean"] and 0 < row["exploration_ratio_mean"] <= 1
    table = format_table(res)
    assert "normalized cost | exploration ratio |" in table and "not computed" in table
    lloyd = rows["lloyd"]
    assert f"| {lloyd['normalized_cost_mean']:.4f} ± " in table
    assert "| n/a | n/a |" in table


def test_evaluate__rllib_checkpoint_without_ray_says_what_to_install(tmp_path):
    try:
        import ray  # noqa: F401

        pytest.skip(
            "ray is installed here (the RLlib path is tested in tests/training/test_train_rllib.py)"
        )
    except ImportError:
        pass
    from training.rllib_policy import is_rllib_checkpoint

    run = tmp_path / "run"
    (run / "checkpoint" / "learner_group" / "learner" / "rl_module" / "shared").mkdir(parents=True)
    (run / "checkpoint" / "rllib_checkpoint.json").write_text("{}")
    (run / "config.json").write_text(json.dumps({"env_kwargs": {"n_agents": 3}}))
    assert is_rllib_checkpoint(run) and is_rllib_checkpoint(run / "checkpoint")
    assert not is_rllib_checkpoint(tmp_path)
    for model in (str(run), str(run / "checkpoint")):
        with pytest.raises(ValueError, match=r"needs ray\[rllib\].*pip install 'ray\[rllib\]"):
            evaluate_policy(Args(model=model, **FAST))
    with pytest.raises(ValueError, match="is not an RLlib checkpoint"):
        evaluate_policy(Args(rllib_checkpoint=str(tmp_path), **FAST))


def test_score__cli_labels_the_policy_by_its_model_folder(tmp_path, capsys):
    from training.score import main as score_main

    zip_a = _untrained_model(tmp_path / "named_policy", {"scenario": "uniform", "n_agents": 3})
    argv = ["--model", str(zip_a), "--scenarios", "uniform", "--sizes", "3", "--seeds", "1"]
    argv += ["--env-kwargs", '{"max_cycles": 4}', "--optimal-starts", "1", "--no-plot"]
    res = score_main(argv + ["--out", str(tmp_path / "o")])
    assert res["label"] == "named_policy"
    assert [r["policy"] for r in res["rows"]] == ["named_policy", "lloyd", "random"]
    assert "named_policy gap" in capsys.readouterr().out


def _strict_json(path: Path) -> dict:
    """The file's JSON, failing on a bare NaN or Infinity (not JSON)."""

    def bare(c: str) -> None:
        pytest.fail(f"bare {c} in {path}")

    return json.loads(path.read_text(), parse_constant=bare)


def test_evaluate__outputs_go_under_results_not_into_the_model_folder(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    shipped = tmp_path / "models" / "shipped_policy"
    zip_a = _untrained_model(shipped, {"scenario": "uniform", "n_agents": 3, "max_cycles": 4})
    res = evaluate_policy(Args(model=str(zip_a), **{**FAST, "seeds": 1}))
    assert sorted(p.name for p in shipped.iterdir()) == ["config.json", "model.zip"]
    for f in res["out_files"]:
        assert Path(f).parent == Path("results") / "evaluate" / "shipped_policy"
        assert (work / f).is_file()
    # --out still decides when given
    res = evaluate_policy(Args(model=str(zip_a), out=str(tmp_path / "o"), **{**FAST, "seeds": 1}))
    assert all(Path(f).parent == tmp_path / "o" for f in res["out_files"])


def test_evaluate__sensed_scenario_defaults_to_the_knowledge_aware_baselines(tmp_path):
    """On lpac scenarios the policy is compared with clairvoyant and the two CVT laws, and
    the undefined H*, gap and S are null in the JSON."""
    from training.evaluate import SENSED_CONTROLLERS

    base = {"scenario": "lpac-small", "n_agents": 2, "max_cycles": 3}
    model = _untrained_model(tmp_path / "sensed_policy", base)
    res = evaluate_policy(Args(model=str(model), out=str(tmp_path / "o"), **{**FAST, "seeds": 1}))
    names = [r["policy"] for r in res["summary"]]
    assert names == ["sensed_policy", *SENSED_CONTROLLERS]
    assert {"clairvoyant", "centralized_cvt", "decentralized_cvt"} <= set(names)
    saved = _strict_json(Path(res["out_files"][0]))
    assert saved["H_star"] is None
    assert all(row["gap"] is None and row["S"] is None for row in saved["summary"])


def test_evaluate__dict_observations_say_what_differs(tmp_path):
    zip_a = _untrained_model(tmp_path / "flat_policy", {"scenario": "uniform", "n_agents": 3})
    args = Args(model=str(zip_a), env_kwargs='{"observation": "dict"}', out=str(tmp_path / "o"))
    with pytest.raises(ValueError) as err:
        evaluate_policy(args)
    text = str(err.value)
    assert "shape None" not in text
    assert "takes flat observations of shape (" in text
    assert "observation='dict'" in text and "gives dict observations with keys [" in text
