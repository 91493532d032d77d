"""VectorCoverageEnv: the same trajectories as B independent parallel envs, auto-reset,
shapes and dtypes, seeding, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coverage_env import voronoi_coverage_v0
from coverage_env.geometry import partition
from coverage_env.geometry.batched import BatchedPartition, batched_partition
from coverage_env.scenarios import get_scenario
from coverage_env.vector import VectorCoverageEnv

ENV_DEFAULTS = {"scenario": "uniform"}

BatchedPartitionFields = [f.name for f in dataclasses.fields(BatchedPartition)]


def _rollout_pair(kwargs: dict, B: int, steps: int, seed: int = 3, act_seed: int = 11):
    """Step a VectorCoverageEnv and B parallel envs with the same seeds and actions; return
    the per-step arrays of both (vector, reference)."""
    venv = VectorCoverageEnv(num_envs=B, **kwargs)
    envs = [voronoi_coverage_v0.parallel_env(**kwargs) for _ in range(B)]
    n = venv.num_agents
    names = venv.possible_agents
    vobs, _ = venv.reset(seed=seed)
    robs = np.stack(
        [
            np.stack([o[a] for a in names])
            for o in (e.reset(seed=seed + b)[0] for b, e in enumerate(envs))
        ]
    )
    rng = np.random.default_rng(act_seed)
    rec = {"obs": [(vobs, robs)], "pos": [], "rew": [], "final": [], "done": []}
    for _ in range(steps):
        act = rng.uniform(-1.5, 1.5, size=(B, n, 2))  # also out of range: clipped by both
        vobs, vrew, vterm, vtrunc, vinf = venv.step(act)
        ro, rr, rd, rpos, rfinal = [], [], [], [], []
        for b, e in enumerate(envs):
            o, r, te, tr, _ = e.step({a: act[b, i] for i, a in enumerate(names)})
            last = np.stack([o[a] for a in names])
            rr.append([r[a] for a in names])
            done = te[names[0]] or tr[names[0]]
            rd.append(done)
            if done:
                rfinal.append(last)
                o, _ = e.reset()
                last = np.stack([o[a] for a in names])
            else:
                rfinal.append(None)
            ro.append(last)
            rpos.append(e.positions)  # after the auto-reset, like venv.positions
        rec["obs"].append((vobs, np.stack(ro)))
        rec["rew"].append((vrew, np.array(rr)))
        rec["done"].append(((vterm | vtrunc)[:, 0], np.array(rd)))
        rec["pos"].append((venv.positions, np.stack(rpos)))
        vf = vinf.get("final_obs", np.full(B, None, dtype=object))
        rec["final"].append((list(vf), rfinal))
    return rec


def _assert_same(rec: dict, exact: bool = True) -> None:
    check = (
        np.testing.assert_array_equal
        if exact
        else (lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9))
    )
    for key in ("obs", "rew", "done", "pos"):
        for k, (v, r) in enumerate(rec[key]):
            try:
                if key == "rew":  # H_V is a sum of H_i: the engine may change its order
                    np.testing.assert_allclose(v, r, rtol=1e-15, atol=0)
                    continue
                check(v, r)
            except AssertionError as err:
                raise AssertionError(f"{key} differs at step {k}") from err
    for k, (vf, rf) in enumerate(rec["final"]):
        for b, (x, y) in enumerate(zip(vf, rf)):
            assert (x is None) == (y is None), f"final obs presence differs, step {k} env {b}"
            if x is not None:
                check(x, y)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scenario": "paper-fig1", "max_cycles": 7},
        {"scenario": "uniform", "n_agents": 9, "max_cycles": 5},
        {"scenario": "paper-fig2", "n_agents": 6, "max_cycles": 4},
        {"scenario": "moving-target", "max_cycles": 6},
        {
            "scenario": "uniform",
            "n_agents": 5,
            "dynamics": "double_integrator",
            "reward": "local",
            "max_cycles": 6,
        },
        {
            "scenario": "line",
            "dynamics": "unicycle",
            "reward": "improvement",
            "max_cycles": 6,
            "include_mass_centroid": True,
        },
        {
            "scenario": "uniform",
            "n_agents": 7,
            "sensing_radius": 0.3,
            "max_cycles": 5,
            "include_mass_centroid": True,
        },
        {"scenario": "uniform", "n_agents": 7, "sensing_radius": "adaptive", "max_cycles": 5},
    ],
    ids=lambda k: "-".join(f"{v}" for v in k.values()),
)
def test_vector__matches_parallel_envs_over_episodes(kwargs: dict) -> None:
    rec = _rollout_pair(kwargs, B=3, steps=2 * kwargs["max_cycles"] + 2)
    _assert_same(rec)
    # episodes ended (and auto-reset) at max_cycles in every env
    assert sum(int(d[0].all()) for d in rec["done"]) == 2


@pytest.mark.parametrize("scenario", ["uniform", "moving-target"])
def test_vector__matches_parallel_envs_when_episodes_desynchronise(scenario: str) -> None:
    # a loose convergence test ends the envs' episodes at different steps (partial resets;
    # with the moving target, envs then see the density at different times)
    kw = {"scenario": scenario, "n_agents": 4, "terminate_on_convergence": 0.12, "max_cycles": 9}
    rec = _rollout_pair(kw, B=4, steps=30, seed=0)
    _assert_same(rec)
    dones = np.array([d[0] for d in rec["done"]])  # (steps, B)
    partial = dones.any(axis=1) & ~dones.all(axis=1)
    assert partial.any(), "the configuration should end some episodes before others"


@pytest.mark.parametrize("scenario", ["paper-fig1", "uniform", "paper-fig2", "moving-target"])
def test_batched_partition__equals_the_engine_env_by_env(scenario: str) -> None:
    sc = get_scenario(scenario)
    q, dens = sc.make_domain(), sc.make_density()
    rng = np.random.default_rng(7)
    pts = np.stack([q.sample_uniform(rng, 11) for _ in range(5)])
    t = np.array([0.0, 0.3, 0.3, 1.1, 2.0])
    bp = batched_partition(pts, q, dens, t)
    for b in range(5):
        ref = partition(pts[b], q, dens, t[b], compute_mec=False, compute_rates=False)
        got = bp.env(b)
        for key in (
            "vertices",
            "offsets",
            "mass",
            "centroid",
            "cost_per_agent",
            "polar_moment",
            "gradient",
            "neighbor_index",
            "neighbor_offsets",
        ):
            np.testing.assert_array_equal(getattr(got, key), getattr(ref, key), err_msg=key)
        for key in ("cost", "cost_lower_bound", "covering_radius"):
            assert getattr(got, key) == getattr(ref, key), key
    np.testing.assert_array_equal(bp.total_mass, bp.mass.sum(axis=1))


@pytest.mark.parametrize("per_agent", [0, 7])
def test_batched_partition__buffer_retry_gives_the_same_partition(monkeypatch, per_agent) -> None:
    # with no room per env every env overflows the first buffers and is recomputed with
    # the worst-case ones; the result must not depend on which pass produced it
    from coverage_env.geometry import batched

    q = get_scenario("paper-fig1").make_domain()
    dens = get_scenario("paper-fig1").make_density()
    rng = np.random.default_rng(3)
    pts = np.stack([q.sample_uniform(rng, 40) for _ in range(3)])
    ref = batched_partition(pts, q, dens, np.zeros(3))
    monkeypatch.setattr(batched, "_VERTICES_PER_AGENT", per_agent)
    got = batched_partition(pts, q, dens, np.zeros(3))
    for key in ("vertices", "offsets", "neighbor_index", "neighbor_offsets", "mass", "cost"):
        np.testing.assert_array_equal(getattr(got, key), getattr(ref, key), err_msg=key)
    for b in range(3):  # and the bound itself holds: 6 n - 6 + kq incidences at most
        e = ref.env(b)
        assert e.offsets[-1] <= 6 * 40 - 6 + q.vertices.shape[0]


def test_concat_batches__joined_ranges_equal_the_whole_batch() -> None:
    from coverage_env.geometry.batched import concat_batches

    sc = get_scenario("moving-target")
    q, dens = sc.make_domain(), sc.make_density()
    rng = np.random.default_rng(2)
    pts = np.stack([q.sample_uniform(rng, 9) for _ in range(6)])
    t = np.linspace(0.0, 1.0, 6)
    whole = batched_partition(pts, q, dens, t)
    parts = [batched_partition(pts[a:b], q, dens, t[a:b]) for a, b in ((0, 1), (1, 4), (4, 6))]
    joined = concat_batches(parts)
    for key in BatchedPartitionFields:
        np.testing.assert_array_equal(getattr(joined, key), getattr(whole, key), err_msg=key)
    with pytest.raises(ValueError, match="at least one"):
        concat_batches([])
    other = batched_partition(pts[:1, :5], q, dens, t[:1])
    with pytest.raises(ValueError, match="n = 9"):
        concat_batches([parts[0], other])


def test_batched_partition__density_without_compiled_form_equals_the_engine() -> None:
    """A user callable (no compiled form) is integrated env by env by the engine: the same
    numbers as partition(), at each env's own time, for the ring of Figure 2."""
    from coverage_env.densities import DensityFunction

    sc = get_scenario("paper-fig2")
    q, ring = sc.make_domain(), sc.make_density()
    dens = DensityFunction(lambda x, t: ring(x) * (1.0 + 0.5 * np.sin(t)), static=False,
                           subdivisions=ring.subdivisions)  # fmt: skip
    assert dens.compiled_form(0.0) is None
    rng = np.random.default_rng(1)
    pts = np.stack([q.sample_uniform(rng, 16) for _ in range(4)])
    t = np.array([0.0, 0.5, 0.5, 1.5])
    got = batched_partition(pts, q, dens, t)
    for b in range(4):
        ref = partition(pts[b], q, dens, t[b], compute_mec=False, compute_rates=False)
        env = got.env(b)
        for key in ("vertices", "mass", "centroid", "neighbor_index"):
            np.testing.assert_array_equal(getattr(env, key), getattr(ref, key), err_msg=key)
        assert env.cost == ref.cost
    with pytest.raises(ValueError, match=r"env 3: .*points\[2\]"):
        bad = pts.copy()
        bad[3, 2] = [5.0, 5.0]
        batched_partition(bad, q, dens, t)


