"""What the convex domains of every dimension share: argument checks and the point rules.

:class:`~coverage_env.domain.ConvexPolygon` (R^2) and
:class:`~coverage_env.polyhedron.ConvexPolyhedron` (R^3) derive from :class:`ConvexBody`,
which holds the rules that do not depend on the dimension: how points are validated against
Q, equality, hashing and pickling by the vertices.
"""

from __future__ import annotations

import numbers
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ConvexBody", "as_points", "check_vertices", "real", "count"]

_F = NDArray[np.float64]


def as_points(points: ArrayLike, name: str = "points", dim: int = 2) -> _F:
    """``points`` as a float (m, dim) array (one point of shape (dim,) becomes (1, dim));
    a ValueError naming ``name`` for anything else."""
    raw = np.asarray(points)
    if raw.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be real numbers, got an array of dtype {raw.dtype}")
    q = raw.astype(np.float64, copy=False)
    if q.ndim == 1 and q.shape[0] == dim:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != dim:
        raise ValueError(f"{name} must have shape (m, {dim}), got {np.shape(points)}")
    return q


def check_vertices(vertices: ArrayLike, dim: int, fewest: int, kind: str) -> _F:
    """The corners of a domain as a finite float (k, dim) array with k >= ``fewest``; a
    ValueError naming what is wrong (``kind``: "polygon", "polyhedron") otherwise."""
    try:
        raw = np.asarray(vertices)
    except ValueError as err:  # ragged nesting
        raise ValueError(f"vertices must be a (k, {dim}) array of real numbers: {err}") from None
    if raw.dtype.kind not in "fiu":
        raise ValueError(
            f"vertices must be real numbers, got an array of dtype {raw.dtype}: {vertices!r}"
        )
    v = raw.astype(np.float64)
    if v.ndim != 2 or v.shape[1] != dim:
        raise ValueError(f"vertices must have shape (k, {dim}), got {v.shape}")
    if v.shape[0] < fewest:
        raise ValueError(f"a {kind} needs at least {fewest} vertices, got {v.shape[0]}")
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if bad.size:
        raise ValueError(f"vertex {int(bad[0])} is not finite: {v[bad[0]].tolist()}")
    return v


def _finite(value: object, name: str, what: str) -> float:
    """``value`` as a float if it is a finite real number (not a bool), else a ValueError
    saying that ``name`` must be ``what``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    x = float(value)
    if not np.isfinite(x):
        raise ValueError(
            f"{name} must be {'finite' if what == 'a real number' else what}, got {value!r}"
        )
    return x


def real(value: object, name: str) -> float:
    """A finite real number (Python or numpy scalar; not bool), else a ValueError."""
    return _finite(value, name, "a real number")


def count(value: object, name: str) -> int:
    """A non-negative whole number (int, numpy integer, or an integral float; not bool)."""
    x = _finite(value, name, "a non-negative integer")
    if not (x >= 0 and x == int(x)):
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(x)


class ConvexBody:
    """The dimension-free part of a convex domain Q in R^DIM, stored by its vertices.

    A subclass sets ``DIM`` and provides ``vertices``, ``diameter``, ``_slack`` (the rounding
    slack of Q's coordinates) and ``signed_distance``.
    """

    __slots__ = ()
    DIM: ClassVar[int] = 2
    vertices: _F
    diameter: float
    _slack: float

    def signed_distance(self, points: ArrayLike) -> _F:  # pragma: no cover - abstract
        raise NotImplementedError

    def validate_points(self, points: ArrayLike, name: str = "points", tol: float = 1e-9) -> _F:
        """Return points as a float (n, DIM) array; raise ``ValueError`` naming the first index
        that is not finite or lies outside Q (by more than ``tol`` times the diameter, plus
        the rounding slack of Q's coordinates)."""
        p = as_points(points, name, self.DIM)
        bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{name}[{i}] is not finite: {p[i].tolist()}")
        s = self.signed_distance(p)
        out = np.flatnonzero(s > tol * self.diameter + self._slack)
        if out.size:
            i = int(out[0])
            raise ValueError(
                f"{name}[{i}] = {p[i].tolist()} lies outside the domain (by {s[i]:.3g})"
            )
        return p

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.vertices.tolist()!r})"

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, ConvexBody)
            and other.DIM == self.DIM
            and np.array_equal(self.vertices, other.vertices)
        )

    def __hash__(self) -> int:
        return hash(self.vertices.tobytes())

    def __reduce__(self) -> tuple[Any, tuple[_F]]:  # picklable despite __slots__ / read-only arrays
        return (type(self), (np.array(self.vertices),))
