"""The engine's private entries for callers that hold checked arguments (the envs): the
Voronoi path from checked arguments and a compiled form computed once by the caller gives
``partition``'s and ``density_values``' results bit for bit; the layout constants the engine
unpacks by name load without numba."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coverage_env import densities as D
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry import density_values, engine, partition

FIG1 = ConvexPolygon.paper_fig1()


def _same(a: object, b: object) -> None:
    for k, v in vars(a).items():
        w = vars(b)[k]
        if isinstance(v, np.ndarray):
            assert v.dtype == w.dtype and v.tobytes() == w.tobytes(), k
        else:
            assert v == w, k


@pytest.mark.parametrize("tol", [None, math.inf])
@pytest.mark.parametrize(
    "dens",
    [None, D.Gaussian((0.35, 0.25), 0.1), D.EllipseRing(), D.MovingTarget.circle((0.2, 0.1))],
)
def test_voronoi_partition__with_the_callers_form_equals_partition(dens, tol) -> None:
    rng = np.random.default_rng(5)
    p = FIG1.sample_uniform(rng, 16)
    want = partition(p, FIG1, dens, 0.4, compute_mec=False, compute_rates=False, tol=tol)
    d = engine.as_density(dens)
    spec = d.compiled_form(0.4)
    got = engine._voronoi_partition(
        p.copy(), FIG1, d, 0.4, 2.0, None, False, False, engine.check_tol(tol), False, spec
    )
    _same(want, got)
    q = FIG1.sample_uniform(rng, 50)
    assert density_values(d, q, 0.4).tobytes() == engine._density_values(d, q, 0.4, spec).tobytes()


def test_density_values__names_the_first_point_that_is_not_finite() -> None:
    q = np.array([[0.1, 0.2], [0.3, np.inf], [np.nan, 0.0]])
    with pytest.raises(ValueError, match=r"q\[1\] = \[0.3, inf\]"):
        density_values(D.Gaussian(), q)


def test_layout__constants_load_without_numba_and_match_the_kernels() -> None:
    import subprocess
    import sys

    code = (
        "import sys; from coverage_env.geometry import _k_layout as L; "
        "assert 'numba' not in sys.modules; "
        "from coverage_env.geometry import _kernels as K; "
        "assert all(getattr(K, k) == getattr(L, k) for k in L.__all__); "
        "assert (L.N_S, L.N_V) == (8, 4) and L.S_ERR == L.N_S - 1"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
