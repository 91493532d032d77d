"""Owen's T function and the Gaussian masses of right triangles and shadows (numba, cached).

With E(z) = exp(-|z|^2 / 2) (total mass 2 pi over the plane) and a line at distance h >= 0
from the origin, points on it (h, s) in a frame where the line is x = h:

- Owen's T: T(h, a) = (1 / 2 pi) int_0^a exp(-h^2 (1 + x^2) / 2) / (1 + x^2) dx, and
  2 pi T(h, a) is the mass of {x > h, 0 < y < a x} (the shadow of the line between its
  foot and (h, a h), seen from the origin);
- :func:`fan`: the mass of the right triangle (0, (h, 0), (h, s)),
  F(h, s) = atan(s / h) - 2 pi T(h, s / h);
- :func:`shadow_from_foot` W(h, s) = 2 pi T(h, s / h) and :func:`shadow_beyond` U(h, s), the
  mass of {x > h, y > s x / h} (W + U = pi Q(h), Q the normal tail), the pieces of
  :func:`shadow`: the mass beyond a segment of the line within the rays through its ends,
  int E d(theta) along it, a difference of T at its two ends.

T is evaluated for 0 <= a <= 1 (the others by T(h, a) + T(a h, 1 / a) = (Q(h) + Q(a h)) / 2
- Q(h) Q(a h), used inside :func:`fan` and :func:`shadow_beyond` in the forms that do not
cancel), to a few units of double rounding relative to T itself, by region (in the manner
of Patefield and Tandy, "Fast and accurate calculation of Owen's T function", J. Stat.
Softw. 5 (5), 2000; the regions, methods and orders here are chosen for relative, not
absolute, accuracy, which a cell far out in a tail needs):

- h <= ``_H_SERIES``: Owen's series. F = atan(a) - 2 pi T is summed directly,
  F = sum_j (-1)^j a^(2j+1) / (2j+1) P(j+1, h^2/2), P the regularised lower incomplete gamma
  function (positive terms P(j+1, y) = 1 - exp(-y) sum_{i<=j} y^i / i!), so that neither F
  (which is small next to atan(a) near the origin: the fan triangles of a cell that holds the
  mean) nor T = (atan(a) - F) / 2 pi (where F <= 0.68 atan(a)) cancels;
- h < ``_H_CHEB``: the Gauss-Legendre rule in x (2 n points, n = 6, 8 or 12 by a), the
  integrand being smooth there;
- beyond: 1 / (1 + x^2) replaced by a polynomial in x^2 of degree 22 (relative error below
  1e-16 on [0, 1], its coefficients ``_CHEB`` from the Chebyshev interpolant in x^2 computed
  to 60 digits), and the moments int_0^a x^(2i) exp(-h^2 x^2 / 2) dx from erf through their
  recurrence (stable for h^2 / 2 > i, here h > 3), summed from the top (:func:`_t_cheb`).

Measured against mpmath (35 digits) on a grid of h in [1e-3, 38], a in [1e-4, 1]: relative
error at most 2e-15 for h <= 12, and about h^2 / 2 units of rounding beyond (the condition
number of exp(-h^2 / 2) in h, which the inputs carry too).

A difference of T at the two ends of a segment cancels where both ends lie beyond the
foot, far out along the line (by about exp(min(h, s)^2 / 2) at the nearer end s). Where the
segment is short next to its distance from the poles +-ih of the integrand
(:func:`short_segment`, most edges of a partition), the difference is one integral of a
positive, smooth function, by the 12-point Gauss-Legendre rule (:func:`shadow_short`:
nothing cancels, about the cost of one T); far out with both h and s >= ``_H_CONE`` the
mass beyond each end is :func:`cone`, the integral over the cone at that end in polar
coordinates about it (Gauss-Laguerre); elsewhere the difference takes whichever of W or U
cancels least. Each returns the sum of the magnitudes it was formed from, for the caller's
rounding bound. ``tests/coverage_env/geometry/test_gauss_kernels_closed_forms.py`` holds the checks against
mpmath.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_SQRT_HALF = math.sqrt(0.5)
_H_SERIES = 1.5  # Owen's series below this h
_H_CHEB = 3.1  # the polynomial form from this h on (Gauss-Legendre in between)
_H_CONE = 2.0  # shadows beyond an end with both h and s above this: by :func:`cone`
_SHORT_REACH = 0.35  # :func:`short_segment`: half-length over the distance from the poles
_SHORT_DROP = 8.0  # ... and the largest change of the exponent along the segment
_SHORT_HALF2 = 2.5  # ... and its squared half-length (exp(-w^2 x^2 / 2) resolved to 1e-15)

# positive nodes and weights of the 2n-point Gauss-Legendre rules on [-1, 1], n = 6, 8, 12
# (n = 6 also for :func:`shadow_short`)
_GL6_X = np.array([0.1252334085114689, 0.3678314989981802, 0.5873179542866175,
                   0.7699026741943047, 0.9041172563704748, 0.9815606342467192])  # fmt: skip
_GL6_W = np.array([0.2491470458134027, 0.2334925365383546, 0.20316742672306573,
                   0.16007832854334642, 0.10693932599531907, 0.04717533638651141])  # fmt: skip
_GL8_X = np.array([0.09501250983763744, 0.2816035507792589, 0.45801677765722737,
                   0.6178762444026438, 0.755404408355003, 0.8656312023878318,
                   0.9445750230732326, 0.9894009349916499])  # fmt: skip
_GL8_W = np.array([0.18945061045506864, 0.18260341504492364, 0.16915651939500265,
                   0.1495959888165767, 0.12462897125553407, 0.0951585116824926,
                   0.062253523938647456, 0.027152459411754176])  # fmt: skip
_GL12_X = np.array([0.06405689286260563, 0.1911188674736163, 0.3150426796961634,
                    0.4337935076260451, 0.5454214713888396, 0.6480936519369755,
                    0.7401241915785544, 0.820001985973903, 0.8864155270044011,
                    0.9382745520027328, 0.9747285559713095, 0.9951872199970213])  # fmt: skip
_GL12_W = np.array([0.12793819534675202, 0.12583745634682825, 0.1216704729278033,
                    0.11550566805372552, 0.10744427011596556, 0.09761865210411393,
                    0.0861901615319532, 0.07334648141108016, 0.05929858491543636,
                    0.04427743881741941, 0.02853138862893356, 0.01234122979998869])  # fmt: skip
# the nodes and weights of the 30-point Gauss-Laguerre rule but its last 7 (weights below
# 1e-22), from the roots of L_30 refined to 60 digits (mpmath)
_LAG_X = np.array([0.04740718054080485, 0.24992391675316022, 0.6148334543927683,
                   1.1431958256661008, 1.8364545546225723, 2.6965218745572153,
                   3.725814507779509, 4.927293765849883, 6.3045155909650745, 7.86169329337026,
                   9.603775985479261, 11.53654659795614, 13.666744693064237, 16.002221188981068,
                   18.55213484014315, 21.327204321783128, 24.340035764532693, 27.60555479678096,
                   31.141586701111237, 34.96965200824907, 39.11608494906789, 43.61365290848483,
                   48.5039861638042])  # fmt: skip
_LAG_W = np.array([0.11604408602039326, 0.22085112475069602, 0.24139982758787346,
                   0.19463676844641672, 0.12372841596688099, 0.06367878036898827,
                   0.026860475273380518, 0.009338070881604234, 0.0026806968913369003,
                   0.0006351291219408777, 0.0001239074599068866, 1.982878843895296e-05,
                   2.5893509291314844e-06, 2.740942840536085e-07, 2.332831165025796e-08,
                   1.580745574778378e-09, 8.427479123057047e-11, 3.485161234907977e-12,
                   1.0990180597534727e-13, 2.5883126649592356e-15, 4.437838059840301e-17,
                   5.3659183082123535e-19, 4.393946892291716e-21])  # fmt: skip
# p(u) = sum _CHEB[i] u^i ~ 1 / (1 + u) on u = x^2 in [0, 1]: the degree-22 interpolant at
# the Chebyshev points of [0, 1], its monomial coefficients to 60 digits (mpmath), rounded
_CHEB = np.array([
    1.0, -0.9999999999999948, 0.9999999999990757, -0.9999999999347411, 0.9999999975451689,
    -0.9999999430629232, 0.999999110970443, -0.9999900951112628, 0.9999179682378209,
    -0.9994795499874877, 0.9974120618174954, -0.9897328200432381, 0.9670289747976083,
    -0.9132383260618081, 0.8107799475174268, -0.653912636918443, 0.46162367553904354,
    -0.27447613023930717, 0.13188752429665085, -0.04872773989197223, 0.012905063533033742,
    -0.0021707423941183753, 0.00017365939152947003,
])  # fmt: skip


_INV_ODD = np.array([1.0 / (2 * j + 1) for j in range(48)])
_INV_INT = np.array([1.0 / (j + 1) for j in range(48)])


@njit(cache=True, error_model="numpy")
def fan_series(y, a):
    """atan(a) - 2 pi T(h, a), y = h^2 / 2, 0 <= a <= 1, by Owen's series with the
    incomplete gamma functions as positive tails (see the module docstring); y up to
    about 1.2 (about 20 terms there)."""
    if y <= 0.0 or a <= 0.0:
        return 0.0
    P = -math.expm1(-y)  # P(1, y)
    term = 1.0 - P  # exp(-y) y^j / j!
    aj = a
    a2 = a * a
    s = 0.0
    sign = 1.0
    for j in range(47):
        c = aj * P * _INV_ODD[j]
        s += sign * c
        if c <= 1e-17 * s:
            break
        sign = -sign
        term *= y * _INV_INT[j]
        P -= term
        aj *= a2
    return s


@njit(cache=True, error_model="numpy")
def _t_gauss(y, a):
    """2 pi T(h, a) by the 2n-point Gauss-Legendre rule in x (n by a)."""
    s = 0.0
    if a <= 0.3:
        for q in range(6):
            u = a * _GL6_X[q]
            r = 1.0 + u * u
            s += _GL6_W[q] * math.exp(-y * r) / r
    elif a <= 0.5:
        for q in range(8):
            u = a * _GL8_X[q]
            r = 1.0 + u * u
            s += _GL8_W[q] * math.exp(-y * r) / r
    else:
        for q in range(12):
            u = a * _GL12_X[q]
            r = 1.0 + u * u
            s += _GL12_W[q] * math.exp(-y * r) / r
    return a * s


@njit(cache=True, error_model="numpy")
def _t_cheb(y, a, erf_ah):
    """2 pi T(h, a) from the polynomial form of 1 / (1 + x^2) and the moments
    m_i = int_0^a x^(2i) exp(-y x^2) dx (y > 4.5), erf_ah = erf(a sqrt(y)). The moments
    follow m_i = A_i m_(i-1) - B_i (A_i = (2i - 1) / 2y, B_i = a^(2i-1) exp(-y a^2) / 2y),
    so sum c_i m_i = S_0 m_0 - sum_(i>=1) B_i S_i with S_i = c_i + A_(i+1) S_(i+1): two
    short chains from the top (Horner) instead of the forward recurrence's one long one."""
    e = math.exp(-y)
    if e == 0.0:
        return 0.0
    inv = 0.5 / y
    a2 = a * a
    S = _CHEB[22]
    R = S
    for i in range(21, 0, -1):
        S = _CHEB[i] + (2 * i + 1) * inv * S
        R = S + a2 * R
    S0 = _CHEB[0] + inv * S
    m0 = 0.5 * math.sqrt(math.pi / y) * erf_ah
    return e * (S0 * m0 - a * math.exp(-y * a2) * inv * R)


