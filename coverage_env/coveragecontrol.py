"""Read and write CoverageControl's instance files (KumarRobotics/CoverageControl 1.3.1).

CoverageControl describes an importance density function (IDF) in a text file that its
``WorldIDF(params, file)`` reads and ``WorldIDF.WriteDistributions`` /
``CoverageSystem.WriteEnvironment`` write, and the robots' start positions in another
(``CoverageSystem(params, world_idf, pos_file)``, ``WriteRobotPositions``). With
:func:`read_idf` and :func:`read_positions` any of its instances or data sets runs here::

    from coverage_env import voronoi_coverage_v0
    from coverage_env.coveragecontrol import read_instance

    env = voronoi_coverage_v0.parallel_env(scenario="lpac", **read_instance("0.env", "0.pos"))

IDF grammar
-----------
The file is a sequence of whitespace-separated tokens (CoverageControl reads it with
``file >> token``, so line breaks carry no meaning), each feature a keyword and its numbers:

=============== ================================================ ==========================
keyword         numbers                                          feature
=============== ================================================ ==========================
``CircularBND`` ``x y sigma scale``                              scale x N((x, y), sigma^2 I)
``BND``         ``x y sigma_x sigma_y rho scale``                scale x N((x, y), S), S =
                                                                 [[sx^2, rho sx sy],
                                                                 [rho sx sy, sy^2]]
``Uniform``     ``n importance x1 y1 ... xn yn``                 ``importance`` on a polygon
                                                                 of n vertices
=============== ================================================ ==========================

``scale`` is the feature's mass (its integral over the plane: CoverageControl's
``BivariateNormalDistribution`` is a normalised pdf times ``scale``). ``WriteDistributions``
puts the keyword on a line of its own and a polygon's vertices one per line; any layout
reads the same. Two additions of this reader that CoverageControl's does not accept: a
``#`` starts a comment that runs to the end of its line, and blank lines are skipped.

What the density is:

- Normal features become one :class:`~coverage_env.densities.NormalFeatures`, each cut to 0
  beyond ``truncation`` standard deviations (Mahalanobis) of its mean: CoverageControl's
  ``TruncationBND`` parameter (2 in its files), which is not part of the IDF file.
  CoverageControl 1.3.1 drops the correlation of every ``BND`` (its constructor tests the
  member ``rho_``, still 0, instead of the argument) and its CPU map then uses ``sigma_x``
  for both axes (its CUDA map uses ``sigma_x`` and ``sigma_y``). ``bnd="declared"`` (the
  default) reads a ``BND`` as written; ``bnd="coveragecontrol"`` as the CPU build of 1.3.1
  computes it (circular, sigma = ``sigma_x``).
- ``Uniform`` polygons become one :class:`UniformPolygons`: phi is the largest
  ``importance`` of the polygons holding the point (CoverageControl's map takes the maximum
  over the polygons holding a cell's midpoint, then adds the normal features). A polygon is
  any simple polygon (CoverageControl's random polygons need not be convex). Its map adds
  ``importance`` to a cell of side ``Resolution`` (1 in its files) whose normal features
  contribute their integral over the cell, so the density value is
  ``importance / resolution**2`` (``resolution=``).
- Both kinds in one file give a :class:`DensitySum` of the two.

CoverageControl's map is the cell integrals on 1 x 1 cells with a feature dropped where the
cell's midpoint is beyond the cut, scaled to a maximum of 1; the density here is the
continuous limit (the cut is the ellipse itself), and no normalized cost sees the scaling.

Integrals
---------
:class:`~coverage_env.densities.NormalFeatures` has a compiled form (the engine's error
control or the ``lpac`` scenarios' fixed rule, see its docstring). :class:`UniformPolygons`
and a :class:`DensitySum` holding one have none: a polygon's edge is a jump of the density
across a cell, which no closed form of the engine covers, so the engine integrates them by
calling them on its quadrature nodes. Under error control (``integration_tol`` finite) it
refines the triangles that an edge crosses; the estimate is only indicative at a jump (see
:mod:`coverage_env.geometry.engine`). :meth:`UniformPolygons.moments` gives the exact
integrals over any polygon (the intersections with the polygons' level sets, closed-form
polygon moments). Measured against them (a 1024 square, three polygons of importance 0.5 to
2, one not convex; 32 uniform agents, 5 draws; worst case; H_i and centroids over the cells
holding >= 1e-3 of the mass; milliseconds per partition on 2 CPU cores):

=========================== ======= ================== =============== ======= =======
integration                 H_V     cell mass / total  centroid / side H_i     ms
=========================== ======= ================== =============== ======= =======
fixed rule, subdivisions 2  7.5e-3  4.0e-3             8.9e-3          0.34    1
fixed rule, subdivisions 4  2.5e-3  1.6e-3             1.5e-3          0.23    9
fixed rule, subdivisions 8  2.3e-3  7.0e-4             1.0e-3          4.0e-2  41
``integration_tol=1e-3``    1.3e-4  1.9e-4             2.9e-4          6.2e-3  2200
=========================== ======= ================== =============== ======= =======

The error falls about as the first power of the triangle size at an edge; at
``integration_tol=1e-4`` a partition took 30 to 60 s and the cell masses were no closer (no
warning: the estimate misses slivers that no node sees). The ``lpac`` scenarios use the
fixed rule at subdivisions 2; for a density with polygons pass ``subdivisions=8`` (the
starting subdivision :class:`UniformPolygons` declares; ``tests/coverage_env/test_coveragecontrol.py``
checks its row). A :class:`DensitySum` with polygons evaluates its normal features with
numpy on the nodes too.

Positions file
--------------
``x y`` per robot, whitespace-separated (CoverageControl reads pairs of numbers until the
file ends); comments and blank lines as above.

Every reader raises ``ValueError`` naming the file, the line and the offending token.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coverage_env.densities import (
    KIND_GAUSSIANS,
    KIND_NORMAL_FEATURES,
    Density,
    NormalFeatures,
    _points,
)

__all__ = [
    "UniformPolygons",
    "DensitySum",
    "read_idf",
    "write_idf",
    "read_positions",
    "write_positions",
    "read_instance",
    "polygon_moments",
]

_F = NDArray[np.float64]
PathLike = str | os.PathLike[str]

# numbers after each keyword, by name (the names appear in error messages)
_FIELDS = {
    "CircularBND": ("x", "y", "sigma", "scale"),
    "BND": ("x", "y", "sigma_x", "sigma_y", "rho", "scale"),
}


def polygon_moments(vertices: ArrayLike, about: ArrayLike = (0.0, 0.0)) -> tuple[float, _F, float]:
    """Area, first moment and polar second moment of a simple polygon, exactly.

    Returns (A, S, J): A = area, S = integral of q over the polygon (2,), J = integral of
    ||q - about||^2. ``vertices`` (k, 2) in either orientation (the result is that of the
    counter-clockwise order)."""
    v = np.asarray(vertices, dtype=np.float64)
    c = np.asarray(about, dtype=np.float64)
    a, s, j = _ring_moments(v - c)
    if a < 0:
        a, s, j = -a, -s, -j
    return a, s + a * c, j


def _ring_moments(v: _F) -> tuple[float, _F, float]:
    """Signed (area, first moment, polar moment about 0) of a closed ring (shoelace)."""
    x, y = v[:, 0], v[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y1 - x1 * y
    a = 0.5 * float(cr.sum())
    sx = float(((x + x1) * cr).sum()) / 6.0
    sy = float(((y + y1) * cr).sum()) / 6.0
    ixx = float(((x * x + x * x1 + x1 * x1) * cr).sum()) / 12.0
    iyy = float(((y * y + y * y1 + y1 * y1) * cr).sum()) / 12.0
    return a, np.array([sx, sy]), ixx + iyy


def _shape_moments(geom: Any, about: _F) -> tuple[float, _F, float]:
    """(area, first moment, polar moment about ``about``) of a shapely (multi)polygon,
    holes subtracted."""
    import shapely

    a, s, j = 0.0, np.zeros(2), 0.0
    for poly in shapely.get_parts(geom):
        if not isinstance(poly, shapely.Polygon) or poly.is_empty:
            continue  # points and lines of a degenerate intersection carry no area
        poly = shapely.geometry.polygon.orient(poly, 1.0)  # exterior CCW, holes CW
        for ring in (poly.exterior, *poly.interiors):
            ra, rs, rj = _ring_moments(np.asarray(ring.coords)[:-1] - about)
            a, s, j = a + ra, s + rs, j + rj
    return a, s + a * about, j


class UniformPolygons(Density):
    """Uniform polygon features (CoverageControl's ``Uniform``): phi(q) is the largest
    ``importances[k]`` over the polygons k holding q, 0 outside all of them.

    Parameters
    ----------
    polygons : sequence of (n_k, 2) arrays
        Simple polygons (convex or not, either orientation, n_k >= 3, nonzero area).
    importances : (k,) array
        Density value on each polygon (finite, >= 0).

    Points on a polygon's boundary count as outside (CoverageControl's
    ``ON_BOUNDED_SIDE``); the boundary carries no mass. There is no compiled form (see the
    module docstring for how the engine integrates it); :meth:`moments` is exact.
    ``subdivisions`` = 8, the starting subdivision whose fixed-rule error the module
    docstring gives.
    """

    subdivisions = 8

    def __init__(self, polygons: Sequence[ArrayLike], importances: ArrayLike) -> None:
        import shapely

        imp = np.asarray(importances, dtype=np.float64).reshape(-1)
        polys = [np.asarray(p, dtype=np.float64) for p in polygons]
        if len(polys) < 1:
            raise ValueError("need at least one polygon")
        if imp.shape != (len(polys),):
            raise ValueError(f"need one importance per polygon ({len(polys)}), got {imp.size}")
        if not np.all(np.isfinite(imp)) or np.any(imp < 0):
            raise ValueError(f"importances must be finite and >= 0, got {imp.tolist()}")
        shapes = []
        for k, p in enumerate(polys):
            if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
                raise ValueError(f"polygon {k} must have shape (n, 2) with n >= 3, got {p.shape}")
            if not np.all(np.isfinite(p)):
                raise ValueError(f"polygon {k} has a non-finite vertex: {p.tolist()}")
            g = shapely.Polygon(p)
            if not g.is_valid or g.area <= 0:
                raise ValueError(
                    f"polygon {k} is not a simple polygon of positive area "
                    f"({shapely.is_valid_reason(g)}): {p.tolist()}"
                )
            shapely.prepare(g)
            shapes.append(g)
        self.polygons = polys
        self.importances = imp
        self._shapes = shapes
        self._bounds = np.array([g.bounds for g in shapes])  # (k, 4) xmin ymin xmax ymax
        self._layers: list[tuple[float, Any]] | None = None

    @property
    def n_features(self) -> int:
        return len(self.polygons)

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        import shapely

        q = _points(q)
        out = np.zeros(q.shape[0])
        x, y = q[:, 0], q[:, 1]
        for g, (x0, y0, x1, y1), v in zip(self._shapes, self._bounds, self.importances):
            box = np.flatnonzero((x > x0) & (x < x1) & (y > y0) & (y < y1))
            if box.size == 0 or v == 0:
                continue
            inside = box[shapely.contains_xy(g, x[box], y[box])]
            out[inside] = np.maximum(out[inside], v)
        return out

    def _level_sets(self) -> list[tuple[float, Any]]:
        """phi = sum_k w_k 1[U_k]: U_k the union of the polygons of importance >= l_k,
        w_k = l_k - l_{k+1} (levels l_1 > l_2 > ... > 0)."""
        if self._layers is None:
            import shapely

            levels = np.unique(self.importances[self.importances > 0])[::-1]
            layers = []
            for k, lev in enumerate(levels):
                below = levels[k + 1] if k + 1 < levels.size else 0.0
                u = shapely.union_all(
                    [g for g, v in zip(self._shapes, self.importances) if v >= lev]
                )
                layers.append((float(lev - below), u))
            self._layers = layers
        return self._layers

    def moments(
        self, region: ArrayLike | None = None, about: ArrayLike = (0.0, 0.0)
    ) -> tuple[float, _F, float]:
        """Exact (M, S, J) of phi over ``region`` (a simple polygon (k, 2); None: the plane):
        M = integral of phi, S = integral of q phi (2,), J = integral of ||q - about||^2 phi.
        The centroid is S / M; the cost H_i of a cell about its agent p_i is
        ``moments(cell, p_i)[2]``."""
        import shapely

        c = np.asarray(about, dtype=np.float64)
        clip = None if region is None else shapely.Polygon(np.asarray(region, dtype=np.float64))
        m, s, j = 0.0, np.zeros(2), 0.0
        for w, u in self._level_sets():
            piece = u if clip is None else shapely.intersection(u, clip)
            a, sa, ja = _shape_moments(piece, c)
            m, s, j = m + w * a, s + w * sa, j + w * ja
        return m, s, j

    def mass(self) -> float:
        """Integral of phi over the plane (overlaps counted once, at their largest value)."""
        return self.moments()[0]

    def __repr__(self) -> str:
        return f"UniformPolygons({self.n_features} polygons)"


class DensitySum(Density):
    """phi = sum of ``terms`` (Densities), e.g. a CoverageControl IDF's normal features
    plus its uniform polygons.

    ``compiled_form``: the terms' rows concatenated when every term has a compiled form of
    the same sum-of-terms kind (``KIND_GAUSSIANS`` or ``KIND_NORMAL_FEATURES``), which is
    exact (those forms are sums over their rows); None otherwise (a polygon term: the
    engine calls the sum on its nodes). ``subdivisions`` is the largest of the terms'.
    """

    def __init__(self, terms: Sequence[Density]) -> None:
        ts = list(terms)
        if not ts:
            raise ValueError("a DensitySum needs at least one term")
        for k, d in enumerate(ts):
            if not isinstance(d, Density):
                raise ValueError(f"term {k} is not a Density: {d!r}")
        self.terms = ts
        self.is_static = all(d.is_static for d in ts)
        self.subdivisions = max(int(d.subdivisions) for d in ts)

    def __call__(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        out = np.asarray(self.terms[0](q, t), dtype=np.float64).copy()
        for d in self.terms[1:]:
            out += d(q, t)
        return out

    def time_derivative(self, q: ArrayLike, t: float = 0.0) -> _F:
        q = _points(q)
        out = np.zeros(q.shape[0])
        for d in self.terms:
            if not d.is_static:
                out += d.time_derivative(q, t)
        return out

    def compiled_form(self, t: float = 0.0) -> tuple[int, _F] | None:
        if self._overrides(DensitySum):
            return None
        forms = [d.compiled_form(t) for d in self.terms]
        if any(f is None for f in forms):
            return None
        kinds = {int(f[0]) for f in forms if f is not None}
        if len(kinds) != 1 or not kinds <= {KIND_GAUSSIANS, KIND_NORMAL_FEATURES}:
            return None
        return kinds.pop(), np.concatenate([f[1] for f in forms if f is not None])

    def __repr__(self) -> str:
        return f"DensitySum({', '.join(repr(d) for d in self.terms)})"


# -- reading ------------------------------------------------------------------------------


def _tokens(path: PathLike) -> Iterator[tuple[str, int]]:
    """(token, line number) of a text file, ``#`` comments and blank lines skipped."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ValueError(f"cannot read {os.fspath(path)!r}: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{os.fspath(path)!r} is not a text file ({e.reason})") from None
    for ln, line in enumerate(text.splitlines(), start=1):
        for tok in line.split("#", 1)[0].split():
            yield tok, ln


