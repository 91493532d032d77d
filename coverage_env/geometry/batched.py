"""Bounded Voronoi partitions of B environments at once (same domain, same density).

:func:`batched_partition` computes, for points ``(B, n, 2)``, exactly what
:func:`coverage_env.geometry.partition` computes for each ``points[b]`` (with
``compute_mec=False, compute_rates=False``, f = d^2), in one compiled call for the whole
batch instead of B rounds of Python dispatch:

- for a uniform density, or one with a compiled form (:meth:`Density.compiled_form`: the
  built-in analytic densities, time-varying ones included, each env at its own time), the
  engine's kernel ``_k_partition.batched_cells`` runs every env through the same clipper and
  integrals as the single-env engine, into per-env buffers, and ``batch_stack`` flattens
  the cells. The kernel releases the GIL, so with ``parallel`` the env range is split over
  a small pool of threads (results are the same: each env is computed by one thread);
- any other density (a user callable, a ``Raster``) is integrated env by env by the
  engine itself (one density call per env).

Either way the per-cell arithmetic is the single-env engine's, so results agree to the
last bit; ``tests/coverage_env/test_vector.py`` and ``tests/coverage_env/geometry/test_engine_forms.py``
check it env by env.
One env, and ``method="reference"`` (the shapely oracle), go through
:func:`~coverage_env.geometry.partition` directly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env._typing import F64 as _F
from coverage_env._typing import I64 as _I
from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry import engine
from coverage_env.geometry._k_layout import (
    MODE_NODES,
    MODE_UNIFORM,
    N_S,
    N_V,
    S_COST,
    S_ERR,
    S_MASS,
    S_POLAR,
    V_CENTROID,
    V_GRAD,
)
from coverage_env.geometry.types import Partition

__all__ = [
    "BatchedPartition",
    "batched_partition",
    "concat_batches",
    "num_threads",
    "run_on_threads",
    "PARALLEL_MIN_AGENTS",
    "THREADS_ENV",
]

_EMPTY_F = np.zeros(0)
# Per-env buffer of the batched kernel: 7 n + kq vertices. A bounded Voronoi partition of n
# cells in a convex kq-gon has at most 6 n - 6 + kq cell-vertex incidences (Euler's formula
# with vertices of degree >= 3), and at most that many neighbour entries; the extra n
# leaves room for near-degenerate cells. An env that needs more is recomputed with the
# worst case (n cells of the largest cell size). The buffers stay a fraction of the worst
# case (7 instead of about kq + 24 per agent), which keeps them in cache at large B.
_VERTICES_PER_AGENT = 7


@dataclass(frozen=True, eq=False)
class BatchedPartition:
    """Partitions of B environments of n agents each, stacked.

    Per-agent arrays have shape (B, n, ...); cells and neighbours are stored flat over the
    B n stacked agents (stacked agent ``b * n + i`` is agent i of env b): cell of agent
    (b, i) is ``vertices[offsets[b*n+i] : offsets[b*n+i+1]]`` and its neighbours are
    ``neighbor_index[neighbor_offsets[b*n+i] : ...]``, as *stacked* indices (subtract
    ``b * n`` for the index within env b). :meth:`env` returns env b as a
    :class:`~coverage_env.geometry.types.Partition`.

    Attributes
    ----------
    points : (B, n, 2); t : (B,).
    vertices : (V, 2); offsets : (B n + 1,) int64.
    mass, cost_per_agent, polar_moment : (B, n); centroid, gradient : (B, n, 2).
    cost, cost_lower_bound, covering_radius, total_mass : (B,).
    neighbor_index : (E,) int64 stacked indices; neighbor_offsets : (B n + 1,) int64.
    integration_error : (B, n) estimated relative error of each cell's integrals (see
        :class:`~coverage_env.geometry.types.Partition`); None from the shapely reference.
    """

    points: _F
    t: _F
    vertices: _F
    offsets: _I
    mass: _F
    centroid: _F
    cost_per_agent: _F
    cost: _F
    polar_moment: _F
    cost_lower_bound: _F
    gradient: _F
    covering_radius: _F
    total_mass: _F
    neighbor_index: _I
    neighbor_offsets: _I
    integration_error: _F | None = None

    @property
    def num_envs(self) -> int:
        return int(self.points.shape[0])

    @property
    def n(self) -> int:
        return int(self.points.shape[1])

    def env(self, b: int) -> Partition:
        """Env b as a :class:`Partition` (copies; neighbour indices local to env b; no MEC
        and zero rates, as computed)."""
        B, n = self.num_envs, self.n
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or not 0 <= b < B:
            raise ValueError(f"env index must be an integer in [0, {B}), got {b!r}")
        lo, hi = b * n, (b + 1) * n
        o = self.offsets[lo : hi + 1]
        no = self.neighbor_offsets[lo : hi + 1]
        obj = object.__new__(Partition)
        obj.__dict__.update(
            points=self.points[b].copy(),
            t=float(self.t[b]),
            vertices=self.vertices[o[0] : o[-1]].copy(),
            offsets=o - o[0],
            mass=self.mass[b].copy(),
            centroid=self.centroid[b].copy(),
            cost_per_agent=self.cost_per_agent[b].copy(),
            cost=float(self.cost[b]),
            polar_moment=self.polar_moment[b].copy(),
            cost_lower_bound=float(self.cost_lower_bound[b]),
            gradient=self.gradient[b].copy(),
            mass_rate=np.zeros(n),
            centroid_rate=np.zeros((n, 2)),
            mec_center=self.points[b].copy(),
            mec_radius=np.zeros(n),
            covering_radius=float(self.covering_radius[b]),
            neighbor_index=self.neighbor_index[no[0] : no[-1]] - lo,
            neighbor_offsets=no - no[0],
            integration_error=None
            if self.integration_error is None
            else self.integration_error[b].copy(),
        )
        return obj


def _wrap_one(part: Partition, t: _F) -> BatchedPartition:
    """A single-env partition as a batch of one (views, no copies)."""
    return BatchedPartition(
        points=part.points[None],
        t=t,
        vertices=part.vertices,
        offsets=part.offsets,
        mass=part.mass[None],
        centroid=part.centroid[None],
        cost_per_agent=part.cost_per_agent[None],
        cost=np.array([part.cost]),
        polar_moment=part.polar_moment[None],
        cost_lower_bound=np.array([part.cost_lower_bound]),
        gradient=part.gradient[None],
        covering_radius=np.array([part.covering_radius]),
        total_mass=part.mass.sum(keepdims=True),
        neighbor_index=part.neighbor_index,
        neighbor_offsets=part.neighbor_offsets,
        integration_error=None if part.integration_error is None else part.integration_error[None],
    )


def _from_partitions(parts: list[Partition], t: _F) -> BatchedPartition:
    """Stack single-env partitions (the fallback path; env b at time t[b])."""
    return concat_batches([_wrap_one(p, t[b : b + 1]) for b, p in enumerate(parts)])


def concat_batches(parts: list[BatchedPartition]) -> BatchedPartition:
    """Batched partitions of consecutive env ranges joined into one (in order): per-env
    arrays concatenated, cell and neighbour offsets and stacked neighbour indices rebased.
    The result equals the partition of the whole batch computed at once.

    Raises
    ------
    ValueError
        If ``parts`` is empty or the parts have different numbers of agents.
    """
    if not parts:
        raise ValueError("concat_batches needs at least one batched partition")
    n = parts[0].n
    if any(p.n != n for p in parts):
        raise ValueError(f"all parts must have n = {n} agents, got {[p.n for p in parts]}")
    if len(parts) == 1:
        return parts[0]
    offs = [np.zeros(1, dtype=np.int64)]
    noffs = [np.zeros(1, dtype=np.int64)]
    nbs = []
    v0 = e0 = b0 = 0
    for p in parts:
        offs.append(p.offsets[1:] + v0)
        noffs.append(p.neighbor_offsets[1:] + e0)
        nbs.append(p.neighbor_index + b0 * n)
        v0 += p.vertices.shape[0]
        e0 += p.neighbor_index.shape[0]
        b0 += p.num_envs

    def cat(name: str) -> Any:
        return np.concatenate([getattr(p, name) for p in parts])

    errs = [p.integration_error for p in parts]
    err: _F | None = None if any(e is None for e in errs) else np.concatenate(errs)  # type: ignore[arg-type]

    return BatchedPartition(
        points=cat("points"),
        t=cat("t"),
        vertices=cat("vertices"),
        offsets=np.concatenate(offs),
        mass=cat("mass"),
        centroid=cat("centroid"),
        cost_per_agent=cat("cost_per_agent"),
        cost=cat("cost"),
        polar_moment=cat("polar_moment"),
        cost_lower_bound=cat("cost_lower_bound"),
        gradient=cat("gradient"),
        covering_radius=cat("covering_radius"),
        total_mass=cat("total_mass"),
        neighbor_index=np.concatenate(nbs),
        neighbor_offsets=np.concatenate(noffs),
        integration_error=err,
    )


def batched_partition(
    points: NDArray[np.float64],
    domain: ConvexPolygon,
    density: Density | None = None,
    t: NDArray[np.float64] | float = 0.0,
    *,
    subdivisions: int | None = None,
    method: str = "fast",
    parallel: bool | None = None,
    tol: float | None = None,
    strict: bool = False,
) -> BatchedPartition:
    """Partitions of Q by ``points[b]`` for every environment b.

    Parameters
    ----------
    points : (B, n, 2) generators, each inside Q.
    domain : Q (shared by all environments).
    density : phi(q, t) (shared); None means uniform 1.
    t : (B,) times (or one float for all).
    subdivisions, method, tol, strict : as in :func:`coverage_env.geometry.partition`
        (a warning or error names the env of the cell that missed ``tol``).
    parallel : bool, optional
        Split the envs over :func:`num_threads` threads (the compiled kernel releases the
        GIL). Default: when the batch holds at least ``PARALLEL_MIN_AGENTS`` agents
        (smaller batches finish before threads pay off; on a machine whose other cores
        are busy a threaded call waits for them). The result is the same either way: each
        env is computed by one thread, with the same arithmetic. Only densities the
        kernels evaluate themselves (uniform, or with a compiled form) are threaded.

    Returns
    -------
    BatchedPartition
        ``result.env(b)`` equals ``partition(points[b], domain, density, t[b],
        compute_mec=False, compute_rates=False, tol=tol)``.

    Raises
    ------
    ValueError
        A point not finite or outside Q (the message names the env and the agent), or a
        density value that is not finite and non-negative.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 2 or p.shape[0] == 0 or p.shape[1] == 0:
        raise ValueError(f"points must have shape (B, n, 2) with B, n >= 1, got {p.shape}")
    B, n, _ = p.shape
    if np.ndim(t) == 0:
        tt = np.full(B, float(t))  # type: ignore[arg-type]
    else:
        tt = np.array(t, dtype=np.float64)
        if tt.shape != (B,):
            raise ValueError(f"t must be a float or have shape ({B},), got {tt.shape}")
    if not np.isfinite(tt).all():
        raise ValueError(f"t must be finite, got {tt.tolist()}")
    dens = density if isinstance(density, Density) else as_density(density)
    tol_ = engine.check_tol(tol)
    if method == "reference":
        return _per_env(p, domain, dens, tt, subdivisions, "reference", tol_, strict)
    if method != "fast":
        raise ValueError(f"method must be 'fast' or 'reference', got {method!r}")
    if B == 1:  # one env: the engine itself (less bookkeeping)
        one = engine.partition(
            p[0], domain, dens, tt[0], subdivisions=subdivisions, compute_mec=False,
            compute_rates=False, tol=tol_, strict=strict,
        )  # fmt: skip
        return _wrap_one(one, tt)
    return _fast_partition(p, domain, dens, tt, subdivisions, parallel, tol_, strict)