def test_batched_partition__bad_point_names_env_and_index() -> None:
    q = get_scenario("uniform").make_domain()
    pts = np.full((3, 4, 2), 0.5) + np.arange(4)[None, :, None] * 0.1
    pts[2, 1] = [2.0, 0.5]
    with pytest.raises(ValueError, match=r"env 2.*1"):
        batched_partition(pts, q)
    with pytest.raises(ValueError, match="shape"):
        batched_partition(pts[0], q)


def test_vector__shapes_and_dtypes() -> None:
    venv = VectorCoverageEnv(num_envs=3, scenario="paper-fig1", n_agents=5)
    obs, infos = venv.reset(seed=0)
    D = venv.obs_dim
    assert obs.shape == (3, 5, D) and obs.dtype == np.float32
    assert venv.observation_space.shape == (3, 5, D)
    assert venv.agent_observation_space.shape == (D,)
    assert venv.single_observation_space.shape == (venv.num_agents, D)
    assert venv.action_space.shape == (3, 5, 2)
    assert venv.observation_space.contains(obs)
    obs, rew, term, trunc, infos = venv.step(venv.action_space.sample())
    assert obs.shape == (3, 5, D) and obs.dtype == np.float32
    assert rew.shape == (3, 5) and rew.dtype == np.float64
    assert term.shape == trunc.shape == (3, 5) and term.dtype == trunc.dtype == np.bool_
    assert infos["cost"].shape == (3,) and infos["mass"].shape == (3, 5)
    assert infos["centroid"].shape == (3, 5, 2)
    assert venv.positions.shape == (3, 5, 2)
    # team reward: every agent gets -H_V n / (M A)
    expect = -infos["cost"] * 5 / (infos["mass"].sum(axis=1) * venv.config.domain.area)
    np.testing.assert_allclose(rew, np.repeat(expect[:, None], 5, axis=1), rtol=1e-12)
    assert np.all(venv.config.domain.contains(venv.positions.reshape(-1, 2)))