@njit(cache=True, error_model="numpy")
def t2pi(h, a, erf_ah):
    """2 pi T(h, a) for h >= 0, 0 <= a <= 1, to a few units of rounding relative to itself,
    given erf_ah = erf(a h / sqrt 2) (the callers hold it: erf at an edge's end)."""
    if a <= 0.0:
        return 0.0
    if h <= _H_SERIES:
        return math.atan(a) - fan_series(0.5 * h * h, a)
    if h < _H_CHEB:
        return _t_gauss(0.5 * h * h, a)
    return _t_cheb(0.5 * h * h, a, erf_ah)


@njit(cache=True, error_model="numpy")
def fan_t(h, a, erf_ah):
    """(atan(a) - 2 pi T(h, a), m), m >= atan(a) the magnitude it is formed from
    (:func:`fan_series` for small h, where it is small next to atan(a)); arguments as
    :func:`t2pi`."""
    if a <= 0.0:
        return 0.0, 0.0
    if h <= _H_SERIES:
        return fan_series(0.5 * h * h, a), a
    t = _t_gauss(0.5 * h * h, a) if h < _H_CHEB else _t_cheb(0.5 * h * h, a, erf_ah)
    at = math.atan(a)
    return at - t, at


@njit(cache=True, error_model="numpy")
def owen_tf(h, a):
    """(2 pi T(h, a), atan(a) - 2 pi T(h, a)) for h >= 0, 0 <= a <= 1 (each to a few units
    of rounding relative to itself; see the module docstring)."""
    if a <= 0.0:
        return 0.0, 0.0
    if h <= _H_SERIES:
        f = fan_series(0.5 * h * h, a)
        return math.atan(a) - f, f
    t = t2pi(h, a, math.erf(a * h * _SQRT_HALF))
    return t, math.atan(a) - t