PARALLEL_MIN_AGENTS = 1024  # smaller batches run on the calling thread by default (measured
# at n = 16 on 2 cores: threads win from B = 64, break even at B = 32 and lose at B <= 16,
# where handing work to the pool costs about as much as half the step)
_pool: Any = None


def _forms(dens: Density, tt: _F) -> NDArray[np.float64] | None:
    """The density's compiled forms, (1, m, 8) when one serves every env (static density or
    one time), else (B, m, 8); None when it has none (or their shapes differ in time)."""
    if dens.is_static or np.all(tt == tt[0]):
        spec = dens.compiled_form(float(tt[0]))
        return None if spec is None else np.ascontiguousarray(spec[1], np.float64)[None]
    specs = [dens.compiled_form(float(v)) for v in tt]
    if any(sp is None for sp in specs):
        return None
    rows = [np.asarray(sp[1], dtype=np.float64) for sp in specs]  # type: ignore[index]
    if len({sp[0] for sp in specs}) != 1 or len({r.shape for r in rows}) != 1:  # type: ignore[index]
        return None
    return np.ascontiguousarray(np.stack(rows))


THREADS_ENV = "COVERAGE_ENV_NUM_THREADS"


def num_threads() -> int:
    """Threads a parallel :func:`batched_partition` uses: the environment variable
    ``COVERAGE_ENV_NUM_THREADS`` when set (a positive integer), else the CPUs this process
    may run on.

    Raises
    ------
    ValueError
        If ``COVERAGE_ENV_NUM_THREADS`` is set to anything but a positive integer.
    """
    env = os.environ.get(THREADS_ENV)
    if env:
        try:
            k = int(env)
        except ValueError:
            k = 0
        if k < 1:
            raise ValueError(f"{THREADS_ENV} must be a positive integer, got {env!r}")
        return k
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def run_on_threads(fn: Any, B: int, k: int | None = None) -> None:
    """``fn(b0, b1)`` over k (default :func:`num_threads`) contiguous ranges of B envs: the
    first on the calling thread, the others on a shared pool. Pays off when fn spends its
    time in compiled code that releases the GIL; exceptions propagate."""
    _run_ranges(fn, B, min(B, num_threads() if k is None else k))


