"""The closed-form Gaussian cell moments (``geometry._gauss_kernels``, ``geometry._k_owen``)
against an mpmath reference computed from the same double inputs
(``benchmarks.gauss_moments.cell_moments_ref``): Owen's T, the fan
triangles and shadows, single edges (within their stated rounding bounds), and whole cells
(random Voronoi cells, far tails, cells holding the mean, mixtures) within 1e-12 in the
engine's measure (mass over M, first moments over M R_i, H_i over H_i; cells below 1e-12 of
the total against 1e-12 of it), each within its own estimate."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest

from benchmarks.gauss_moments import (
    cell_moments_ref,
    edge_ref,
    engine_errors,
    owen_t_ref,
    shadow_ref,
)
from coverage_env import ConvexPolygon
from coverage_env.densities import Gaussian, GaussianMixture, Line
from coverage_env.geometry import _gauss_kernels as gk
from coverage_env.geometry import _k_gauss_quad as gq
from coverage_env.geometry import _k_owen as ko
from coverage_env.geometry import partition

EPS = 2.220446049250313e-16


_t_ref = owen_t_ref
_shadow_ref = shadow_ref
_edge_ref = edge_ref
_errors = engine_errors


def _closed(dom, dens, p, tol=1e-14):
    """The closed forms on p's Voronoi cells (shared edges): raw sums, estimates, the
    mpmath reference, the cell radii."""
    P = partition(p, dom, tol=np.inf, compute_mec=False)
    v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
    form = np.ascontiguousarray(dens.compiled_form()[1])
    n = p.shape[0]
    raw, est = np.zeros((n, 10)), np.zeros(n)
    gk.gauss_cells_shared(p, v, o, form, False, tol, raw, est, True)
    ref = np.array([cell_moments_ref(P.cell(i), p[i], form) for i in range(n)])
    R = np.array([np.max(np.linalg.norm(P.cell(i) - p[i], axis=1)) for i in range(n)])
    return raw, est, ref, R


# --- Owen's T and the pieces --------------------------------------------------------------

H_GRID = [0.0, 1e-3, 0.3, 1.0, 1.5, 1.6, 2.2, 3.0, 3.2, 5.0, 8.0, 12.0, 20.0, 30.0]
A_GRID = [1e-4, 0.02, 0.3, 0.5, 0.7, 0.99, 1.0]


@pytest.mark.parametrize("h", H_GRID)
def test_owens_t__relative_accuracy_against_mpmath(h):
    """Owen's T to a few units of rounding relative to itself in every region (series,
    Gauss-Legendre, polynomial form), and h^2 / 2 units far out (the condition of
    exp(-h^2 / 2) in h, which the reference sees exactly)."""
    for a in A_GRID:
        ref = float(_t_ref(h, a)) / (2 * math.pi)
        got = ko.owens_t(h, a)
        assert abs(got - ref) <= 8 * EPS * (1 + 0.5 * h * h) * ref, (h, a, got, ref)
        e = math.erf(a * h / math.sqrt(2))
        t = ko.t2pi(h, a, e)
        assert abs(t - 2 * math.pi * ref) <= 8 * EPS * (1 + 0.5 * h * h) * 2 * math.pi * ref
        f, m = ko.fan_t(h, a, e)  # atan(a) - 2 pi T, without cancelling near the mean
        with mp.workdps(40):
            fr = float(mp.atan(a) - _t_ref(h, a))
        assert abs(f - fr) <= 8 * EPS * (1 + 0.5 * h * h) * max(fr, t) and m >= f


def test_owens_t__symmetries_and_large_a():
    """T(-h, a) = T(h, a), T(h, -a) = -T(h, a), T(0, a) = atan(a) / 2 pi, T(h, 1) =
    Phi(h) (1 - Phi(h)) / 2, and a > 1 through T(h, a) + T(a h, 1 / a) against mpmath."""
    for h, a in ((0.7, 0.4), (2.5, 0.9), (4.0, 0.3)):
        assert ko.owens_t(-h, a) == ko.owens_t(h, a)
        assert ko.owens_t(h, -a) == -ko.owens_t(h, a)
    assert ko.owens_t(0.0, 0.5) == pytest.approx(math.atan(0.5) / (2 * math.pi), rel=1e-15)
    for h in (0.5, 2.0, 6.0):
        q = 0.5 * math.erfc(h / math.sqrt(2))
        assert ko.owens_t(h, 1.0) == pytest.approx(0.5 * q * (1 - q), rel=1e-14)
    for h, a in ((0.3, 2.0), (1.2, 5.0), (3.0, 1.5), (0.05, 40.0)):
        ref = float(_t_ref(h, a)) / (2 * math.pi)
        assert ko.owens_t(h, a) == pytest.approx(ref, rel=1e-13)


def _pairs(x):
    e = math.erf(abs(x) / math.sqrt(2))
    return e, 0.5 * math.erfc(abs(x) / math.sqrt(2))


@pytest.mark.slow
def test_shadow_and_fan_against_mpmath_within_their_magnitudes():
    """Random segments of lines at distance h from the mean: the shadow (every form: from
    the foot, beyond the 45 degree point, the cones far out, the short-segment rule) and
    the fan triangles, each within 16 units of rounding of the magnitudes it reports, times
    1 + r^2 (r the farther end's distance)."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(120):
        h = float(rng.choice([0.05, 0.5, 1.5, 3.0, 6.0])) * float(rng.uniform(0.5, 1.5))
        s0 = float(rng.normal() * rng.choice([0.5, 2.0, 6.0]))
        s1 = s0 + float(rng.exponential(rng.choice([0.1, 1.0, 4.0])))
        eh, qh = _pairs(h)
        e0, q0 = _pairs(s0)
        e1, q1 = _pairs(s1)
        cond = 1 + h * h + max(s0 * s0, s1 * s1)
        if ko.short_segment(h, s0, s1):
            v, m = ko.shadow_short(h, s0, s1), None
            m = abs(v)
        else:
            v, m = ko.shadow(h, s0, s1, qh, eh, q0, q1, e0, e1)
        ref = float(_shadow_ref(h, s0, s1))
        assert abs(v - ref) <= 16 * EPS * cond * m + 1e-300, (h, s0, s1, v, ref, m)
        worst = max(worst, abs(v - ref) / max(ref, 1e-300))
        for s, e in ((abs(s0), e0), (abs(s1), e1)):
            f, m = ko.fan(h, s, eh, e)
            with mp.workdps(40):
                fr = mp.atan(mp.mpf(s) / mp.mpf(h)) - _shadow_ref(h, 0.0, s)
            assert abs(f - float(fr)) <= 16 * EPS * cond * m, (h, s, f, fr)


def test_cone_far_out_against_mpmath():
    """Shadows beyond an end far from the mean (both coordinates >= 2.5, where the forms in
    Owen's T cancel): the Gauss-Laguerre form to 1e-15 relative (a few units more where
    s < h, through the quadrant identity with erfc)."""
    for h in (2.5, 3.0, 6.0, 12.0):
        for s in (2.5, 4.0, 9.0, 20.0):
            with mp.workdps(40):
                ref = float(_shadow_ref(h, s, s + 80.0))
            u, m = ko.cone(h, s, _pairs(h)[1], _pairs(s)[1])
            tol = 4 * EPS * (1 + h * h) * m if s < h else 1e-15 * ref
            assert abs(u - ref) <= tol, (h, s, u, ref)


def test_edge_moments_within_their_bounds():
    """Random whitened edges, near the mean and far from it: every edge moment within the
    rounding bound edge_moments states for it."""
    rng = np.random.default_rng(1)
    A = np.zeros((2, 7))
    for _ in range(200):
        c = rng.normal(size=2) * rng.choice([0.3, 1.0, 3.0, 6.0])
        d = rng.normal(size=2) * rng.choice([0.01, 0.3, 1.0, 3.0])
        x0, y0 = float(c[0]), float(c[1])
        x1, y1 = float(c[0] + d[0]), float(c[1] + d[1])
        near = gq._seg_dist2(x0, y0, x1, y1) < gk.NEAR**2
        ea, eb = math.exp(-0.5 * (x0 * x0 + y0 * y0)), math.exp(-0.5 * (x1 * x1 + y1 * y1))
        gk.edge_moments(x0, y0, x1, y1, ea, eb, near, A, 0)
        with mp.workdps(40):
            r = _edge_ref((mp.mpf(x0), mp.mpf(y0)), (mp.mpf(x1), mp.mpf(y1)))
            ang, sh, zE, zS, h, tx, ty = r
            ref = [ang - sh if near else sh, -ty * zE, tx * zE, -ty * (h * ty * zE + tx * zS),
                   tx * (-h * tx * zE + ty * zS)]  # fmt: skip
        for c_ in range(5):
            assert abs(A[0, c_] - float(ref[c_])) <= A[1, c_] + 1e-300, (x0, y0, x1, y1, c_)


# --- whole cells --------------------------------------------------------------------------

FIG1 = ConvexPolygon.paper_fig1()
BOX = ConvexPolygon.box(-1.0, -1.0, 1.0, 1.0)


def _mixture(rng, k):
    return GaussianMixture(
        rng.uniform(-1.2, 1.2, (k, 2)), list(rng.uniform(0.002, 0.05, k)), rng.uniform(0.5, 2, k)
    )


CELL_CASES = {
    "paper-fig1": lambda rng: (FIG1, Gaussian((0.35, 0.25), 0.1), FIG1.sample_uniform(rng, 12)),
    "anisotropic": lambda rng: (
        FIG1,
        Gaussian((-0.2, 0.4), [[0.05, 0.02], [0.02, 0.03]]),
        FIG1.sample_uniform(rng, 12),
    ),
    "narrow, holding the mean": lambda rng: (
        BOX,
        Gaussian((0.1, -0.1), 1e-3),
        np.vstack([[0.1, -0.1], BOX.sample_uniform(rng, 7)]),
    ),
    "mixture of 4": lambda rng: (BOX, _mixture(rng, 4), BOX.sample_uniform(rng, 8)),
    "6 sigma outside": lambda rng: (BOX, Gaussian((1.12, 0.3), 4e-4), BOX.sample_uniform(rng, 8)),
    "15 sigma outside": lambda rng: (BOX, Gaussian((1.3, 0.3), 4e-4), BOX.sample_uniform(rng, 8)),
}


# the default suite keeps the anisotropic case; the other mpmath references are slow
@pytest.mark.parametrize(
    "name",
    [n if n == "anisotropic" else pytest.param(n, marks=pytest.mark.slow) for n in CELL_CASES],
)
def test_cells_within_1e_12_of_mpmath(name):
    """Random Voronoi cells (paper-fig1's Gaussian, an anisotropic one, a narrow one with a
    cell holding its mean, a mixture, a Gaussian 6 and 15 standard deviations outside Q,
    where every cell is in the tail): every cell within 1e-12 of the reference in the
    engine's measure, and within its estimate; in the tail, each cell's mass (1e-14 to
    1e-230 here) also within 1e-12 of itself."""
    dom, dens, p = CELL_CASES[name](np.random.default_rng(3))
    raw, est, ref, R = _closed(dom, dens, p)
    err = _errors(raw, ref, R)
    assert np.all(err <= 1e-12), err.max()
    assert np.all(err <= est), np.max(err / est)
    assert np.all(est <= 1e-8)
    if "outside" in name:  # every cell in the tail: each mass within 1e-12 of itself too
        live = ref[:, 0] > 1e-290
        assert np.all(np.abs(raw[live, 0] - ref[live, 0]) <= 1e-12 * ref[live, 0])


def test_shared_edges_equal_unshared_to_rounding():
    """The second cell of each Voronoi edge takes the first one's moments with the opposite
    sign; computing every edge in each cell instead gives the same sums to rounding (the
    edge's direction rounds differently the other way round): within the two estimates,
    about 1e-15 typically."""
    rng = np.random.default_rng(4)
    for dens in (Gaussian((0.35, 0.25), 0.1), _mixture(rng, 8)):
        p = FIG1.sample_uniform(rng, 24)
        P = partition(p, FIG1, tol=np.inf, compute_mec=False)
        v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
        form = np.ascontiguousarray(dens.compiled_form()[1])
        a, b = np.zeros((24, 10)), np.zeros((24, 10))
        ea, eb = np.zeros(24), np.zeros(24)
        gk.gauss_cells_shared(p, v, o, form, False, 1e-14, a, ea, True)
        gk.gauss_cells_shared(p, v, o, form, False, 1e-14, b, eb, False)
        R = np.array([np.max(np.linalg.norm(P.cell(i) - p[i], axis=1)) for i in range(24)])
        d = _errors(a, np.column_stack([b[:, 0], b[:, 1], b[:, 2], b[:, 3]]), R)
        assert np.all(d <= ea + eb) and np.median(d) <= 1e-14, (d.max(), np.median(d))


@pytest.mark.slow
def test_partition_uses_the_labels_and_equals_cells_given_from_outside():
    """partition (twins from the clipper's labels) and the closed forms on its cells given
    from outside (twins from the endpoints) agree to rounding."""
    rng = np.random.default_rng(6)
    g = Gaussian((0.35, 0.25), 0.1)
    p = FIG1.sample_uniform(rng, 16)
    P = partition(p, FIG1, g, tol=1e-6, compute_mec=False)
    v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
    raw, est = np.zeros((16, 10)), np.zeros(16)
    gk.gauss_cells(p, v, o, np.ascontiguousarray(g.compiled_form()[1]), False, 1e-6, raw, est,
                   np.zeros(0, dtype=np.int64))  # fmt: skip
    np.testing.assert_allclose(P.mass, raw[:, 0], rtol=1e-13, atol=0)
    np.testing.assert_allclose(P.cost_per_agent, raw[:, 3], rtol=1e-13, atol=0)
    assert np.all(P.integration_error <= 1e-9)


def test_rank_one_forms_and_hard_cells_go_to_the_quadrature():
    """A form with a rank-1 term (Line) is integrated along the edges by quadrature whole;
    a cell whose rounding bound exceeds tol (tiny next to its distance from the mean, so
    that its moments about the mean cancel) is integrated again by quadrature."""
    p = BOX.sample_uniform(np.random.default_rng(7), 6)
    P = partition(p, BOX, tol=np.inf, compute_mec=False)
    v, o = np.ascontiguousarray(P.vertices), np.ascontiguousarray(P.offsets)
    none = np.zeros(0, dtype=np.int64)
    form = np.ascontiguousarray(Line(1.0, -1.0, 0.1, k=50.0).compiled_form()[1])
    a, b = np.zeros((6, 10)), np.zeros((6, 10))
    ea, eb = np.zeros(6), np.zeros(6)
    gk.gauss_cells(p, v, o, form, False, 1e-8, a, ea, none)
    gq.quad_cells(p, v, o, form, False, 1e-8, b, eb, none)
    np.testing.assert_array_equal(a, b)
    g = np.ascontiguousarray(Gaussian((0.0, 0.0), 1e-2).compiled_form()[1])
    tri = np.array([[0.3, 0.0], [0.30001, 0.0], [0.3, 0.00001]])
    root = tri.mean(axis=0)[None]
    o3 = np.array([0, 3])
    c, ec = np.zeros((1, 10)), np.zeros(1)
    gk.gauss_cells_shared(root, tri, o3, g, False, 1e-6, c, ec, False)
    assert ec[0] > 1e-6  # the closed forms' own bound misses tol ...
    d, ed = np.zeros((1, 10)), np.zeros(1)
    gk.gauss_cells(root, tri, o3, g, False, 1e-6, d, ed, none)
    q, eq = np.zeros((1, 10)), np.zeros(1)
    gq.quad_cells(root, tri, o3, g, False, 1e-6, q, eq, none)
    assert ed[0] == min(ec[0], eq[0])  # ... so the cell is integrated again