@njit(cache=True, error_model="numpy")
def owens_t(h, a):
    """Owen's T(h, a) for any real h and a (T is even in h, odd in a)."""
    hh = abs(h)
    aa = abs(a)
    if aa <= 1.0:
        t = owen_tf(hh, aa)[0] * _INV_TWO_PI
    elif math.isinf(aa):
        t = 0.25 * math.erfc(hh * _SQRT_HALF)
    else:
        g = aa * hh
        qh = 0.5 * math.erfc(hh * _SQRT_HALF)
        qg = 0.5 * math.erfc(g * _SQRT_HALF)
        t = 0.5 * (qh + qg) - qh * qg - owen_tf(g, 1.0 / aa)[0] * _INV_TWO_PI
    return t if a >= 0.0 else -t


@njit(cache=True, error_model="numpy")
def fan(h, s, erf_h, erf_s):
    """(F(h, s), m): the mass F of the right triangle (0, (h, 0), (h, s)) for h, s >= 0, and
    the sum m of the magnitudes it is formed from (its rounding is a few units of m), given
    erf_h = erf(h / sqrt 2) and erf_s = erf(s / sqrt 2) (the caller holds them). For s > h
    the triangle is the rectangle [0, h] x [0, s] less the triangle (0, (0, s), (h, s)),
    whose legs are the other way round: neither form cancels by more than a factor 2."""
    if h <= 0.0 or s <= 0.0:
        return 0.0, 0.0
    if s <= h:
        return fan_t(h, s / h, erf_s)
    f, m = fan_t(s, h / s, erf_h)
    r = 0.5 * math.pi * erf_h * erf_s
    return r - f, r + m


