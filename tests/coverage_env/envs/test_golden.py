"""Golden trajectories recorded from release 58621ec (before the batch-first core): every
scenario x dynamics, sensing, rewards, observation forms, failures, info levels and
termination, parallel and vector env, 2 seeds x 50 steps. The current code reproduces them
bit for bit: positions, observations, terminations, neighbour sets and the geometric infos;
values that come from density integrals (rewards, masses, centroids, H_i, H_V) to the
release's own quadrature error (see ``INTEGRAL_RTOL``), since the error-controlled quadrature
changed them (see ``tests/golden/cases.py``). Deliberate changes since then, applied here before
comparing: the default infos became fixed-shape (the ragged neighbour lists are
``info_level="ragged"``), and a failed agent's info carries every key (zeros)."""

from __future__ import annotations

import gzip
import pickle

import numpy as np
import pytest

from tests.golden import cases, record

with gzip.open(record.PATH, "rb") as _f:
    GOLDEN = pickle.load(_f)


def _scenario(name: str) -> str:
    kw = dict(cases.CASES)[name]
    return str(kw.get("scenario", "paper-fig1"))


def _ragged(kw: dict) -> dict:
    """The old default info level under its new name, where the env has it."""
    from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv

    kw = dict(kw)
    if kw.get("info_level", "full") == "full" and "ragged" in getattr(
        VoronoiCoverageEnv, "INFO_LEVELS", ()
    ):
        kw["info_level"] = "ragged"
    return kw


def _canonical(recs: list[dict]) -> list[dict]:
    """A failed agent's info as the release wrote it: only ``failed``."""
    out = []
    for r in recs:
        r = dict(r)
        if "failed" in r and "info_keys" in r:
            r["info_keys"] = [
                ["failed"]
                if f
                else [k for k in keys if k not in ("neighbors_mask", "num_neighbors")]
                for f, keys in zip(r["failed"], r["info_keys"])
            ]
            for k in record.INTEGRAL_KEYS:
                r["info_" + k] = [None if f else v for f, v in zip(r["failed"], r["info_" + k])]
            r["neighbors"] = [None if f else v for f, v in zip(r["failed"], r["neighbors"])]
        out.append(r)
    return out


# Values that come from density integrals are compared to the release's own quadrature
# error (its fixed rule was off by up to about 1 % on the elliptic disk's jump, 0.5 % on
# the sharp ring and below 1e-3 on the smooth densities; the error-controlled quadrature
# that replaced it is more accurate), relative to the quantity's magnitude at that step;
# everything else bit for bit.
INTEGRAL_RTOL = {"paper-fig2": 1e-2, "paper-fig3": 2e-2}
INTEGRAL_RTOL_SMOOTH = 2e-3


def _compare(name: str, seed: int, got: dict, want: dict) -> None:
    rtol = INTEGRAL_RTOL.get(_scenario(name), INTEGRAL_RTOL_SMOOTH)
    assert sorted(got) == sorted(want), f"{name} seed {seed}: quantities differ"
    floats = want["values"]
    for key in sorted(want):
        if key in ("cost_value", "values"):
            continue
        bad = np.flatnonzero(got[key] != want[key])
        if bad.size and key in floats:
            for step in bad:
                a, b = got["values"][key][step], floats[key][step]
                assert a.shape == b.shape, f"{name} seed {seed}: {key} shape at step {step}"
                scale = np.abs(b).max(initial=0.0)  # the quantity's magnitude at this step
                err = np.abs(a - b) / (scale if scale > 0 else 1.0)
                assert err.max(initial=0.0) <= rtol, (
                    f"{name} seed {seed}: {key} at step {step} differs by {err.max():.2e} "
                    f"relative (> {rtol})"
                )
            continue
        assert bad.size == 0, (
            f"{name} seed {seed}: {key} differs from step {bad[0]} on "
            f"(cost then {got['cost_value'][bad[0]]!r}, golden {want['cost_value'][bad[0]]!r})"
        )


@pytest.mark.parametrize("ci,name", list(enumerate(n for n, _ in cases.CASES)))
def test_golden__parallel_env_reproduces_release(ci: int, name: str) -> None:
    kw = _ragged(cases.CASES[ci][1])
    for seed in cases.SEEDS:
        got = record.digest(
            _canonical(record.run_parallel(name, kw, seed, ci)), cases.uses_lloyd(name)
        )
        _compare(name, seed, got, GOLDEN["parallel"][(name, seed)])


# the paper-fig3 cases (error-controlled quadrature, B envs) take most of the file's time: slow;
# the parallel env replays them in the default suite
@pytest.mark.parametrize(
    "ci,name",
    [
        pytest.param(ci, n, marks=pytest.mark.slow) if n.startswith("paper-fig3/") else (ci, n)
        for ci, n in enumerate(n for n, _ in cases.VECTOR_CASES)
    ],
)
def test_golden__vector_env_reproduces_release(ci: int, name: str) -> None:
    kw = cases.VECTOR_CASES[ci][1]
    for seed in cases.SEEDS:
        got = record.digest(record.run_vector(name, kw, seed, ci), cases.uses_lloyd(name))
        _compare(name, seed, got, GOLDEN["vector"][(name, seed)])
