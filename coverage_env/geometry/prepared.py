"""Geometry entry points prepared once: :class:`Prepared`.

A caller that partitions the same domain and density at every step (the envs, a
controller's loop) checks the arguments once and keeps what does not change between
calls: the tolerance as the engine takes it, the exponent of f, the density's compiled
form (a static density's is independent of t) and the quadrature subdivision.
:meth:`Prepared.partition` is then :func:`coverage_env.geometry.partition` without the
per-call checks (the kernel itself still refuses a point that is not finite or outside Q)
and :meth:`Prepared.batched` is :func:`coverage_env.geometry.batched.batched_partition` of
B point sets; the numbers are those of the unprepared functions, bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry.batched import BatchedPartition, batched_partition
from coverage_env.geometry.engine import _FROM_DENSITY, _voronoi_partition, check_tol
from coverage_env.geometry.performance import Performance, as_performance
from coverage_env.geometry.quadrature import check_subdivisions
from coverage_env.geometry.types import Partition

__all__ = ["Prepared"]

_F = NDArray[np.float64]


class Prepared:
    """A domain Q, a density phi and the quadrature settings, checked once.

    Parameters
    ----------
    domain : Q, a :class:`~coverage_env.domain.ConvexPolygon`.
    density : phi(q, t) (anything :func:`coverage_env.densities.as_density` accepts).
    subdivisions : quadrature subdivision (None: the density's own choice), 1 .. 16.
    tol : relative tolerance of the density integrals (None: ``DEFAULT_TOL``; ``inf``:
        the fixed rule without error control).
    performance : f(d): ``"d2"`` or ``("power", alpha)``.

    Raises
    ------
    ValueError
        If an argument is out of range (naming it).
    """

    __slots__ = ("domain", "density", "subdivisions", "tol", "performance", "alpha", "form")

    def __init__(
        self,
        domain: ConvexPolygon,
        density: Any,
        *,
        subdivisions: int | None = None,
        tol: float | None = None,
        performance: Any = "d2",
    ) -> None:
        if not isinstance(domain, ConvexPolygon):
            raise ValueError(f"domain must be a ConvexPolygon, got {domain!r}")
        self.domain = domain
        self.density: Density = as_density(density)
        if subdivisions is not None:
            check_subdivisions(subdivisions)
        self.subdivisions = subdivisions
        try:
            self.tol = check_tol(tol)
        except ValueError as err:
            raise ValueError(f"tol: {err}") from None
        try:
            self.performance: Performance = as_performance(performance)
        except (ValueError, TypeError) as err:
            raise ValueError(f"performance: {err}") from None
        self.alpha = float(self.performance.alpha)
        # a static density's compiled form, once; a time-varying one is formed per call
        self.form: Any = (
            self.density.compiled_form(0.0) if self.density.is_static else _FROM_DENSITY
        )

    def partition(
        self,
        points: ArrayLike,
        t: float = 0.0,
        *,
        compute_mec: bool = False,
        compute_rates: bool = False,
    ) -> Partition:
        """The bounded Voronoi partition of Q by ``points`` (n, 2) at time t with its
        integrals (:func:`coverage_env.geometry.partition` with these settings)."""
        p = np.array(points, dtype=np.float64, order="C")
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"points must have shape (n, 2), got {p.shape}")
        return _voronoi_partition(
            p, self.domain, self.density, float(t), self.alpha, self.subdivisions,
            bool(compute_mec), bool(compute_rates), self.tol, False, self.form,
        )  # fmt: skip

    def batched(
        self, points: ArrayLike, t: ArrayLike, *, parallel: bool = False
    ) -> BatchedPartition:
        """The partitions of B point sets (B, n, 2) at times ``t`` (B,) (f = d^2):
        :func:`coverage_env.geometry.batched.batched_partition` with these settings."""
        if not self.performance.is_d2:
            raise ValueError(f"batched partitions need performance 'd2', got {self.performance!r}")
        return batched_partition(
            np.asarray(points, dtype=np.float64), self.domain, self.density,
            np.asarray(t, dtype=np.float64), subdivisions=self.subdivisions,
            parallel=parallel, tol=self.tol,
        )  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"Prepared({self.domain!r}, {self.density!r}, subdivisions={self.subdivisions!r}, "
            f"tol={self.tol!r}, performance={self.performance!r})"
        )