class _Reader:
    def __init__(self, path: PathLike) -> None:
        self.name = os.fspath(path)
        self.it = _tokens(path)
        self.line = 0

    def error(self, line: int, msg: str) -> ValueError:
        return ValueError(f"{self.name}, line {line}: {msg}")

    def next(self) -> tuple[str, int] | None:
        tok = next(self.it, None)
        if tok is not None:
            self.line = tok[1]
        return tok

    def number(self, what: str, keyword: str, kw_line: int) -> tuple[float, int]:
        tok = self.next()
        if tok is None:
            raise self.error(
                self.line or kw_line,
                f"the file ends inside {keyword} (from line {kw_line}): {what} is missing",
            )
        s, ln = tok
        try:
            v = float(s)
        except ValueError:
            raise self.error(ln, f"{s!r} is not a number ({what} of {keyword})") from None
        if not math.isfinite(v):
            raise self.error(ln, f"{s!r} is not finite ({what} of {keyword})")
        return v, ln


def read_idf(
    path: PathLike,
    *,
    truncation: float | None = 2.0,
    resolution: float = 1.0,
    bnd: Literal["declared", "coveragecontrol"] = "declared",
) -> Density:
    """The density of a CoverageControl IDF file (grammar and meaning: the module docstring).

    Parameters
    ----------
    path : the file.
    truncation : CoverageControl's ``TruncationBND``: each normal feature is 0 beyond this
        many standard deviations; None keeps the whole pdf.
    resolution : CoverageControl's ``Resolution`` (side of its map cells): a ``Uniform``
        polygon's density is ``importance / resolution**2``.
    bnd : ``"declared"`` reads ``BND x y sigma_x sigma_y rho scale`` as written;
        ``"coveragecontrol"`` as CoverageControl 1.3.1's CPU build computes it (circular with
        sigma = sigma_x, rho dropped).

    Returns
    -------
    :class:`~coverage_env.densities.NormalFeatures` (normal features only),
    :class:`UniformPolygons` (polygons only) or a :class:`DensitySum` of both, features in
    the file's order within each kind.

    Raises
    ------
    ValueError
        Naming the file, the line and the token: an unreadable file, an unknown keyword, a
        token that is not a number (or not a vertex count), a value out of range (sigma or
        scale <= 0, |rho| >= 1, importance < 0, fewer than 3 vertices, a polygon that is not
        simple), a feature cut off by the end of the file, or a file with no feature.
    """
    if bnd not in ("declared", "coveragecontrol"):
        raise ValueError(f"bnd must be 'declared' or 'coveragecontrol', got {bnd!r}")
    if isinstance(resolution, bool) or not (
        isinstance(resolution, (int, float, np.number))
        and math.isfinite(resolution)
        and resolution > 0
    ):
        raise ValueError(f"resolution must be a finite positive number, got {resolution!r}")
    r = _Reader(path)
    means: list[tuple[float, float]] = []
    sigmas: list[tuple[float, float, float]] = []
    scales: list[float] = []
    polys: list[_F] = []
    imps: list[float] = []
    while (tok := r.next()) is not None:
        kw, kw_line = tok
        if kw in _FIELDS:
            vals: dict[str, float] = {}
            lines: dict[str, int] = {}
            for f in _FIELDS[kw]:
                vals[f], lines[f] = r.number(f, kw, kw_line)
            if kw == "CircularBND":
                sx = sy = vals["sigma"]
                rho = 0.0
                checks = [("sigma", sx > 0, "must be > 0")]
            else:
                sx, sy, rho = vals["sigma_x"], vals["sigma_y"], vals["rho"]
                checks = [
                    ("sigma_x", sx > 0, "must be > 0"),
                    ("sigma_y", sy > 0, "must be > 0"),
                    ("rho", abs(rho) < 1, "must lie in (-1, 1)"),
                ]
                if bnd == "coveragecontrol":
                    sy, rho = sx, 0.0
            checks.append(("scale", vals["scale"] > 0, "must be > 0 (the feature's mass)"))
            for f, ok, why in checks:
                if not ok:
                    raise r.error(lines[f], f"{f} of {kw} {why}, got {vals[f]!r}")
            means.append((vals["x"], vals["y"]))
            sigmas.append((sx, sy, rho))
            scales.append(vals["scale"])
        elif kw == "Uniform":
            nt = r.next()
            if nt is None:
                raise r.error(kw_line, "the file ends inside Uniform: the vertex count is missing")
            n_s, n_line = nt
            try:
                n = int(n_s)
            except ValueError:
                raise r.error(n_line, f"{n_s!r} is not a vertex count (n of Uniform)") from None
            if n < 3:
                raise r.error(n_line, f"a Uniform polygon needs at least 3 vertices, got {n_s!r}")
            imp, imp_line = r.number("importance", "Uniform", kw_line)
            if imp < 0:
                raise r.error(imp_line, f"importance of Uniform must be >= 0, got {imp!r}")
            v = np.empty((n, 2))
            for i in range(n):
                v[i, 0], _ = r.number(f"x{i + 1}", "Uniform", kw_line)
                v[i, 1], _ = r.number(f"y{i + 1}", "Uniform", kw_line)
            try:
                UniformPolygons([v], [1.0])
            except ValueError as e:
                msg = str(e).replace("polygon 0", "the Uniform polygon")
                raise r.error(kw_line, msg) from None
            polys.append(v)
            imps.append(imp / float(resolution) ** 2)
        else:
            raise r.error(
                kw_line,
                f"unknown feature type {kw!r} (expected CircularBND, BND or Uniform)",
            )
    terms: list[Density] = []
    if means:
        s = np.array(sigmas)
        circular = bool(np.all((s[:, 0] == s[:, 1]) & (s[:, 2] == 0)))
        terms.append(
            NormalFeatures(np.array(means), s[:, 0] if circular else s, scales, truncation)
        )
    if polys:
        terms.append(UniformPolygons(polys, imps))
    if not terms:
        raise ValueError(f"{r.name}: no feature (CircularBND, BND or Uniform) in the file")
    return terms[0] if len(terms) == 1 else DensitySum(terms)