def test_vector__dict_observations_have_the_parallel_blocks(make_env) -> None:
    venv = VectorCoverageEnv(num_envs=2, scenario="uniform", n_agents=4, observation="dict")
    env = make_env(n_agents=4, observation="dict")
    obs, _ = venv.reset(seed=4)
    ref, _ = env.reset(seed=5)  # env 1 of the vector env
    assert set(obs) == set(ref["agent_0"])
    for k, v in obs.items():
        assert v.shape == (2, 4, *ref["agent_0"][k].shape)
        np.testing.assert_array_equal(v[1, 2], ref["agent_2"][k])
    assert venv.observation_space.contains(obs)


def test_vector__auto_reset_same_step() -> None:
    from gymnasium.vector import AutoresetMode

    venv = VectorCoverageEnv(num_envs=2, scenario="uniform", n_agents=4, max_cycles=3)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    venv.reset(seed=1)
    zero = np.zeros((2, 4, 2))
    for k in range(1, 3):
        obs, _, term, trunc, infos = venv.step(zero)
        assert not trunc.any() and "final_obs" not in infos
        assert (infos["step"] == k).all()
    before = venv.positions
    obs, rew, term, trunc, infos = venv.step(zero)
    assert trunc.all() and not term.any()
    assert infos["_final_obs"].all() and (infos["step"] == 0).all()
    final = infos["final_obs"]
    assert final.dtype == object and final[0].shape == (4, venv.obs_dim)
    # zero actions: the last observation is that of the unchanged positions, and differs
    # from the first observation of the new episode returned in obs
    assert not np.array_equal(final[0], obs[0])
    assert infos["final_info"]["cost"].shape == (2,) and infos["final_info"]["_cost"].all()
    assert not np.array_equal(venv.positions, before)
    _, _, _, trunc, infos = venv.step(zero)
    assert not trunc.any() and (infos["step"] == 1).all()


