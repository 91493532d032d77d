"""Golden trajectories: the cases, how they are driven, and how a step is digested.

``python -m tests.golden.record`` writes ``trajectories.npz`` (run it only to accept a
deliberate change, and say why in the commit); ``tests/coverage_env/envs/test_golden.py`` replays every case
and compares. Actions come from a generator of their own (seeded per case), so positions
depend only on the dynamics and are compared bit for bit, as are observations (the blocks
that do not come from density integrals), neighbour sets and the step bookkeeping. Values
that come from density integrals (rewards, masses, centroids, H_i, H_V and its bounds) are
hashed too and kept as float32 values, compared to a relative 1e-5 where the hash differs,
so that a more accurate quadrature is a visible, bounded change rather than a broken hash
(and, for the cases whose agents follow their centroids, the positions likewise).

The recording must run on the release itself, e.g. from ``tests/``:
``PYTHONPATH=<checkout of 58621ec> python -m golden.record``.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

STEPS = 50
SEEDS = (0, 3)
N = 6

# (name, kwargs): every scenario x dynamics, then sensing, rewards, observations, failures,
# info level and termination variants on a few of them
CASES: list[tuple[str, dict[str, Any]]] = []
for _sc in ("paper-fig1", "paper-fig2", "paper-fig3", "line", "moving-target", "uniform"):
    for _dyn in ("single_integrator", "double_integrator", "unicycle"):
        CASES.append((f"{_sc}/{_dyn}", {"scenario": _sc, "dynamics": _dyn}))
CASES += [
    ("fig1/sense-R", {"scenario": "paper-fig1", "sensing_radius": 0.4}),
    ("fig1/sense-adaptive", {"scenario": "paper-fig1", "sensing_radius": "adaptive"}),
    (
        "uniform/sense-R-mc",
        {"scenario": "uniform", "sensing_radius": 0.3, "include_mass_centroid": True},
    ),
    (
        "moving/sense-R-double",
        {"scenario": "moving-target", "sensing_radius": 0.5, "dynamics": "double_integrator"},
    ),
    ("fig1/local", {"scenario": "paper-fig1", "reward": "local"}),
    ("fig1/improvement", {"scenario": "paper-fig1", "reward": "improvement"}),
    ("fig1/mass-centroid", {"scenario": "paper-fig1", "include_mass_centroid": True}),
    ("fig2/dict", {"scenario": "paper-fig2", "observation": "dict"}),
    ("uniform/minimal", {"scenario": "uniform", "info_level": "minimal"}),
    (
        "fig1/minimal-unicycle",
        {"scenario": "paper-fig1", "info_level": "minimal", "dynamics": "unicycle"},
    ),
    ("uniform/short-episodes", {"scenario": "uniform", "max_cycles": 20}),
    (
        "fig1/patch0",
        {"scenario": "paper-fig1", "patch_size": 0, "max_neighbors": 3, "max_vertices": 6},
    ),
    (
        "uniform/converge",
        {"scenario": "uniform", "terminate_on_convergence": 0.02, "max_cycles": 45},
    ),
    (
        "fig1/failures-schedule",
        {"scenario": "paper-fig1", "failure_schedule": {3: [1], 10: ["agent_4", 0]}},
    ),
    ("uniform/failures-prob", {"scenario": "uniform", "failure_prob": 0.02}),
    ("line/failures-minimal", {"scenario": "line", "failure_prob": 0.03, "info_level": "minimal"}),
    (
        "fig3/failures-sense",
        {"scenario": "paper-fig3", "failure_schedule": {5: [2]}, "sensing_radius": 0.5},
    ),
]
# the vector env: the cases without failures, B = 3, short episodes so that auto-resets occur
VECTOR_CASES = [
    (name, {**kw, "max_cycles": min(kw.get("max_cycles", 20), 20)})
    for name, kw in CASES
    if "failure_schedule" not in kw and "failure_prob" not in kw
]
B = 3


def make_kwargs(kw: dict[str, Any]) -> dict[str, Any]:
    out = {"n_agents": N, "max_cycles": STEPS + 10}
    out.update(kw)
    return out


def uses_lloyd(name: str) -> bool:
    """Cases driven toward the centroids (to exercise termination), the others randomly."""
    return name.endswith("converge")


def sha(*arrays: Any) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def h32(obj: Any) -> int:
    """A 32-bit hash of a nested structure of arrays, numbers, strings, lists and None."""
    h = hashlib.sha256()

    def feed(o: Any) -> None:
        if o is None:
            h.update(b"N")
        elif isinstance(o, (list, tuple)):
            h.update(b"[%d" % len(o))
            for x in o:
                feed(x)
        elif isinstance(o, str):
            h.update(b"s" + o.encode())
        else:
            a = np.ascontiguousarray(o)
            if a.dtype.kind == "f":
                a = a.astype(np.float64)
            elif a.dtype.kind in "iu":
                a = a.astype(np.int64)
            h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())

    feed(obj)
    return int.from_bytes(h.digest()[:4], "little")


def integral_free(obs: np.ndarray, layout: dict[str, slice]) -> np.ndarray:
    """Observation columns that do not come from density integrals."""
    keep = np.ones(obs.shape[-1], dtype=bool)
    for key in ("mass", "centroid"):
        if key in layout:
            keep[layout[key]] = False
    return obs[..., keep]


def integral_part(obs: np.ndarray, layout: dict[str, slice]) -> np.ndarray:
    cols = [np.arange(obs.shape[-1])[layout[k]] for k in ("mass", "centroid") if k in layout]
    if not cols:
        return np.zeros((*obs.shape[:-1], 0), dtype=obs.dtype)
    return obs[..., np.concatenate(cols)]


def neighbor_lists(info: dict[str, Any]) -> list[int] | None:
    """The valid neighbour indices of one agent's info, in order, from either the ragged
    form or the padded form with a mask."""
    if "neighbors" not in info:
        return None
    nb = np.asarray(info["neighbors"])
    if "neighbors_mask" in info:
        nb = nb[np.asarray(info["neighbors_mask"], dtype=bool)]
    return [int(x) for x in nb]