def read_positions(path: PathLike, n_agents: int | None = None) -> _F:
    """Start positions (n, 2) from a CoverageControl positions file (``x y`` per robot).

    ``n_agents``: the count the file must hold (CoverageControl refuses a file whose count
    differs from its ``NumRobots``). ValueError names the file, line and token of a token
    that is not a finite number, an odd number of values, an empty file or a wrong count.
    """
    r = _Reader(path)
    vals: list[float] = []
    last = 0
    while (tok := r.next()) is not None:
        s, ln = tok
        axis = "x" if len(vals) % 2 == 0 else "y"
        try:
            v = float(s)
        except ValueError:
            raise r.error(ln, f"{s!r} is not a number ({axis} of robot {len(vals) // 2})") from None
        if not math.isfinite(v):
            raise r.error(ln, f"{s!r} is not finite ({axis} of robot {len(vals) // 2})")
        vals.append(v)
        last = ln
    if not vals:
        raise ValueError(f"{r.name}: no position in the file")
    if len(vals) % 2:
        raise r.error(last, f"robot {len(vals) // 2} has an x but no y ({len(vals)} numbers)")
    pos = np.array(vals).reshape(-1, 2)
    if n_agents is not None and pos.shape[0] != n_agents:
        raise ValueError(f"{r.name}: {pos.shape[0]} positions, expected {n_agents}")
    return pos