def test_vector__reset_seeding_rule(make_env) -> None:
    a = VectorCoverageEnv(num_envs=3, scenario="uniform", n_agents=4)
    b = VectorCoverageEnv(num_envs=3, scenario="uniform", n_agents=4)
    a.reset(seed=10)
    b.reset(seed=[10, 11, 12])
    np.testing.assert_array_equal(a.positions, b.positions)
    env = make_env(n_agents=4)
    env.reset(seed=12)
    np.testing.assert_array_equal(a.positions[2], env.positions)
    # reset() continues each env's generator, as the parallel env's reset() does
    a.reset()
    env.reset()
    np.testing.assert_array_equal(a.positions[2], env.positions)
    with pytest.raises(ValueError, match="entries"):
        a.reset(seed=[1, 2])
    with pytest.raises(ValueError, match=r"seed\[1\]"):
        a.reset(seed=[1, -2, 3])


def test_vector__reset_mask_resets_only_those_envs() -> None:
    venv = VectorCoverageEnv(num_envs=3, scenario="uniform", n_agents=4)
    venv.reset(seed=0)
    venv.step(np.ones((3, 4, 2)))
    before = venv.positions
    obs, infos = venv.reset(options={"reset_mask": np.array([False, True, False])})
    after = venv.positions
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    assert not np.array_equal(after[1], before[1])
    np.testing.assert_array_equal(venv.steps, [1, 0, 1])
    # the merged partition is that of the new positions
    ref = partition(after[1], venv.config.domain, venv.config.density)
    assert venv.partition.env(1).cost == ref.cost


