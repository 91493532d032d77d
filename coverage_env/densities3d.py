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

from coverage_env.densities import Density, _gaussian_parts, _mixture_parts

__all__ = ["Gaussian3D", "GaussianMixture3D"]

_F = NDArray[np.float64]


def _points3(q: ArrayLike) -> _F:
    a = np.asarray(q, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"density points must have shape (m, 3), got {a.shape}")
    return a


class Gaussian3D(Density):
    """phi(q) = amplitude * exp(-(q - mean)' cov^{-1} (q - mean) / 2) in R^3 (peak
    ``amplitude``); ``cov`` a scalar variance, a (3,) diagonal or a (3, 3) matrix."""

    def __init__(
        self,
        mean: ArrayLike = (0.0, 0.0, 0.0),
        cov: ArrayLike | float = 0.1,
        amplitude: float = 1.0,
    ) -> None:
        self.mean, self.cov, self.amplitude = _gaussian_parts(mean, cov, amplitude, 3)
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
        m, cov_list, w = _mixture_parts(means, covs, weights, 3)
        self.components = [Gaussian3D(m[i], cov_list[i], float(w[i])) for i in range(m.shape[0])]

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points3(q)
        out = self.components[0](q)
        for g in self.components[1:]:
            out = out + g(q)
        return out