@njit(cache=True, error_model="numpy")
def _w(h, s, q_h, q_s, erf_h, erf_s):
    """(W(h, s), m): :func:`shadow_from_foot` and the magnitudes it is formed from."""
    if s <= h:
        t = t2pi(h, s / h, erf_s)
        return t, t
    u, g = _u(h, s, q_h, q_s, erf_h, erf_s)
    w = math.pi * q_h
    return w - u, w + g


@njit(cache=True, error_model="numpy")
def _u(h, s, q_h, q_s, erf_h, erf_s):
    """(U(h, s), m): :func:`shadow_beyond` and the magnitudes it is formed from."""
    if s <= h:
        t = t2pi(h, s / h, erf_s)
        w = math.pi * q_h
        return w - t, w + t
    t = t2pi(s, h / s, erf_h)
    r = math.pi * q_s * erf_h
    return t - r, t + r


@njit(cache=True, error_model="numpy")
def shadow_from_foot(h, s, q_h, q_s, erf_h, erf_s):
    """W(h, s) = 2 pi T(h, s / h): the mass of {x > h, 0 < y < s x / h}, h > 0, s >= 0, with
    q_h = Q(h), q_s = Q(s) (Q(x) = erfc(x / sqrt 2) / 2), erf_h = erf(h / sqrt 2) and
    erf_s = erf(s / sqrt 2)."""
    return _w(h, s, q_h, q_s, erf_h, erf_s)[0]


@njit(cache=True, error_model="numpy")
def shadow_beyond(h, s, q_h, q_s, erf_h, erf_s):
    """U(h, s): the mass of {x > h, y > s x / h} (beyond (h, s) along the line, seen from
    the origin), h > 0, s >= 0; arguments as :func:`shadow_from_foot`. For s > h by the
    quadrant identity, U = 2 pi T(s, h / s) - pi Q(s) erf(h / sqrt 2), which cancels by
    about exp(h^2 / 2) where h is large (:func:`shadow` picks the form that cancels
    least)."""
    return _u(h, s, q_h, q_s, erf_h, erf_s)[0]


@njit(cache=True, error_model="numpy")
def cone(h, s, q_h, q_s):
    """(U(h, s), m) for h, s > 0 far from the mean (both above about 3), where the forms in
    Owen's T cancel: U is the mass of the cone at P = (h, s) between the ray from the origin
    through P (outwards) and the line's direction; with r = |P| and tan(alpha) = h / s <= 1,
    U = exp(-r^2 / 2) sqrt(pi / 2) / r int_0^inf exp(-t - t^2 / (2 r^2)) erf(t tan(alpha)
    / (sqrt 2 r)) dt (polar coordinates about P, the angle integrated in closed form), the
    integrand smooth on the scale r: the 20-point Gauss-Laguerre rule gives it to 2e-14
    for h, s >= 3 (against mpmath). For s < h the quadrant beyond P less the cone on the
    other side of the ray (at most a factor 2 cancels); q_h, q_s = Q(h), Q(s)."""
    if s < h:
        u, m = cone(s, h, q_s, q_h)
        w = _TWO_PI * q_h * q_s
        return w - u, w + m
    r2 = h * h + s * s
    e = math.exp(-0.5 * r2)
    if e == 0.0:
        return 0.0, 0.0
    r = math.sqrt(r2)
    c = 0.5 / r2
    k = _SQRT_HALF * h / (s * r)
    acc = 0.0
    for q in range(23):
        t = _LAG_X[q]
        acc += _LAG_W[q] * math.exp(-c * t * t) * math.erf(k * t)
    u = e * math.sqrt(0.5 * math.pi) / r * acc
    return u, u


