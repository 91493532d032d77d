"""The LPAC-class policy (training.lpac): decentralization, batching, persistence, training."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip(
    "torch", reason="the LPAC policy needs torch (pip install -e '.[train]')"
)

from coverage_env import voronoi_coverage_v0  # noqa: E402
from training.lpac import (  # noqa: E402
    LPACConfig,
    LPACPolicy,
    TrainArgs,
    decode_maps,
    encode_maps,
    graph_inputs,
    train,
)

R = 128.0


def _line_env(x: np.ndarray) -> tuple[object, dict]:
    """lpac's map with agents on the line y = 500 (so the communication graph is a path)."""
    pos = np.stack([x, np.full_like(x, 500.0)], 1)
    env = voronoi_coverage_v0.parallel_env(
        scenario="lpac", n_agents=len(x), observation="maps", max_cycles=5,
        initial_positions=pos,
    )  # fmt: skip
    obs, _ = env.reset(seed=3)
    return env, obs


def _act_of_first(policy: LPACPolicy, x: np.ndarray) -> np.ndarray:
    env, obs = _line_env(x)
    maps = np.stack([obs[a]["maps"] for a in env.possible_agents])
    return policy.act(maps, env.positions)[0]


def test_an_agent_beyond_the_receptive_hops_does_not_change_an_action():
    torch.manual_seed(0)
    pol = LPACPolicy(LPACConfig(hops=2, comm_range=R))  # receptive field: 3 hops
    assert pol.cfg.receptive_hops == 3
    x = 60.0 + 110.0 * np.arange(8)  # spacing 110 < R: a path 0 - 1 - ... - 7
    base = _act_of_first(pol, x)
    far = x.copy()
    far[5] += 40.0  # agent 5 is 5 hops from agent 0; its link to 4 and 6 changes
    np.testing.assert_array_equal(_act_of_first(pol, far), base)
    far[7] += 150.0
    np.testing.assert_array_equal(_act_of_first(pol, far), base)
    for k in (1, 2):  # within the GNN's hops: the action changes (the check can fail)
        near = x.copy()
        near[k] += 10.0
        assert not np.array_equal(_act_of_first(pol, near), base)


def test_batched_inference_equals_one_team_at_a_time():
    torch.manual_seed(1)
    pol = LPACPolicy(LPACConfig(hops=3, comm_range=R))
    rng = np.random.default_rng(0)
    maps = rng.uniform(0, 1, (3, 6, 5, 32, 32)).astype(np.float32)
    pos = rng.uniform(0, 300, (3, 6, 2))
    batched = pol.act(maps, pos)
    for b in range(3):
        np.testing.assert_allclose(batched[b], pol.act(maps[b], pos[b]), rtol=1e-5, atol=1e-6)
    assert np.all(np.abs(batched) <= 1.0)


def test_graph_is_symmetric_within_range_without_self_loops():
    pos = np.array([[0.0, 0.0], [100.0, 0.0], [300.0, 0.0]])
    rel, adj = graph_inputs(pos, R)
    np.testing.assert_array_equal(adj, [[0, 1, 0], [1, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(rel[0, 1], [100.0 / R, 0.0])
    _, adj2 = graph_inputs(pos, R, alive=np.array([True, False, True]))
    assert adj2.sum() == 0


def test_map_codes_round_trip_to_a_quarter_level():
    rng = np.random.default_rng(0)
    maps = np.concatenate(
        [rng.uniform(0, 1, (4, 3, 8, 8)), rng.uniform(-1, 1, (4, 2, 8, 8))], 1
    ).astype(np.float32)
    back = decode_maps(encode_maps(maps))
    assert np.abs(back - maps)[:, :3].max() <= 0.5 / 255 + 1e-6
    assert np.abs(back - maps)[:, 3:].max() <= 1.0 / 255 + 1e-6


def test_save_and_load_give_the_same_actions(tmp_path):
    torch.manual_seed(2)
    pol = LPACPolicy(LPACConfig(hidden=16, hops=1, comm_range=R))
    pol.save(tmp_path)
    back = LPACPolicy.load(tmp_path / "model.pt")
    assert back.cfg == pol.cfg
    rng = np.random.default_rng(1)
    maps = rng.uniform(0, 1, (4, 5, 32, 32)).astype(np.float32)
    pos = rng.uniform(0, 200, (4, 2))
    np.testing.assert_array_equal(back.act(maps, pos), pol.act(maps, pos))
    (tmp_path / "policy.json").write_text("{")
    with pytest.raises(ValueError, match="policy.json"):
        LPACPolicy.load(tmp_path)
    with pytest.raises(ValueError, match="no LPAC policy"):
        LPACPolicy.load(tmp_path / "missing")


@pytest.mark.parametrize(
    ("kw", "word"),
    [({"hops": -1}, "hops"), ({"hidden": 0}, "hidden"), ({"comm_range": float("nan")}, "comm")],
)
def test_bad_shapes_are_named(kw, word):
    with pytest.raises(ValueError, match=word):
        LPACConfig(**kw)


def test_maps_of_the_wrong_shape_are_refused():
    pol = LPACPolicy(LPACConfig(hidden=8, hops=1))
    with pytest.raises(ValueError, match="maps must have shape"):
        pol.act(np.zeros((3, 4, 32, 32), np.float32), np.zeros((3, 2)))


@pytest.mark.parametrize(
    ("kw", "word"),
    [
        ({"episodes": 0}, "episodes"),
        ({"beta": 2.0}, "beta"),
        ({"learning_rate": float("nan")}, "learning"),
    ],
)
def test_training_arguments_are_checked_before_anything_runs(tmp_path, kw, word):
    with pytest.raises(ValueError, match=word):
        train(TrainArgs(out=str(tmp_path / "run"), **kw))
    assert not (tmp_path / "run").exists()


def test_a_short_dagger_run_fits_the_expert_and_scores(tmp_path):
    out = tmp_path / "run"
    args = TrainArgs(
        scenarios="lpac-small", episodes=2, dagger_rounds=1, every=2, max_cycles=30, epochs=3,
        final_epochs=2, hidden=16, hops=1, out=str(out), torch_threads=1, batch_graphs=2,
    )  # fmt: skip
    train(args, [])
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["samples"] == 4 * 15 * 8  # 4 episodes, 15 labelled steps, 8 agents
    assert cfg["command"].startswith("python -m training.imitate --policy lpac")
    rows = [r.split(",") for r in (out / "imitation.csv").read_text().splitlines()[1:]]
    losses = [float(r[2]) for r in rows if r[0] == "round 0"]
    assert len(losses) == 3 and losses[-1] < losses[0]  # the fit makes progress on round 0
    from training.evaluate import Args, evaluate_policy

    res = evaluate_policy(
        Args(
            model=str(out / "model.pt"),
            seeds=1,
            max_cycles=10,
            plot=False,
            progress=False,
            out=str(tmp_path / "eval"),
        )  # fmt: skip
    )
    names = [row["policy"] for row in res["summary"]]
    assert names == ["run", "clairvoyant", "centralized_cvt", "decentralized_cvt", "random"]
    assert all(np.isfinite(row["normalized_cost_mean"]) for row in res["summary"])
