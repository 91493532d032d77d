"""Performance functions f of the locational cost (the paper's eq. (1))."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Performance", "as_performance", "PerformanceLike"]


@dataclass(frozen=True)
class Performance:
    """f(d) = d^alpha, the sensing performance degrading with the distance d (eq. (1)).

    ``alpha = 2`` is the paper's default (the centroidal Voronoi problem): its cost and
    gradient use closed forms for a uniform density and ``gradient = 2 M (p - C)``.
    Other exponents use quadrature for the cost and for the gradient of eq. (2),
    dH/dp_i = - integral over V_i of alpha ||q - p_i||^(alpha - 2) (q - p_i) phi(q) dq.

    Parameters
    ----------
    alpha : float
        Exponent, finite and >= 1 (then the gradient integrand is bounded).
    """

    alpha: float = 2.0

    def __post_init__(self) -> None:
        a = self.alpha
        if isinstance(a, bool) or not isinstance(a, (int, float, np.floating, np.integer)):
            raise ValueError(f"performance exponent alpha must be a number, got {a!r}")
        if not (np.isfinite(a) and a >= 1.0):
            raise ValueError(f"performance exponent alpha must be finite and >= 1, got {a!r}")
        object.__setattr__(self, "alpha", float(a))

    @property
    def is_d2(self) -> bool:
        return self.alpha == 2.0

    def __call__(self, d: np.ndarray) -> np.ndarray:
        """f(d) elementwise."""
        return np.asarray(d, dtype=np.float64) ** self.alpha


PerformanceLike = str | tuple | Performance

_D2 = Performance(2.0)


def as_performance(perf: PerformanceLike) -> Performance:
    """Parse ``"d2"``, ``("power", alpha)`` or a :class:`Performance`.

    Raises
    ------
    ValueError
        For anything else, quoting the value.
    """
    if isinstance(perf, Performance):
        return perf
    if isinstance(perf, str):
        if perf == "d2":
            return _D2
        raise ValueError(f"unknown performance {perf!r}; use 'd2' or ('power', alpha)")
    if isinstance(perf, tuple) and len(perf) == 2 and perf[0] == "power":
        return Performance(perf[1])
    raise ValueError(f"unknown performance {perf!r}; use 'd2' or ('power', alpha)")