def test_vector__bad_actions_name_env_and_agent_and_leave_state() -> None:
    venv = VectorCoverageEnv(num_envs=3, scenario="uniform", n_agents=4)
    venv.reset(seed=0)
    before = venv.positions
    act = np.zeros((3, 4, 2))
    act[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"env 2, agent 'agent_3'"):
        venv.step(act)
    act[2, 3, 1] = np.inf
    with pytest.raises(ValueError, match=r"env 2, agent 'agent_3'"):
        venv.step(act)
    with pytest.raises(ValueError, match=r"shape \(3, 4, 2\)"):
        venv.step(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="numeric"):
        venv.step([["a"]])
    np.testing.assert_array_equal(venv.positions, before)
    np.testing.assert_array_equal(venv.steps, [0, 0, 0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": 2, "failure_prob": 1.5}, "failure_prob"),
        ({"num_envs": 2, "failure_schedule": {0: [0]}}, "failure_schedule"),
        ({"num_envs": 2, "render_mode": "human"}, "render_mode"),
        ({"num_envs": 2, "n_agents": 0}, "n_agents"),
    ],
)
def test_vector__bad_construction_raises(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        VectorCoverageEnv(**kwargs)


def test_vector__step_before_reset_raises() -> None:
    with pytest.raises(ValueError, match="reset"):
        VectorCoverageEnv(num_envs=2).step(np.zeros((2, 16, 2)))


def test_vector__coincident_agents_are_held_back_as_in_the_parallel_env(make_env) -> None:
    # agents 0 and 1 of env 1 are pushed into the corner (0, 0) of the unit square: both
    # would be projected onto the vertex, so the env holds them back
    kw = {"scenario": "uniform", "n_agents": 3, "max_speed": 1.0, "dt": 0.1}
    start = np.array([[[0.5, 0.5], [0.6, 0.6], [0.2, 0.8]]] * 3)
    start[1, :2] = [[0.004, 0.002], [0.002, 0.004]]
    act = np.zeros((3, 3, 2))
    act[:, :2] = -1.0
    venv = VectorCoverageEnv(num_envs=3, **kw)
    venv.reset(seed=0, options={"initial_positions": start})
    venv.step(act)
    for b in range(3):
        env = make_env(**kw)
        env.reset(seed=b, options={"initial_positions": start[b]})
        env.step({a: act[b, i] for i, a in enumerate(env.possible_agents)})
        np.testing.assert_array_equal(venv.positions[b], env.positions)
        np.testing.assert_array_equal(venv.state.velocities[b], env._state.velocities)
    np.testing.assert_array_equal(venv.positions[1, :2], start[1, :2])  # held back
    assert not np.array_equal(venv.positions[0, :2], start[0, :2])


def test_vector__threaded_evaluation_names_the_bad_env(monkeypatch) -> None:
    # defensive: positions come out of the dynamics inside Q, but a bad one must still be
    # reported by its env index in the whole batch, not within a thread's range
    from coverage_env.dynamics import AgentState

    monkeypatch.setenv("COVERAGE_ENV_NUM_THREADS", "2")
    venv = VectorCoverageEnv(num_envs=4, scenario="uniform", n_agents=3, parallel=True)
    venv.reset(seed=0)
    pos = venv.positions.copy()
    pos[3, 1] = np.nan
    st = AgentState(pos, np.zeros_like(pos), np.zeros(pos.shape[:2]))
    with pytest.raises(ValueError, match=r"env 3: points\[1\]"):
        venv._core.evaluate(st, np.zeros(4))


def test_vector__reference_geometry_matches_parallel_envs() -> None:
    kw = {"scenario": "uniform", "n_agents": 4, "max_cycles": 3, "geometry_method": "reference"}
    _assert_same(_rollout_pair(kw, B=2, steps=4))


def test_vector__rgb_array_frame_of_one_env() -> None:
    pytest.importorskip("pygame", reason="rendering needs the optional render extra (pygame-ce)")
    venv = VectorCoverageEnv(num_envs=2, scenario="uniform", n_agents=4, render_mode="rgb_array",
                             render_size=128)  # fmt: skip
    venv.reset(seed=0)
    frame = venv.render(1)
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    assert not np.array_equal(frame, venv.render(0))  # different agents drawn
    with pytest.raises(ValueError, match="env_index"):
        venv.render(2)
    venv.close()


def test_vector__initial_positions_option_checked() -> None:
    venv = VectorCoverageEnv(num_envs=2, scenario="uniform", n_agents=3)
    with pytest.raises(ValueError, match="initial_positions"):
        venv.reset(options={"initial_positions": np.zeros((2, 2, 2))})
    bad = np.array([[[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]], [[0.1, 0.1], [0.5, 0.5], [2.0, 0.5]]])
    with pytest.raises(ValueError, match="env 1"):
        venv.reset(options={"initial_positions": bad})


@pytest.mark.parametrize("scenario", ["paper-fig1", "uniform", "moving-target"])
def test_vector__threaded_and_single_thread_runs_are_identical(scenario: str, monkeypatch) -> None:
    """parallel=True splits geometry and observations over threads: same numbers."""
    monkeypatch.setenv("COVERAGE_ENV_NUM_THREADS", "2")  # threaded on any machine
    a = VectorCoverageEnv(num_envs=5, scenario=scenario, n_agents=7, parallel=True)
    b = VectorCoverageEnv(num_envs=5, scenario=scenario, n_agents=7, parallel=False)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    np.testing.assert_array_equal(oa, ob)
    rng = np.random.default_rng(0)
    for _ in range(12):
        act = rng.uniform(-1, 1, size=(5, 7, 2))
        ra, rb = a.step(act), b.step(act)
        for x, y in zip(ra[:4], rb[:4]):
            np.testing.assert_array_equal(x, y)
        for key in ("cost", "mass", "centroid", "cost_i"):
            np.testing.assert_array_equal(ra[4][key], rb[4][key])
    pa, pb = a.partition, b.partition  # the joined range partitions equal the whole
    for key in ("vertices", "offsets", "neighbor_index", "neighbor_offsets", "gradient", "t"):
        np.testing.assert_array_equal(getattr(pa, key), getattr(pb, key), err_msg=key)
    with pytest.raises(ValueError, match="parallel"):
        VectorCoverageEnv(num_envs=2, scenario="uniform", parallel="yes")
