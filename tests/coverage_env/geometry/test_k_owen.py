"""The short-segment rule of the Gaussian closed forms (:mod:`coverage_env.geometry._k_owen`):
every segment it accepts is integrated to double precision against mpmath."""

from __future__ import annotations

import numpy as np
import pytest

mp = pytest.importorskip("mpmath")

from coverage_env.geometry import _k_owen as ow  # noqa: E402


def _shadow(h: float, s0: float, s1: float) -> float:
    """int_s0^s1 h exp(-(h^2 + s^2) / 2) / (h^2 + s^2) ds at 60 digits on 8 pieces (fewer
    pieces at 30 digits are off by up to 4e-10 far out, where the integrand is ~1e-35)."""
    with mp.workdps(60):
        f = lambda s: mp.exp(-(h * h + s * s) / 2) * h / (h * h + s * s)  # noqa: E731
        return float(mp.quad(f, mp.linspace(s0, s1, 9)))


def test_long_far_segments_are_not_short() -> None:
    """h = 10, half-length 2.8 passes the pole-distance and exponent-drop rules but the
    12-point rule misses it by ~1e-9: the half-length bound refuses it."""
    assert not ow.short_segment(10.0, -2.8, 2.8)
    assert not ow.short_segment(20.0, -3.0, 3.0)
    # what the rule would give there: well short of double precision
    assert abs(ow.shadow_short(10.0, -2.8, 2.8) / _shadow(10.0, -2.8, 2.8) - 1.0) > 1e-10


def test_every_accepted_segment_is_exact() -> None:
    rng = np.random.default_rng(0)
    worst, accepted = 0.0, 0
    while accepted < 60:
        h = float(rng.uniform(0.5, 14.0))
        c = float(rng.uniform(-6.0, 6.0))
        w = float(rng.uniform(0.05, 3.5))
        if not ow.short_segment(h, c - w, c + w):
            continue
        accepted += 1
        ref = _shadow(h, c - w, c + w)
        worst = max(worst, abs(ow.shadow_short(h, c - w, c + w) - ref) / ref)
    assert worst < 1e-14, worst