def read_instance(
    idf_path: PathLike, positions_path: PathLike, **idf_kwargs: Any
) -> dict[str, Any]:
    """Env keyword arguments for a CoverageControl instance: ``density`` (:func:`read_idf`
    with ``idf_kwargs``), ``initial_positions`` and ``n_agents`` (:func:`read_positions`).
    The domain is the scenario's (``lpac``: CoverageControl's 1024 square)."""
    pos = read_positions(positions_path)
    return {
        "density": read_idf(idf_path, **idf_kwargs),
        "initial_positions": pos,
        "n_agents": int(pos.shape[0]),
    }


# -- writing ------------------------------------------------------------------------------


def _num(v: float) -> str:
    """The shortest text that reads back as the same float."""
    f = float(v)
    return str(int(f)) if f.is_integer() and abs(f) < 1e15 else repr(f)


def _idf_lines(d: Density, resolution: float) -> list[str]:
    if isinstance(d, DensitySum):
        return [ln for t in d.terms for ln in _idf_lines(t, resolution)]
    if type(d) is NormalFeatures:
        out = []
        c = d.covariances
        for j in range(d.n_features):
            sx, sy = math.sqrt(c[j, 0, 0]), math.sqrt(c[j, 1, 1])
            rho = c[j, 0, 1] / (sx * sy)
            x, y = d.means[j]
            if sx == sy and rho == 0:
                out += ["CircularBND", " ".join(map(_num, (x, y, sx, d.scales[j])))]
            else:
                out += ["BND", " ".join(map(_num, (x, y, sx, sy, rho, d.scales[j])))]
        return out
    if type(d) is UniformPolygons:
        out = []
        for p, v in zip(d.polygons, d.importances):
            out += ["Uniform", f"{p.shape[0]} {_num(v * resolution * resolution)}"]
            out += [f"{_num(a)} {_num(b)}" for a, b in p]
        return out
    raise ValueError(
        f"write_idf writes NormalFeatures, UniformPolygons and their DensitySum, got {d!r}"
    )


def write_idf(path: PathLike, density: Density, *, resolution: float = 1.0) -> Path:
    """Write ``density`` as a CoverageControl IDF file, in the layout of its
    ``WriteDistributions`` (so that CoverageControl reads it back), every number in the
    shortest form that reads back exactly. A feature with sigma_x = sigma_y and rho = 0 is
    written ``CircularBND``, any other ``BND``. The truncation is not part of the format
    (pass it to :func:`read_idf`; CoverageControl's ``TruncationBND``); ``resolution`` as
    in :func:`read_idf`. Returns the path."""
    lines = _idf_lines(density, float(resolution))
    p = Path(path)
    p.write_text("\n".join(lines) + "\n")
    return p


def write_positions(path: PathLike, positions: ArrayLike) -> Path:
    """Write (n, 2) positions as a CoverageControl positions file (``x y`` per line)."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2 or not np.all(np.isfinite(pos)):
        raise ValueError(f"positions must be a finite (n, 2) array, got shape {pos.shape}")
    p = Path(path)
    p.write_text("".join(f"{_num(x)} {_num(y)}\n" for x, y in pos))
    return p
