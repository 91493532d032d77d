"""Compiled density forms: the kernels' own evaluation of the built-in densities agrees with
the densities' numpy values (the node path), the vectorised exp is accurate, subclasses
that change the values are not mistaken for the built-ins, and the batched kernel gives
the single-env engine's numbers, threaded or not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coverage_env import densities as D
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry import cell_integrals, partition
from coverage_env.geometry.batched import batched_partition

SQUARE = ConvexPolygon.unit_square()
FIG1 = ConvexPolygon.paper_fig1()


def _node_path(dens: D.Density) -> D.DensityFunction:
    """The same values through a user callable (no compiled form: nodes + numpy)."""
    return D.DensityFunction(
        lambda q, t: dens(q, t),
        derivative=lambda q, t: dens.time_derivative(q, t),
        static=dens.is_static,
        subdivisions=dens.subdivisions,
    )


BUILT_INS = [
    ("gaussian", FIG1, D.Gaussian((0.35, 0.25), 0.1)),
    ("gaussian-full-cov", SQUARE, D.Gaussian((0.3, 0.6), [[0.05, 0.02], [0.02, 0.03]], 2.5)),
    (
        "mixture",
        SQUARE,
        D.GaussianMixture([[0.2, 0.2], [0.8, 0.7]], [0.02, [0.05, 0.01]], [1.0, 0.5]),
    ),
    ("line", SQUARE, D.Line(1.0, -1.0, 0.1, k=50.0)),
    ("ring", ConvexPolygon.box(-1.5, -1.5, 1.5, 1.5), D.EllipseRing()),
    ("disk", ConvexPolygon.box(-1.5, -1.5, 1.5, 1.5), D.EllipseDisk()),
    ("moving-target", SQUARE, D.MovingTarget.circle((0.5, 0.5), 0.3, omega=0.7, k=8.0)),
]


@pytest.mark.parametrize("name,domain,dens", BUILT_INS, ids=[b[0] for b in BUILT_INS])
def test_compiled_form__partition_equals_the_node_path(name, domain, dens) -> None:
    assert dens.compiled_form(0.4) is not None
    rng = np.random.default_rng(5)
    for n in (1, 5, 16):
        p = domain.sample_uniform(rng, n)
        # with error control each path meets 1e-6 (the compiled one also splits the leaves
        # that a narrow Gaussian term could hide in first, so their leaves may differ)
        fast = partition(p, domain, dens, 0.4)
        slow = partition(p, domain, _node_path(dens), 0.4)
        scale = slow.mass.max()
        assert np.all(fast.integration_error <= 1e-6) and np.all(slow.integration_error <= 1e-6)
        np.testing.assert_allclose(fast.mass, slow.mass, rtol=2.5e-6, atol=1e-12 * scale)
        # the same rule on the same leaves: the same numbers to rounding
        fast = partition(p, domain, dens, 0.4, tol=math.inf)
        slow = partition(p, domain, _node_path(dens), 0.4, tol=math.inf)
        np.testing.assert_array_equal(fast.vertices, slow.vertices)
        scale = slow.mass.max()
        np.testing.assert_allclose(fast.mass, slow.mass, rtol=1e-12, atol=1e-14 * scale)
        np.testing.assert_allclose(fast.centroid, slow.centroid, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.cost, slow.cost, rtol=1e-12)
        np.testing.assert_allclose(fast.cost_lower_bound, slow.cost_lower_bound, rtol=1e-11)
        if not dens.is_static:  # M_dot, C_dot from the form's exact d(phi)/dt
            rs = np.abs(slow.mass_rate).max()
            np.testing.assert_allclose(fast.mass_rate, slow.mass_rate, atol=1e-12 * rs)
            np.testing.assert_allclose(fast.centroid_rate, slow.centroid_rate, atol=1e-10)
            assert np.abs(fast.mass_rate).max() > 0


def test_compiled_form__cell_integrals_use_it_too() -> None:
    dens = D.Gaussian((0.35, 0.25), 0.1)
    P = partition(FIG1.sample_uniform(np.random.default_rng(1), 9), FIG1, dens)
    m, c, j, mr, cr = cell_integrals(P.vertices, P.offsets, P.points, dens, domain=FIG1)
    np.testing.assert_array_equal(m, P.mass)
    np.testing.assert_array_equal(c, P.centroid)
    m2, *_ = cell_integrals(P.vertices, P.offsets, P.points, _node_path(dens), domain=FIG1)
    np.testing.assert_allclose(m, m2, rtol=2e-6)  # edge integrals against the 2-D rule, to tol
    # the fixed rule evaluates the form on the node path's nodes: equal to rounding
    args = (P.vertices, P.offsets, P.points)
    m3, *_ = cell_integrals(*args, dens, domain=FIG1, tol=float("inf"))
    m4, *_ = cell_integrals(*args, _node_path(dens), domain=FIG1, tol=float("inf"))
    np.testing.assert_allclose(m3, m4, rtol=1e-12)


def test_compiled_form__subclass_with_own_values_is_called() -> None:
    class Brighter(D.Gaussian):
        def __call__(self, q, t=0.0):
            return 2.0 * super().__call__(q, t)

    base = D.Gaussian((0.5, 0.5), 0.1)
    sub = Brighter((0.5, 0.5), 0.1)
    assert base.compiled_form() is not None and sub.compiled_form() is None
    p = [[0.2, 0.3], [0.7, 0.6], [0.4, 0.8]]
    assert partition(p, SQUARE, sub).mass.sum() == pytest.approx(
        2.0 * partition(p, SQUARE, base).mass.sum(), rel=2e-6
    )  # the 2-D rule (called) against the edge integrals (compiled form), both to tol


def test_compiled_form__zero_mass_cells_stay_exact() -> None:
    """Far from a sharp ring the density underflows: exactly zero mass, centroid at the
    generator, no NaN (the kernels' exp returns 0 below its range, as exp does)."""
    dens = D.EllipseRing(k=5000.0)
    dom = ConvexPolygon.box(-3.0, -3.0, 3.0, 3.0)
    p = np.array([[2.9, 2.9], [-2.9, -2.9], [0.0, 0.0], [0.7, 0.0]])
    P = partition(p, dom, dens)
    assert P.mass[0] == 0.0 and P.mass[1] == 0.0
    np.testing.assert_array_equal(P.centroid[:2], p[:2])
    assert np.isfinite(P.centroid).all() and np.isfinite(P.cost)


def test_vectorised_exp__accurate_over_the_double_range() -> None:
    from coverage_env.geometry import _kernels as K

    x = np.concatenate(
        [np.linspace(-708.0, 709.0, 20001), -np.logspace(-12, 2.5, 2001), [0.0, -1e-300]]
    )
    y = x.copy()
    K._exp_inplace(y, np.empty(x.size, dtype=np.int64), x.size)
    ref = np.exp(x)
    assert np.max(np.abs(y - ref) / ref) < 4e-16
    tiny = np.array([-708.5, -745.0, -1e4, -np.inf])
    K._exp_inplace(tiny, np.empty(4, dtype=np.int64), 4)
    assert (tiny == 0.0).all()


@pytest.mark.parametrize("name,domain,dens", BUILT_INS[:2] + BUILT_INS[-1:], ids=str)
def test_batched_kernel__threaded_serial_and_engine_agree_bit_for_bit(name, domain, dens) -> None:
    rng = np.random.default_rng(2)
    B, n = 9, 12
    p = np.stack([domain.sample_uniform(rng, n) for _ in range(B)])
    t = np.linspace(0.0, 0.8, B) if not dens.is_static else np.zeros(B)
    a = batched_partition(p, domain, dens, t, parallel=True)
    b = batched_partition(p, domain, dens, t, parallel=False)
    for k in ("vertices", "offsets", "mass", "centroid", "cost", "neighbor_index"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    for e in range(B):
        ref = partition(p[e], domain, dens, t[e], compute_mec=False, compute_rates=False)
        got = a.env(e)
        np.testing.assert_array_equal(got.vertices, ref.vertices)
        np.testing.assert_array_equal(got.mass, ref.mass)
        np.testing.assert_array_equal(got.centroid, ref.centroid)
        np.testing.assert_array_equal(got.neighbor_index, ref.neighbor_index)
        assert got.cost == ref.cost and got.covering_radius == ref.covering_radius


def test_batched_kernel__cells_that_need_a_larger_buffer() -> None:
    """Many agents on a circle: every cell is a thin wedge, one cell touches all others
    (the centre agent): the buffer grows and the result still equals the engine's."""
    n = 60
    ang = np.linspace(0, 2 * np.pi, n - 1, endpoint=False)
    pts = np.concatenate([[[0.5, 0.5]], 0.5 + 0.1 * np.stack([np.cos(ang), np.sin(ang)], 1)])
    p = np.stack([pts, pts[::-1].copy()])
    got = batched_partition(p, SQUARE, D.Gaussian((0.5, 0.5), 0.2))
    for e in range(2):
        ref = partition(p[e], SQUARE, D.Gaussian((0.5, 0.5), 0.2), compute_mec=False)
        np.testing.assert_array_equal(got.env(e).vertices, ref.vertices)
        assert got.cost[e] == ref.cost


@pytest.mark.parametrize("name,domain,dens", BUILT_INS, ids=[b[0] for b in BUILT_INS])
def test_density_values__compiled_form_equals_the_density(name, domain, dens) -> None:
    from coverage_env.geometry import density_values

    q = np.random.default_rng(4).uniform(-1.6, 1.6, size=(500, 2))
    ref = dens(q, 0.3)
    got = density_values(dens, q, 0.3)
    # the exponent x of phi = e^x is rounded differently (by ~|x| eps): compare log phi
    ok = ref > 1e-300
    x = np.log(ref[ok])
    err = np.abs(np.log(got[ok]) - x)
    assert np.all(err <= 1e-14 * (1.0 + np.abs(x))), err.max()
    assert np.all(got[~ok] <= 1e-300)


def test_density_values__checks_input_and_user_values() -> None:
    from coverage_env.geometry import density_values

    with pytest.raises(ValueError, match=r"shape \(m, 2\)"):
        density_values(D.Gaussian(), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        density_values(D.Gaussian(), [[0.0, np.nan]])
    with pytest.raises(ValueError, match=r"invalid value -1.0 at q\[0\]"):
        density_values(lambda q: -np.ones(len(q)), [[0.1, 0.2]])
    assert density_values(None, [[0.1, 0.2]]).tolist() == [1.0]


def _child_partition(conn) -> None:  # runs in a forked child
    rng = np.random.default_rng(3)
    p = np.stack([SQUARE.sample_uniform(rng, 8) for _ in range(6)])
    conn.send(float(batched_partition(p, SQUARE, D.Gaussian(), parallel=True).cost.sum()))


def test_batched_threads__work_in_a_forked_child() -> None:
    """The thread pool of the parent is not inherited by a forked child (its threads do not
    exist there): the child builds its own instead of waiting forever."""
    import multiprocessing as mp

    rng = np.random.default_rng(3)
    p = np.stack([SQUARE.sample_uniform(rng, 8) for _ in range(6)])
    want = float(batched_partition(p, SQUARE, D.Gaussian(), parallel=True).cost.sum())
    ctx = mp.get_context("fork")
    a, b = ctx.Pipe()
    proc = ctx.Process(target=_child_partition, args=(b,))
    proc.start()
    assert a.poll(60), "the forked child did not finish its threaded partition"
    assert a.recv() == want
    proc.join(10)


def test_batched_threads__count_from_the_environment(monkeypatch) -> None:
    from coverage_env.geometry import batched

    monkeypatch.setenv(batched.THREADS_ENV, "3")
    assert batched.num_threads() == 3
    rng = np.random.default_rng(3)
    p = np.stack([SQUARE.sample_uniform(rng, 8) for _ in range(7)])
    three = batched_partition(p, SQUARE, D.Gaussian(), parallel=True)
    monkeypatch.setenv(batched.THREADS_ENV, "1")
    one = batched_partition(p, SQUARE, D.Gaussian(), parallel=True)
    np.testing.assert_array_equal(three.mass, one.mass)
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv(batched.THREADS_ENV, bad)
        with pytest.raises(ValueError, match="COVERAGE_ENV_NUM_THREADS"):
            batched.num_threads()


def test_run_on_threads__covers_every_env_once_for_any_count() -> None:
    from coverage_env.geometry.batched import run_on_threads

    for B, k in ((1, None), (5, 1), (5, 2), (7, 3), (2, 8)):
        seen = np.zeros(B, dtype=int)

        def mark(b0: int, b1: int, seen=seen) -> None:
            seen[b0:b1] += 1

        run_on_threads(mark, B, k)
        assert (seen == 1).all(), (B, k, seen)

    def boom(b0: int, b1: int) -> None:
        if b0 > 0:
            raise ValueError(f"bad range starting at {b0}")

    with pytest.raises(ValueError, match="bad range"):
        run_on_threads(boom, 4, 2)
