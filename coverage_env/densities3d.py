"""Densities phi(q, t) >= 0 on points of R^3, for partitions of a
:class:`~coverage_env.polyhedron.ConvexPolyhedron`.

They follow the :class:`~coverage_env.densities.Density` protocol with q of shape (m, 3).
:func:`coverage_env.geometry.partition` in 3-D also takes :class:`~coverage_env.densities.
Uniform`, a :class:`~coverage_env.densities.DensityFunction` or a plain callable, called
on (m, 3) arrays of points.

Example
-------
>>> import numpy as np
>>> from coverage_env.densities3d import Gaussian3D
>>> Gaussian3D(mean=(0.0, 0.0, 0.0), cov=0.1)(np.zeros((1, 3))).tolist()
[1.0]
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import Density

__all__ = ["Gaussian3D", "GaussianMixture3D"]

_F = NDArray[np.float64]


def _points3(q: ArrayLike) -> _F:
    a = np.asarray(q, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"density points must have shape (m, 3), got {a.shape}")
    return a


def _cov3(cov: ArrayLike | float) -> _F:
    c = np.asarray(cov, dtype=np.float64)
    if c.ndim == 0:
        c = np.eye(3) * float(c)
    elif c.shape == (3,):
        c = np.diag(c)
    if c.shape != (3, 3) or not np.all(np.isfinite(c)):
        raise ValueError(f"covariance must be a scalar, (3,) or (3, 3) finite array, got {cov!r}")
    if not np.allclose(c, c.T) or np.any(np.linalg.eigvalsh(c) <= 0):
        raise ValueError(f"covariance must be symmetric positive definite, got {c.tolist()}")
    return c


class Gaussian3D(Density):
    """phi(q) = amplitude * exp(-(q - mean)' cov^{-1} (q - mean) / 2) in R^3 (peak
    ``amplitude``); ``cov`` a scalar variance, a (3,) diagonal or a (3, 3) matrix."""

    def __init__(
        self,
        mean: ArrayLike = (0.0, 0.0, 0.0),
        cov: ArrayLike | float = 0.1,
        amplitude: float = 1.0,
    ) -> None:
        m = np.asarray(mean, dtype=np.float64)
        if m.shape != (3,) or not np.all(np.isfinite(m)):
            raise ValueError(f"mean must be a finite (3,) array, got {mean!r}")
        if not (np.isfinite(amplitude) and amplitude > 0):
            raise ValueError(f"amplitude must be finite and positive, got {amplitude!r}")
        self.mean = m
        self.cov = _cov3(cov)
        self.amplitude = float(amplitude)
        self._prec = np.linalg.inv(self.cov)

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        d = _points3(q) - self.mean
        e = np.sum((d @ (-0.5 * self._prec)) * d, axis=1)
        np.exp(e, out=e)
        if self.amplitude != 1.0:
            e *= self.amplitude
        return e


class GaussianMixture3D(Density):
    """Sum of unnormalised Gaussians in R^3: sum_j weights[j] exp(-(q - m_j)' S_j^{-1}
    (q - m_j) / 2)."""

    def __init__(
        self, means: ArrayLike, covs: ArrayLike | float = 0.1, weights: ArrayLike | None = None
    ) -> None:
        m = np.asarray(means, dtype=np.float64)
        if m.ndim != 2 or m.shape[1] != 3 or m.shape[0] < 1:
            raise ValueError(f"means must have shape (j, 3) with j >= 1, got {np.shape(means)}")
        j = m.shape[0]
        shared = isinstance(covs, (int, float, np.number)) or (
            isinstance(covs, np.ndarray) and covs.ndim == 0
        )
        cov_list = [covs] * j if shared else list(covs)  # type: ignore[arg-type]
        if len(cov_list) != j:
            raise ValueError(f"need one covariance per component ({j}), got {len(cov_list)}")
        w = np.ones(j) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (j,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(f"weights must be {j} finite positive numbers, got {weights!r}")
        self.components = [Gaussian3D(m[i], cov_list[i], float(w[i])) for i in range(j)]

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points3(q)
        out = self.components[0](q)
        for g in self.components[1:]:
            out = out + g(q)
        return out