def _run_ranges(fn: Any, B: int, k: int) -> None:
    """fn(b0, b1) over k contiguous env ranges, on a thread pool (fn releases the GIL)."""
    global _pool
    if k <= 1:
        fn(0, B)
        return
    if _pool is None or _pool[0] != os.getpid() or _pool[1] < k - 1:
        # (re)created in a forked child, whose copy of the parent's pool has no threads
        from concurrent.futures import ThreadPoolExecutor

        if _pool is not None and _pool[0] == os.getpid():
            _pool[2].shutdown(wait=False)  # a larger pool replaces it
        _pool = (os.getpid(), k - 1, ThreadPoolExecutor(max_workers=k - 1,
                                                        thread_name_prefix="coverage-geom"))  # fmt: skip
    cuts = np.linspace(0, B, k + 1).round().astype(int).tolist()
    futures = [_pool[2].submit(fn, cuts[j], cuts[j + 1]) for j in range(1, k)]
    try:
        fn(cuts[0], cuts[1])  # the first range on the calling thread
    finally:
        for f in futures:
            f.result()


def _run_envs(kernel: Any, args: tuple[Any, ...], b0: int, b1: int) -> None:
    kernel(b0, b1, *args)


def _compiled_partition(
    p: _F, domain: ConvexPolygon, dens: Density, tt: _F, subdivisions: int | None,
    parallel: bool | None, tol: float = engine.DEFAULT_TOL, strict: bool = False,
) -> BatchedPartition | None:  # fmt: skip
    """All B envs through ``_k_partition.batched_cells`` (on several threads when ``parallel``)
    for densities the kernels integrate themselves: uniform, or with a compiled form. None
    for the others."""
    B, n, _ = p.shape
    mode, value, table, tab_off, s, kind, form = engine._integration(
        dens, 2.0, float(tt[0]), subdivisions, p[0]
    )
    if mode == MODE_NODES:
        return None
    mode = engine._prefer_gauss(mode, kind, form, tol)
    forms: NDArray[np.float64] | None = form[None]  # the form at tt[0] serves every env
    if not (mode == MODE_UNIFORM or dens.is_static or np.all(tt == tt[0])):
        forms = _forms(dens, tt)
        if forms is None:
            return None
    K = engine._k()
    _, qv, qn, qo, diam, l_ref = engine._domain_entry(domain)
    p_abs = p
    p, qv, qo, origin = engine._relative_to_domain(p, domain, qv, qo, mode)
    if parallel is None:
        parallel = B * n >= PARALLEL_MIN_AGENTS
    k = min(num_threads(), B) if parallel and B > 1 else 1
    cap = qv.shape[0] + 24
    # vertices (and neighbour entries) per env: see _VERTICES_PER_AGENT
    env_cap = _VERTICES_PER_AGENT * n + qv.shape[0] + 8
    while True:
        vbuf = np.empty((B, env_cap, 2))
        lbuf = np.zeros((B, 2), dtype=np.int64)
        nbuf = np.empty((B, env_cap), dtype=np.int64)
        ibuf = np.zeros((B, 2, n + 1), dtype=np.int64)
        S = np.empty((B, N_S, n))
        V = np.empty((B, N_V, n, 2))
        scal = np.empty((B, 3))
        codes = np.full(B, -1, dtype=np.int64)
        args = (p, qv, qn, qo, diam, cap, mode, value, table, tab_off, s, l_ref,
                kind, forms, vbuf, lbuf, nbuf, ibuf, S, V, scal, codes, tol, engine._RULE)  # fmt: skip
        run = partial(_run_envs, K.batched_cells, args)
        if k > 1:
            _run_ranges(run, B, k)
        else:
            run(0, B)
        bad_envs = np.flatnonzero(codes >= 0)
        if bad_envs.size:
            b = int(bad_envs[0])
            try:
                domain.validate_points(p_abs[b])
            except ValueError as err:
                raise ValueError(f"env {b}: {err}") from None
            raise ValueError(f"env {b}: points[{int(codes[b])}] is not valid")  # pragma: no cover
        if not (codes == -2).any():
            break
        cap = qv.shape[0] + n + 4  # each clip adds at most one vertex
        env_cap = n * cap
    verts, offs, nb_idx, nb_off = K.batch_stack(p, vbuf, lbuf, nbuf, ibuf)
    if origin is not None:  # back to the domain's coordinates
        verts = verts + origin
        V[:, V_CENTROID] += origin
        p = p_abs
    est = S[:, S_ERR]
    if tol < float("inf"):
        _check_batch_errors(est, tol, dens, strict)
    mass = S[:, S_MASS]
    return BatchedPartition(
        points=p,
        t=tt,
        vertices=verts,
        offsets=offs,
        mass=mass,
        centroid=V[:, V_CENTROID],
        cost_per_agent=S[:, S_COST],
        cost=scal[:, 1],
        polar_moment=S[:, S_POLAR],
        cost_lower_bound=scal[:, 2],
        gradient=V[:, V_GRAD],
        covering_radius=scal[:, 0],
        total_mass=mass.sum(axis=1),
        neighbor_index=nb_idx,
        neighbor_offsets=nb_off,
        integration_error=est,
    )


