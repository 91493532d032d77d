"""Record the golden trajectories (``python -m tests.golden.record``); see ``cases.py``."""

from __future__ import annotations

import gzip
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from .cases import (
    CASES,
    SEEDS,
    STEPS,
    VECTOR_CASES,
    B,
    h32,
    integral_free,
    integral_part,
    make_kwargs,
    neighbor_lists,
    sha,
    uses_lloyd,
)

PATH = Path(__file__).with_name("trajectories.pkl.gz")
INTEGRAL_KEYS = ("mass", "centroid", "cost_i", "cost", "cost_lower_bound", "covering_radius")


def flat_obs(obs: Any, layout: dict[str, slice]) -> np.ndarray:
    if isinstance(obs, dict):
        return np.concatenate([np.asarray(obs[k]).reshape(-1) for k in layout])
    return np.asarray(obs)


def parallel_step_record(
    env: Any, obs: dict, rew: dict | None, term: dict | None, trunc: dict | None, infos: dict
) -> dict[str, Any]:
    layout = env._layout if hasattr(env, "_layout") else env.unwrapped._layout
    names = sorted(obs, key=lambda a: int(a.split("_")[1]))
    o = np.stack([flat_obs(obs[a], layout) for a in names]) if names else np.zeros((0, 1))
    rec: dict[str, Any] = {
        "names": names,
        "positions": env.positions.copy(),
        "obs_sha": sha(integral_free(o, layout)),
        "obs_integral": integral_part(o, layout).astype(np.float64),
        "rewards": None if rew is None else np.array([rew[a] for a in names]),
        "term": None if term is None else [bool(term[a]) for a in names],
        "trunc": None if trunc is None else [bool(trunc[a]) for a in names],
        "failed": [bool(infos[a].get("failed", False)) for a in names],
        "neighbors": [neighbor_lists(infos[a]) for a in names],
        "info_keys": [sorted(infos[a]) for a in names],
    }
    for k in INTEGRAL_KEYS:
        rec["info_" + k] = [
            np.asarray(infos[a][k], dtype=np.float64) if k in infos[a] else None for a in names
        ]
    return rec


def lloyd_actions(env: Any, infos: dict, agents: list[str]) -> dict[str, np.ndarray]:
    p = env.positions
    out = {}
    for i, a in enumerate(agents):
        c = np.asarray(infos[a]["centroid"]) if "centroid" in infos[a] else p[i]
        out[a] = np.clip(3.0 * (c - p[i]), -1, 1).astype(np.float32)
    return out