@njit(cache=True, error_model="numpy", inline="always")
def short_segment(h, s0, s1):
    """Whether the segment from (h, s0) to (h, s1) is short enough for
    :func:`shadow_short`: its half-length at most ``_SHORT_REACH`` of its centre's distance
    from the poles +-ih of the integrand, the exponent -s^2 / 2 changing by at most
    ``_SHORT_DROP`` along it, and its half-length w at most sqrt(``_SHORT_HALF2``) (the
    factor exp(-w^2 x^2 / 2) of the integrand about the centre, resolved by the 12-point
    rule; a long far segment, h = 10, w = 2.8, passed the first two and missed by 1e-9)."""
    c = 0.5 * (s0 + s1)
    w = 0.5 * (s1 - s0)
    return (
        w * w <= _SHORT_REACH * _SHORT_REACH * (h * h + c * c)
        and w * (2.0 * abs(c) + w) <= _SHORT_DROP
        and w * w <= _SHORT_HALF2
    )


@njit(cache=True, error_model="numpy")
def shadow_short(h, s0, s1):
    """The shadow int_s0^s1 h exp(-(h^2 + s^2) / 2) / (h^2 + s^2) ds of a short segment
    (:func:`short_segment`) by the 12-point Gauss-Legendre rule: the difference
    2 pi (T(h, s1 / h) - T(h, s0 / h)) as one integral of a positive, smooth integrand, so
    that nothing cancels (measured against mpmath on 3000 random far segments within the
    bounds: relative error at most 4e-15)."""
    c = 0.5 * (s0 + s1)
    w = 0.5 * (s1 - s0)
    hh = h * h
    acc = 0.0
    for q in range(6):
        d = w * _GL6_X[q]
        sa = c - d
        sb = c + d
        ra = hh + sa * sa
        rb = hh + sb * sb
        acc += _GL6_W[q] * (math.exp(-0.5 * ra) / ra + math.exp(-0.5 * rb) / rb)
    return h * w * acc


@njit(cache=True, error_model="numpy")
def shadow(h, s0, s1, q_h, erf_h, q0, q1, e0, e1):
    """(S, m): the mass S beyond the segment from (h, s0) to (h, s1) of the line x = h > 0,
    within the rays from the origin through its ends (int E d(theta) along it), s0 <= s1,
    and the sum m of the magnitudes it is formed from; q0, q1 = Q(|s0|), Q(|s1|), e0, e1
    = erf(|s0| / sqrt 2), erf(|s1| / sqrt 2) (q_h, erf_h: the same of h). Ends on
    opposite sides of the foot add two shadows from the foot; ends on one side take the
    difference of whichever of W or U is the smaller there (W for an end before the 45
    degree point h, U beyond it), so that the cancellation is about exp(min(h, |s|)^2 / 2)
    at the nearer end (none near the mean), and where that would exceed about 90 (both
    above ``_H_CONE``), the difference of :func:`cone` at the two ends."""
    if s0 >= 0.0:
        a, b, qa, qb, ea, eb = s0, s1, q0, q1, e0, e1
    elif s1 <= 0.0:
        a, b, qa, qb, ea, eb = -s1, -s0, q1, q0, e1, e0
    else:
        w0, g0 = _w(h, -s0, q_h, q0, erf_h, e0)
        w1, g1 = _w(h, s1, q_h, q1, erf_h, e1)
        return w0 + w1, g0 + g1
    if h >= _H_CONE and a >= _H_CONE:
        ua, ga = cone(h, a, q_h, qa)
        ub, gb = cone(h, b, q_h, qb)
        return ua - ub, ga + gb
    if a >= h:
        ua, ga = _u(h, a, q_h, qa, erf_h, ea)
        ub, gb = _u(h, b, q_h, qb, erf_h, eb)
        return ua - ub, ga + gb
    wa, ga = _w(h, a, q_h, qa, erf_h, ea)
    wb, gb = _w(h, b, q_h, qb, erf_h, eb)
    return wb - wa, ga + gb