def _check_batch_errors(err: _F, tol: float, dens: Density, strict: bool) -> None:
    """The engine's warning (or error) for the first env with a cell above tol."""
    over = np.flatnonzero((err > tol).any(axis=1))
    if over.size:
        b = int(over[0])
        engine._check_errors(err[b], tol, dens, strict, where=f"env {b} ({over.size} envs): ")


def _fast_partition(
    p: _F, domain: ConvexPolygon, dens: Density, tt: _F, subdivisions: int | None,
    parallel: bool | None = None, tol: float = engine.DEFAULT_TOL, strict: bool = False,
) -> BatchedPartition:  # fmt: skip
    """The batched path (see the module docstring); p (B, n, 2) C-contiguous, tt (B,)."""
    done = _compiled_partition(p, domain, dens, tt, subdivisions, parallel, tol, strict)
    if done is not None:
        return done
    return _per_env(p, domain, dens, tt, subdivisions, "fast", tol, strict)  # called on nodes


def _per_env(
    p: _F, domain: ConvexPolygon, dens: Density, tt: _F, subdivisions: int | None, method: str,
    tol: float = engine.DEFAULT_TOL, strict: bool = False,
) -> BatchedPartition:  # fmt: skip
    """The engine (or its shapely oracle), env by env; a bad point is named with its env."""
    parts = []
    for b in range(p.shape[0]):
        try:
            parts.append(
                engine.partition(
                    p[b],
                    domain,
                    dens,
                    tt[b],
                    subdivisions=subdivisions,
                    method=method,
                    compute_mec=False,
                    compute_rates=False,
                    tol=tol,
                    strict=strict,
                )  # fmt: skip
            )
        except ValueError as err:
            if "points[" in str(err):
                raise ValueError(f"env {b}: {err}") from None
            raise
    return _from_partitions(parts, tt)
