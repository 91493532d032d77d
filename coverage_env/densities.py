"""Density functions phi(q, t) >= 0 over the domain.

A density is any object with the :class:`Density` interface: it is called on
many points at once, ``phi(q, t)`` with ``q`` of shape (m, 2), and returns the
(m,) values; ``time_derivative(q, t)`` returns d(phi)/dt on the same points.
The geometry engine evaluates a density on all quadrature nodes of a partition
in one call, so a density should be a vectorised numpy expression.

Flags:

- ``is_uniform``: phi is a constant; integrals then use closed forms.
- ``is_static``: phi does not depend on t (its time derivative is zero).
- ``subdivisions``: the s x s subdivision of each quadrature triangle the
  geometry engine starts from (1 .. ``MAX_SUBDIVISIONS`` = 16). It is a hint:
  the engine estimates the error of its quadrature and refines the triangles
  where it exceeds the tolerance (see :mod:`coverage_env.geometry.engine`), so
  a density that declares too little is still integrated correctly, only with
  more refinement rounds (sharp built-ins such as the paper's rings declare
  more to start closer to the triangles they need).
- ``compiled_form(t)``: the built-in analytic densities (Gaussian and mixtures,
  the paper's phi_1, phi_2, phi_3 and the moving target) also describe
  themselves as parameters of a few closed forms that the compiled geometry
  kernels evaluate on the quadrature nodes directly (no node arrays, no numpy
  call per step). Other densities return None and are called as above; the
  two paths agree to rounding (about 1e-15 relative).

The paper's formation densities of Section 5 are :class:`Line` (phi_1),
:class:`EllipseRing` (phi_2) and :class:`EllipseDisk` (phi_3); the target
tracking density is :class:`MovingTarget`.

Example
-------
>>> import numpy as np
>>> from coverage_env.densities import Gaussian
>>> phi = Gaussian(mean=(0.0, 0.0), cov=0.1)
>>> phi(np.zeros((1, 2))).tolist()
[1.0]
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Density",
    "KIND_GAUSSIANS",
    "KIND_RING",
    "KIND_DISK",
    "Uniform",
    "Gaussian",
    "GaussianMixture",
    "NormalFeatures",
    "KIND_NORMAL_FEATURES",
    "Line",
    "EllipseRing",
    "EllipseDisk",
    "MovingTarget",
    "Raster",
    "DensityFunction",
    "smooth_ramp",
    "as_density",
]

_F = NDArray[np.float64]

# Closed forms of :meth:`Density.compiled_form`; each row of the parameter array is one term.
KIND_GAUSSIANS = 1  # rows (mx, my, p00, p01, p11, amp, vx, vy): sum of
# amp * exp(-(d' P d) / 2), d = q - m, P = [[p00, p01], [p01, p11]] positive semi-definite;
# (vx, vy) = dm/dt, so that d(phi)/dt = sum of amp * exp(...) * (P d) . v
KIND_RING = 2  # one row (k, a, b, xc, yc, r2, 0, 0): exp(-k e^2), e = a dx^2 + b dy^2 - r2
KIND_DISK = 3  # one row as KIND_RING: exp(-k SR_k(e))
KIND_NORMAL_FEATURES = 4  # rows (mx, my, p00, p01, p11, amp, c2, 0): as KIND_GAUSSIANS, each
# term zero where d' P d > c2 (a truncated feature, static: no velocity columns)
FORM_WIDTH = 8
MAX_SUBDIVISIONS = 16  # bound of ``Density.subdivisions`` (a starting hint, see above)


def _points(q: ArrayLike) -> _F:
    a = np.asarray(q, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"density points must have shape (m, 2), got {a.shape}")
    return a


class Density:
    """Base class and protocol of a density phi(q, t) >= 0.

    Subclasses implement :meth:`__call__` and, when time-varying,
    :meth:`time_derivative`.
    """

    is_uniform: bool = False
    is_static: bool = True
    subdivisions: int = 1

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:  # pragma: no cover - abstract
        raise NotImplementedError

    def time_derivative(self, q: ArrayLike, t: float = 0.0) -> _F:
        """d(phi)/dt at the points q (m, 2); zero for static densities."""
        return np.zeros(_points(q).shape[0])

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        """phi(., t) as one of the closed forms the compiled kernels evaluate, or None.

        Returns
        -------
        (kind, params) with kind one of ``KIND_GAUSSIANS``, ``KIND_RING``, ``KIND_DISK``
        and params a (m, 8) float64 array (see those constants), or None when the density
        has no such form (then the engine calls it on arrays of nodes). A subclass that
        overrides ``__call__`` of a built-in density gets None, so its own values are used.
        """
        return None

    def _overrides(self, cls: type[Density]) -> bool:
        """True when ``type(self)`` redefines the values of the built-in ``cls``."""
        t = type(self)
        return t.__call__ is not cls.__call__ or t.time_derivative is not cls.time_derivative

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


class Uniform(Density):
    """phi = value everywhere (value > 0). Integrals use exact polygon moments."""

    is_uniform = True

    def __init__(self, value: float = 1.0) -> None:
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"uniform density value must be finite and positive, got {value!r}")
        self.value = float(value)

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        return np.full(_points(q).shape[0], self.value)


def _cov_matrix(cov: ArrayLike | float, dim: int = 2) -> _F:
    """A (dim, dim) symmetric positive definite covariance from a scalar variance, a (dim,)
    diagonal or a (dim, dim) matrix."""
    c = np.asarray(cov, dtype=np.float64)
    if c.ndim == 0:
        c = np.eye(dim) * float(c)
    elif c.shape == (dim,):
        c = np.diag(c)
    if c.shape != (dim, dim) or not np.all(np.isfinite(c)):
        raise ValueError(
            f"covariance must be a scalar, ({dim},) or ({dim}, {dim}) finite array, got {cov!r}"
        )
    if not np.allclose(c, c.T) or np.any(np.linalg.eigvalsh(c) <= 0):
        raise ValueError(f"covariance must be symmetric positive definite, got {c.tolist()}")
    return c


def _gaussian_parts(
    mean: ArrayLike, cov: ArrayLike | float, amplitude: float, dim: int
) -> tuple[_F, _F, float]:
    """The checked (mean, covariance, amplitude) of one unnormalised Gaussian in R^dim."""
    m = np.asarray(mean, dtype=np.float64)
    if m.shape != (dim,) or not np.all(np.isfinite(m)):
        raise ValueError(f"mean must be a finite ({dim},) array, got {mean!r}")
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be finite and positive, got {amplitude!r}")
    return m, _cov_matrix(cov, dim), float(amplitude)


def _mixture_parts(
    means: ArrayLike, covs: ArrayLike | float, weights: ArrayLike | None, dim: int
) -> tuple[_F, list[Any], _F]:
    """The checked means (j, dim), one covariance spec per component and the weights (j,)
    of a Gaussian mixture in R^dim (a scalar variance is shared by all components)."""
    m = np.asarray(means, dtype=np.float64)
    if m.ndim != 2 or m.shape[1] != dim or m.shape[0] < 1:
        raise ValueError(f"means must have shape (j, {dim}) with j >= 1, got {np.shape(means)}")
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
    return m, cov_list, w


class Gaussian(Density):
    """phi(q) = amplitude * exp(-(q - mean)' cov^{-1} (q - mean) / 2) (unnormalised: its peak
    is ``amplitude``). ``cov`` is a scalar variance, a (2,) diagonal or a (2, 2) matrix."""

    def __init__(
        self, mean: ArrayLike = (0.0, 0.0), cov: ArrayLike | float = 0.1, amplitude: float = 1.0
    ) -> None:
        self.mean, self.cov, self.amplitude = _gaussian_parts(mean, cov, amplitude, 2)
        self._prec = np.linalg.inv(self.cov)

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        # in place on two temporaries: this runs on every quadrature node of every step
        q = _points(q)
        x = q[:, 0] - self.mean[0]
        y = q[:, 1] - self.mean[1]
        p = self._prec
        if p[0, 1] != 0.0:
            x, y = x * x * p[0, 0] + 2.0 * p[0, 1] * x * y, y * y
        else:
            x *= x
            x *= p[0, 0]
            y *= y
        y *= p[1, 1]
        x += y
        x *= -0.5
        np.exp(x, out=x)
        if self.amplitude != 1.0:
            x *= self.amplitude
        return x

    def _row(self) -> list[float]:
        p = self._prec
        m = self.mean
        return [m[0], m[1], p[0, 0], p[0, 1], p[1, 1], self.amplitude, 0.0, 0.0]

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        if self._overrides(Gaussian):
            return None
        return KIND_GAUSSIANS, np.array([self._row()])


class GaussianMixture(Density):
    """Sum of unnormalised Gaussians: sum_j weights[j] * exp(-(q - m_j)' S_j^{-1} (q - m_j) / 2)."""

    def __init__(
        self, means: ArrayLike, covs: ArrayLike | float = 0.1, weights: ArrayLike | None = None
    ):
        m, cov_list, w = _mixture_parts(means, covs, weights, 2)
        self.components = [Gaussian(m[i], cov_list[i], w[i]) for i in range(m.shape[0])]

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        out = self.components[0](q)
        for g in self.components[1:]:
            out = out + g(q)
        return out

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        if self._overrides(GaussianMixture):
            return None
        return KIND_GAUSSIANS, np.array([g._row() for g in self.components])


def _feature_covariances(sigmas: ArrayLike, k: int) -> _F:
    """(k, 2, 2) covariances from ``sigmas``: (k,) isotropic sigmas or (k, 3) rows
    (sigma_x, sigma_y, rho), CoverageControl's ``BND``."""
    s = np.asarray(sigmas, dtype=np.float64)
    if s.ndim == 0:
        s = np.full(k, float(s))
    if not np.all(np.isfinite(s)):
        raise ValueError(f"sigmas must be finite, got {sigmas!r}")
    if s.shape == (k,):
        if np.any(s <= 0):
            raise ValueError(f"sigmas must be positive, got {sigmas!r}")
        return s[:, None, None] ** 2 * np.eye(2)[None]
    if s.shape == (k, 3):
        sx, sy, rho = s[:, 0], s[:, 1], s[:, 2]
        if np.any(sx <= 0) or np.any(sy <= 0):
            raise ValueError(f"sigma_x and sigma_y must be positive, got {sigmas!r}")
        if np.any(np.abs(rho) >= 1):
            raise ValueError(f"rho must lie in (-1, 1), got {s[:, 2].tolist()}")
        c = np.empty((k, 2, 2))
        c[:, 0, 0] = sx * sx
        c[:, 1, 1] = sy * sy
        c[:, 0, 1] = c[:, 1, 0] = rho * sx * sy
        return c
    raise ValueError(
        f"sigmas must have shape ({k},) (one sigma per feature) or ({k}, 3) "
        f"(sigma_x, sigma_y, rho per feature), got shape {s.shape}"
    )


class NormalFeatures(Density):
    """CoverageControl's importance density: a sum of scaled bivariate normal pdfs, each
    truncated to the ellipse of ``truncation`` standard deviations around its mean.

    phi(q) = sum_j scales[j] N(q; means[j], S_j) [ (q - m_j)' S_j^{-1} (q - m_j) <= c^2 ]

    with c = ``truncation``. ``scales[j]`` is the feature's mass over the whole plane
    (CoverageControl's ``scale`` of ``BivariateNormalDistribution``: its peak value is
    scale / (2 pi sigma_x sigma_y sqrt(1 - rho^2))), so a wide feature is lower, not heavier.
    ``sigmas`` is (k,) (``CircularBND``) or (k, 3) rows (sigma_x, sigma_y, rho) (``BND``).
    ``truncation=None`` keeps the whole pdf (then this is a :class:`GaussianMixture`).

    CoverageControl's world map drops a feature from every 1 x 1 map cell whose midpoint lies
    beyond ``TruncationBND`` (2) sigmas; here the cut is the ellipse itself, the limit of that
    rule as the map cells shrink. The retained mass of one feature is
    ``scale (1 - exp(-c^2 / 2))`` (86.5 % at c = 2) before the domain clips it.

    Integrals. The cut is a jump (at c = 2 the pdf drops from exp(-2) = 13.5 % of its peak
    to 0). Under error control (``integration_tol`` finite) the engine's adaptive quadrature
    refines the triangles that the ellipse crosses until its error estimate meets the
    tolerance; the jump makes the estimate converge at first order in the triangle size, so
    the cost grows as the tolerance shrinks (``lpac``'s measured costs: the scenario
    docstring). The estimate sees a jump only through its nodes: at c = 2 and 3 a feature's
    total mass comes within 2e-4 at tol 1e-4, at c = 1 (a jump of 61 % of the peak) it was
    off by 6.8e-4 with no warning. With the fixed rule (``integration_tol=inf``) the jump is not
    resolved; its error is measured per scenario.
    """

    def __init__(
        self,
        means: ArrayLike,
        sigmas: ArrayLike,
        scales: ArrayLike | float = 1.0,
        truncation: float | None = 2.0,
    ) -> None:
        m = np.asarray(means, dtype=np.float64)
        if m.ndim != 2 or m.shape[1] != 2 or m.shape[0] < 1:
            raise ValueError(f"means must have shape (k, 2) with k >= 1, got {np.shape(means)}")
        if not np.all(np.isfinite(m)):
            raise ValueError(f"means must be finite, got {m.tolist()}")
        k = m.shape[0]
        cov = _feature_covariances(sigmas, k)
        w = np.asarray(scales, dtype=np.float64)
        if w.ndim == 0:
            w = np.full(k, float(w))
        if w.shape != (k,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(f"scales must be {k} finite positive masses, got {scales!r}")
        if truncation is not None:
            if isinstance(truncation, bool) or not isinstance(truncation, (int, float, np.number)):
                raise ValueError(
                    f"truncation must be a positive number or None, got {truncation!r}"
                )
            if not (np.isfinite(truncation) and truncation > 0):
                raise ValueError(f"truncation must be finite and positive, got {truncation!r}")
            truncation = float(truncation)
        self.means = m
        self.covariances = cov
        self.scales = w
        self.truncation = truncation
        det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] ** 2
        self.precisions = np.linalg.inv(cov)
        self.peaks = w / (2.0 * np.pi * np.sqrt(det))
        self._c2 = np.inf if truncation is None else truncation * truncation

    @property
    def n_features(self) -> int:
        return int(self.means.shape[0])

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        out = np.zeros(q.shape[0])
        for j in range(self.n_features):
            x = q[:, 0] - self.means[j, 0]
            y = q[:, 1] - self.means[j, 1]
            p = self.precisions[j]
            e = x * x * p[0, 0] + 2.0 * p[0, 1] * x * y + y * y * p[1, 1]
            v = np.exp(-0.5 * e)
            v *= self.peaks[j]
            if self._c2 != np.inf:
                v[e > self._c2] = 0.0
            out += v
        return out

    def feature_masses(self) -> _F:
        """Mass of each feature over the plane after truncation: scale (1 - exp(-c^2 / 2))."""
        if self.truncation is None:
            return self.scales.copy()
        return self.scales * -np.expm1(-0.5 * self._c2)

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        if self._overrides(NormalFeatures):
            return None
        p = self.precisions
        rows = np.zeros((self.n_features, FORM_WIDTH))
        rows[:, 0:2] = self.means
        rows[:, 2] = p[:, 0, 0]
        rows[:, 3] = p[:, 0, 1]
        rows[:, 4] = p[:, 1, 1]
        rows[:, 5] = self.peaks
        if self.truncation is None:
            return KIND_GAUSSIANS, rows
        rows[:, 6] = self._c2
        return KIND_NORMAL_FEATURES, rows

    def __repr__(self) -> str:
        return (
            f"NormalFeatures({self.n_features} features, scales {self.scales.sum():.4g} in all, "
            f"truncation={self.truncation})"
        )


class Line(Density):
    """The paper's phi_1(q) = exp(-k (a x + b y + c)^2): agents gather along the line
    a x + b y + c = 0."""

    def __init__(self, a: float = 1.0, b: float = -1.0, c: float = 0.0, k: float = 50.0) -> None:
        if not (np.isfinite([a, b, c, k]).all() and k > 0 and (a != 0 or b != 0)):
            raise ValueError(f"need finite a, b, c with (a, b) != 0 and k > 0, got {(a, b, c, k)}")
        self.a, self.b, self.c, self.k = float(a), float(b), float(c), float(k)
        self.subdivisions = 1 if k <= 50 else int(min(6, np.ceil(np.sqrt(k / 25.0))))

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        s = self.a * q[:, 0] + self.b * q[:, 1] + self.c
        return np.exp(-self.k * s * s)

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        if self._overrides(Line):
            return None
        # exp(-k s^2) is a Gaussian with P = 2 k (a, b)(a, b)' about the line's point
        # nearest the origin
        a, b, c, k = self.a, self.b, self.c, self.k
        nn = a * a + b * b
        row = [-a * c / nn, -b * c / nn, 2 * k * a * a, 2 * k * a * b, 2 * k * b * b, 1.0, 0, 0]
        return KIND_GAUSSIANS, np.array([row], dtype=np.float64)


class _Ellipse(Density):
    def __init__(
        self,
        k: float = 500.0,
        a: float = 1.4,
        b: float = 0.6,
        xc: float = 0.0,
        yc: float = 0.0,
        r2: float = 0.3,
    ) -> None:
        if not (np.isfinite([k, a, b, xc, yc, r2]).all() and k > 0 and a > 0 and b > 0 and r2 > 0):
            raise ValueError(f"need finite k, a, b, r2 > 0, got {(k, a, b, xc, yc, r2)}")
        self.k, self.a, self.b = float(k), float(a), float(b)
        self.xc, self.yc, self.r2 = float(xc), float(yc), float(r2)
        # documented quadrature choice: s = 5 gives ~1e-3 relative accuracy at k = 500
        self.subdivisions = 1 if k <= 20 else int(min(8, max(2, np.ceil(5 * np.sqrt(k / 500.0)))))

    def _e(self, q: ArrayLike) -> _F:
        q = _points(q)
        return self.a * (q[:, 0] - self.xc) ** 2 + self.b * (q[:, 1] - self.yc) ** 2 - self.r2

    def _form(self, kind: int, cls: type) -> tuple[int, _F] | None:
        if self._overrides(cls):
            return None
        return kind, np.array([[self.k, self.a, self.b, self.xc, self.yc, self.r2, 0.0, 0.0]])


class EllipseRing(_Ellipse):
    """The paper's phi_2(q) = exp(-k (a (x - xc)^2 + b (y - yc)^2 - r^2)^2) (Figure 2): agents
    gather on the ellipse. Defaults are the paper's: k=500, a=1.4, b=0.6, xc=yc=0, r^2=0.3."""

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        e = self._e(q)
        return np.exp(-self.k * e * e)

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        return self._form(KIND_RING, EllipseRing)


def smooth_ramp(x: ArrayLike, k: float) -> _F:
    """The paper's smooth ramp SR_k(x) = x (arctan(k x) / pi + 1/2)."""
    x = np.asarray(x, dtype=np.float64)
    return x * (np.arctan(k * x) / np.pi + 0.5)


class EllipseDisk(_Ellipse):
    """The paper's phi_3(q) = exp(-k SR_k(a (x - xc)^2 + b (y - yc)^2 - r^2)) (Figure 3): agents
    spread uniformly inside the elliptic disk. Defaults as :class:`EllipseRing`."""

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        return np.exp(-self.k * smooth_ramp(self._e(q), self.k))

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        return self._form(KIND_DISK, EllipseDisk)


class MovingTarget(Density):
    """The paper's tracking density phi(q, t) = exp(-k ||q - target(t)||^2) (Section 5).

    Parameters
    ----------
    trajectory : callable t -> (2,)
        Target position.
    velocity : callable t -> (2,)
        Its time derivative (exact, used for d(phi)/dt).
    k : float
        Sharpness (> 0).

    Use :meth:`circle` or :meth:`linear` for the common cases; both are picklable.
    """

    is_static = False

    def __init__(
        self,
        trajectory: Callable[[float], ArrayLike],
        velocity: Callable[[float], ArrayLike],
        k: float = 5.0,
    ) -> None:
        if not (np.isfinite(k) and k > 0):
            raise ValueError(f"k must be finite and positive, got {k!r}")
        self.trajectory, self.velocity, self.k = trajectory, velocity, float(k)

    @classmethod
    def circle(
        cls,
        center: ArrayLike = (0.0, 0.0),
        radius: float = 0.5,
        omega: float = 0.5,
        k: float = 5.0,
        phase: float = 0.0,
    ) -> MovingTarget:
        """Target on a circle: center + radius (cos(omega t + phase), sin(omega t + phase))."""
        traj = _CircleTrajectory(
            np.asarray(center, dtype=np.float64), float(radius), float(omega), float(phase)
        )
        return cls(traj, traj.derivative, k)

    @classmethod
    def linear(cls, start: ArrayLike, velocity: ArrayLike, k: float = 5.0) -> MovingTarget:
        """Target moving on a straight line: start + velocity * t."""
        traj = _LinearTrajectory(
            np.asarray(start, dtype=np.float64), np.asarray(velocity, dtype=np.float64)
        )
        return cls(traj, traj.derivative, k)

    def target(self, t: float) -> _F:
        return np.asarray(self.trajectory(t), dtype=np.float64)

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        d = _points(q) - self.target(t)
        return np.exp(-self.k * np.einsum("ij,ij->i", d, d))

    def time_derivative(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        d = q - self.target(t)
        v = np.asarray(self.velocity(t), dtype=np.float64)
        return np.exp(-self.k * np.einsum("ij,ij->i", d, d)) * 2.0 * self.k * (d @ v)

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        if self._overrides(MovingTarget):
            return None
        m = self.target(t)
        v = np.asarray(self.velocity(t), dtype=np.float64)
        if (
            m.shape != (2,)
            or v.shape != (2,)
            or not (np.isfinite(m).all() and np.isfinite(v).all())
        ):
            return None  # the node path reports the bad values
        k2 = 2.0 * self.k
        return KIND_GAUSSIANS, np.array([[m[0], m[1], k2, 0.0, k2, 1.0, v[0], v[1]]])


class _CircleTrajectory:
    def __init__(self, center: _F, radius: float, omega: float, phase: float) -> None:
        self.center, self.radius, self.omega, self.phase = center, radius, omega, phase

    def __call__(self, t: float) -> _F:
        a = self.omega * t + self.phase
        return self.center + self.radius * np.array([np.cos(a), np.sin(a)])

    def derivative(self, t: float) -> _F:
        a = self.omega * t + self.phase
        return self.radius * self.omega * np.array([-np.sin(a), np.cos(a)])


class _LinearTrajectory:
    def __init__(self, start: _F, velocity: _F) -> None:
        if start.shape != (2,) or velocity.shape != (2,):
            raise ValueError("start and velocity must be (2,) arrays")
        self.start, self.vel = start, velocity

    def __call__(self, t: float) -> _F:
        return self.start + self.vel * t

    def derivative(self, t: float) -> _F:
        return self.vel.copy()


class Raster(Density):
    """Values on a regular grid over the box ``bounds`` = (xmin, ymin, xmax, ymax), bilinear
    in between, clamped to the edge values outside the box.

    ``values[i, j]`` is phi at (x_j, y_i): row index is y, as in an image with origin at the
    lower left. Values must be finite and non-negative. The geometry engine integrates a
    raster exactly (each cell split along the grid lines, see :meth:`grid_lines`).
    """

    def __init__(self, values: ArrayLike, bounds: tuple[float, float, float, float]) -> None:
        v = np.asarray(values, dtype=np.float64)
        if v.ndim != 2 or min(v.shape) < 2:
            raise ValueError(f"raster values must be a 2-D array at least 2 x 2, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("raster values must be finite")
        if np.any(v < 0):
            raise ValueError(f"raster values must be non-negative, min is {v.min():g}")
        try:
            xmin, ymin, xmax, ymax = map(float, bounds)
        except (TypeError, ValueError):
            raise ValueError(f"bounds must be (xmin, ymin, xmax, ymax), got {bounds!r}") from None
        if (
            not np.isfinite([xmin, ymin, xmax, ymax]).all()
            or not np.isfinite([xmax - xmin, ymax - ymin]).all()
        ):
            raise ValueError(
                f"bounds must be finite with a finite width and height, got {bounds!r}"
            )
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"bounds must have xmax > xmin and ymax > ymin, got {bounds!r}")
        self.values, self.bounds = v, (xmin, ymin, xmax, ymax)
        self.subdivisions = int(min(6, max(1, np.ceil(max(v.shape) / 64))))

    def grid_lines(self) -> tuple[_F, _F] | None:
        """The x and y coordinates of the grid (nx,), (ny,): between consecutive lines (and in
        the clamped bands outside) the density is a polynomial of degree <= 2, which the
        engine integrates exactly. None for a subclass that redefines the values."""
        if self._overrides(Raster):
            return None
        xmin, ymin, xmax, ymax = self.bounds
        ny, nx = self.values.shape
        return np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny)

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        xmin, ymin, xmax, ymax = self.bounds
        ny, nx = self.values.shape
        fx = np.clip((q[:, 0] - xmin) / (xmax - xmin) * (nx - 1), 0, nx - 1)
        fy = np.clip((q[:, 1] - ymin) / (ymax - ymin) * (ny - 1), 0, ny - 1)
        i0 = np.minimum(fx.astype(np.intp), nx - 2)
        j0 = np.minimum(fy.astype(np.intp), ny - 2)
        tx, ty = fx - i0, fy - j0
        v = self.values
        return (
            v[j0, i0] * (1 - tx) * (1 - ty)
            + v[j0, i0 + 1] * tx * (1 - ty)
            + v[j0 + 1, i0] * (1 - tx) * ty
            + v[j0 + 1, i0 + 1] * tx * ty
        )


class DensityFunction(Density):
    """Wrap a user callable ``fn(q, t) -> (m,)`` as a density, validating every output.

    Parameters
    ----------
    fn : callable
        Vectorised density: ``fn(q, t)`` with q of shape (m, 2). A callable of q only is
        accepted when ``static=True``.
    derivative : callable, optional
        d(phi)/dt with the same signature; if omitted and the density is time-varying,
        a central finite difference with step ``eps`` is used.
    static : bool
        Whether phi does not depend on t.
    subdivisions : int
        Starting subdivision of the quadrature, 1 .. 16 (a hint, see the module docstring).

    Raises
    ------
    ValueError
        When ``fn`` returns the wrong shape, or a negative, NaN or infinite value (the
        message names the first bad point).
    """

    def __init__(
        self,
        fn: Callable[..., Any],
        derivative: Callable[..., Any] | None = None,
        *,
        static: bool = True,
        subdivisions: int = 1,
        eps: float = 1e-5,
    ) -> None:
        if not callable(fn):
            raise ValueError(f"fn must be callable, got {fn!r}")
        if (
            isinstance(subdivisions, bool)
            or not isinstance(subdivisions, (int, np.integer))
            or not 1 <= subdivisions <= MAX_SUBDIVISIONS
        ):
            raise ValueError(
                f"subdivisions must be an integer in 1 .. {MAX_SUBDIVISIONS} (a starting hint of "
                f"the error-controlled quadrature), got {subdivisions!r}"
            )
        self.fn, self.derivative = fn, derivative
        self.is_static = bool(static)
        self.subdivisions = int(subdivisions)
        self.eps = float(eps)

    def _eval(self, f: Callable[..., Any], q: _F, t: float) -> _F:
        try:
            out = f(q, t)
        except TypeError:
            if not self.is_static:
                raise
            out = f(q)
        return np.asarray(out, dtype=np.float64)

    def _check(self, out: _F, q: _F, what: str, signed: bool = False) -> _F:
        if out.shape != (q.shape[0],):
            raise ValueError(f"{what} returned shape {out.shape}, expected ({q.shape[0]},)")
        bad = ~np.isfinite(out) if signed else ~(np.isfinite(out) & (out >= 0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"{what} returned an invalid value {float(out[i])!r} at q[{i}] = {q[i].tolist()}"
                + ("" if signed else " (densities must be finite and non-negative)")
            )
        return out

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        return self._check(self._eval(self.fn, q, t), q, "density")

    def time_derivative(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        if self.is_static:
            return np.zeros(q.shape[0])
        if self.derivative is not None:
            return self._check(self._eval(self.derivative, q, t), q, "density derivative", True)
        h = self.eps
        return (self(q, t + h) - self(q, t - h)) / (2 * h)


def as_density(obj: Density | Callable[..., Any] | None) -> Density:
    """Return ``obj`` as a :class:`Density`: None gives Uniform(), a plain callable is wrapped
    in :class:`DensityFunction` (static)."""
    if obj is None:
        return Uniform()
    if isinstance(obj, Density):
        return obj
    if callable(obj):
        return DensityFunction(obj)
    raise ValueError(f"not a density: {obj!r}")