def run_parallel(name: str, kw: dict[str, Any], seed: int, case_index: int) -> list[dict]:
    from coverage_env import voronoi_coverage_v0

    env = voronoi_coverage_v0.parallel_env(**make_kwargs(kw))
    rng = np.random.default_rng(1000 + 17 * case_index + seed)
    obs, infos = env.reset(seed=seed)
    out = [parallel_step_record(env, obs, None, None, None, infos)]
    for _ in range(STEPS):
        if not env.agents:
            obs, infos = env.reset()
            out.append({"reset": True, **parallel_step_record(env, obs, None, None, None, infos)})
            continue
        if uses_lloyd(name):
            act = lloyd_actions(env, infos, env.agents)
        else:
            act = {a: rng.uniform(-1.2, 1.2, 2).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(act)
        out.append(parallel_step_record(env, obs, rew, term, trunc, infos))
    return out


def vector_step_record(venv: Any, obs: Any, rew: Any, term: Any, trunc: Any, infos: dict) -> dict:
    from coverage_env.observations import observation_layout

    layout = observation_layout(venv.config.observation)
    o = flat_vector_obs(obs, layout)
    rec: dict[str, Any] = {
        "positions": venv.positions.copy(),
        "obs_sha": sha(integral_free(o, layout)),
        "obs_integral": integral_part(o, layout).astype(np.float64),
        "rewards": None if rew is None else np.asarray(rew, dtype=np.float64).copy(),
        "term": None if term is None else np.asarray(term).copy(),
        "trunc": None if trunc is None else np.asarray(trunc).copy(),
        "steps": np.asarray(infos["step"]).copy(),
    }
    for k in INTEGRAL_KEYS:
        rec["info_" + k] = np.asarray(infos[k], dtype=np.float64).copy()
    if "final_obs" in infos:
        fo = infos["final_obs"]
        rec["final_obs_sha"] = sha(
            *[
                integral_free(flat_vector_obs(fo[b], layout, 1), layout)
                for b in range(len(fo))
                if fo[b] is not None
            ]
        )
        rec["final_cost"] = np.asarray(infos["final_info"]["cost"], dtype=np.float64).copy()
    return rec


def flat_vector_obs(obs: Any, layout: dict[str, slice], lead: int = 2) -> np.ndarray:
    """(..., D) flat observations from a flat array or a dict of (lead axes, *block) blocks."""
    if isinstance(obs, dict):
        blocks = [np.asarray(obs[k]) for k in layout]
        return np.concatenate([v.reshape(*v.shape[:lead], -1) for v in blocks], axis=-1)
    return np.asarray(obs)


def run_vector(name: str, kw: dict[str, Any], seed: int, case_index: int) -> list[dict]:
    from coverage_env.vector import VectorCoverageEnv

    venv = VectorCoverageEnv(num_envs=B, **make_kwargs(kw))
    rng = np.random.default_rng(5000 + 17 * case_index + seed)
    obs, infos = venv.reset(seed=seed)
    out = [vector_step_record(venv, obs, None, None, None, infos)]
    for _ in range(STEPS):
        if uses_lloyd(name):
            act = np.clip(3.0 * (infos["centroid"] - venv.positions), -1, 1)
        else:
            act = rng.uniform(-1.2, 1.2, (B, venv.num_agents, 2))
        obs, rew, term, trunc, infos = venv.step(act)
        out.append(vector_step_record(venv, obs, rew, term, trunc, infos))
    return out


# quantities that come from density integrals (or, when agents follow their centroids,
# depend on them): kept as float32 values too, compared to a relative tolerance
FLOAT_KEYS = (
    "rewards",
    "obs_integral",
    "final_cost",
    *("info_" + k for k in INTEGRAL_KEYS if k != "covering_radius"),
)


def _flat(v: Any) -> np.ndarray:
    if v is None:
        return np.zeros(0, dtype=np.float32)
    if isinstance(v, list):
        parts = [_flat(x) for x in v]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.float32)
    return np.asarray(v, dtype=np.float64).astype(np.float32).ravel()


def digest(records: list[dict], lloyd: bool = False) -> dict[str, Any]:
    """One 32-bit hash per step and quantity (uint32 arrays), the float32 values of the
    quantities in ``FLOAT_KEYS`` (and of the positions when the agents follow their
    centroids, ``lloyd``) under ``"values"``, and the team cost per step (float64, for the
    message when a comparison fails)."""
    keys = sorted({k for r in records for k in r})
    out: dict[str, Any] = {
        k: np.array([h32(r.get(k)) for r in records], dtype=np.uint32) for k in keys
    }
    floats = [k for k in keys if k in FLOAT_KEYS or (lloyd and k == "positions")]
    out["values"] = {k: [_flat(r.get(k)) for r in records] for k in floats}
    out["cost_value"] = np.array(
        [
            np.nan
            if r.get("info_cost") is None
            else float(np.ravel([np.nan if c is None else c for c in r["info_cost"]])[0])
            for r in records
        ]
    )
    return out


def record() -> dict[str, Any]:
    data: dict[str, Any] = {"parallel": {}, "vector": {}}
    for ci, (name, kw) in enumerate(CASES):
        for seed in SEEDS:
            recs = run_parallel(name, kw, seed, ci)
            data["parallel"][(name, seed)] = digest(recs, uses_lloyd(name))
    for ci, (name, kw) in enumerate(VECTOR_CASES):
        for seed in SEEDS:
            recs = run_vector(name, kw, seed, ci)
            data["vector"][(name, seed)] = digest(recs, uses_lloyd(name))
    return data


if __name__ == "__main__":
    d = record()
    with gzip.open(PATH, "wb") as f:
        pickle.dump(d, f, protocol=4)
    print(f"wrote {PATH} ({PATH.stat().st_size / 1e3:.0f} kB)")
