"""Bounded Voronoi partitions of B environments at once (same domain, same density).

:func:`batched_partition` computes, for points ``(B, n, 2)``, exactly what
:func:`coverage_env.geometry.partition` computes for each ``points[b]`` (with
``compute_mec=False, compute_rates=False``, f = d^2), but with a handful of compiled calls
for the whole batch instead of B rounds of Python dispatch:

1. the engine's own cell clipper (``_kernels._clip``) runs on every environment into one
   (B, n, cap) buffer, so every cell is bit-for-bit the cell the single-env engine builds
   (one compiled call per env: a compiled loop over the envs measured no faster, costs a
   cold compile per process, and numba's disk cache would not notice edits to the clipper
   it calls);
2. the B n cells are stacked (neighbour labels shifted to stacked indices) and flattened by
   the engine's ``_assemble`` kernel in chunks of envs, which also yields the closed-form
   uniform moments or the fan-quadrature nodes of all their cells;
3. the density is evaluated once per chunk on the nodes of all its environments (once per
   distinct time for a time-varying density), and the engine's ``reduce_nodes`` kernel
   integrates all its cells in one call.

Per-cell arithmetic is that of the single-env engine, so results agree to the last bit;
only the bookkeeping is batched. The kernels are the engine's own (private to this
package, versioned with it); ``tests/test_vector.py`` checks the batched result against
:func:`~coverage_env.geometry.partition` env by env, bit for bit. One env, and
``method="reference"`` (the shapely oracle), go through
:func:`~coverage_env.geometry.partition` directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coverage_env.densities import Density, as_density
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry import engine
from coverage_env.geometry.quadrature import stacked_tables
from coverage_env.geometry.types import Partition

__all__ = ["BatchedPartition", "batched_partition"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]
_EMPTY_F = np.zeros(0)

_small: Any = None


def _small_kernels() -> Any:
    """Three bookkeeping kernels (compiled on first use, cached on disk: they call no other
    compiled function, so numba's cache stays valid)."""
    global _small
    if _small is None:
        from numba import njit

        @njit(cache=True)
        def stack_labels(cl, b0, n):  # (Bc, n, cap) int64, in place
            for b in range(cl.shape[0]):
                shift = b * n
                for i in range(n):
                    for a in range(cl.shape[2]):
                        if cl[b, i, a] >= 0:
                            cl[b, i, a] += shift
            return b0

        @njit(cache=True)
        def env_cover(ps, verts, offs, n):  # -> (B,) farthest vertex from its generator
            B = ps.shape[0] // n
            out = np.zeros(B)
            for c in range(ps.shape[0]):
                b = c // n
                px = ps[c, 0]
                py = ps[c, 1]
                for v in range(offs[c], offs[c + 1]):
                    dx = verts[v, 0] - px
                    dy = verts[v, 1] - py
                    d = np.sqrt(dx * dx + dy * dy)
                    if d > out[b]:
                        out[b] = d
            return out

        @njit(cache=True)
        def env_sums(x, n):  # (B n,) -> (B,) sums in index order (as a compiled arr.sum())
            B = x.shape[0] // n
            out = np.zeros(B)
            for b in range(B):
                acc = 0.0
                for i in range(b * n, (b + 1) * n):
                    acc += x[i]
                out[b] = acc
            return out

        _small = (stack_labels, env_cover, env_sums)
    return _small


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
    )


def _from_partitions(parts: list[Partition], t: _F) -> BatchedPartition:
    """Stack single-env partitions (the fallback path)."""
    n = parts[0].n
    offs = [np.zeros(1, dtype=np.int64)]
    noffs = [np.zeros(1, dtype=np.int64)]
    v0 = 0
    e0 = 0
    nbs = []
    for b, p in enumerate(parts):
        offs.append(p.offsets[1:] + v0)
        noffs.append(p.neighbor_offsets[1:] + e0)
        nbs.append(p.neighbor_index + b * n)
        v0 += p.vertices.shape[0]
        e0 += p.neighbor_index.shape[0]
    return BatchedPartition(
        points=np.stack([p.points for p in parts]),
        t=t,
        vertices=np.concatenate([p.vertices for p in parts]),
        offsets=np.concatenate(offs),
        mass=np.stack([p.mass for p in parts]),
        centroid=np.stack([p.centroid for p in parts]),
        cost_per_agent=np.stack([p.cost_per_agent for p in parts]),
        cost=np.array([p.cost for p in parts]),
        polar_moment=np.stack([p.polar_moment for p in parts]),
        cost_lower_bound=np.array([p.cost_lower_bound for p in parts]),
        gradient=np.stack([p.gradient for p in parts]),
        covering_radius=np.array([p.covering_radius for p in parts]),
        total_mass=np.array([float(p.mass.sum()) for p in parts]),
        neighbor_index=np.concatenate(nbs).astype(np.int64),
        neighbor_offsets=np.concatenate(noffs),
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
) -> BatchedPartition:
    """Partitions of Q by ``points[b]`` for every environment b.

    Parameters
    ----------
    points : (B, n, 2) generators, each inside Q.
    domain : Q (shared by all environments).
    density : phi(q, t) (shared); None means uniform 1.
    t : (B,) times (or one float for all).
    subdivisions, method : as in :func:`coverage_env.geometry.partition`.
    parallel : bool, optional
        Spread the envs over numba's threads (``numba.set_num_threads`` sets how many).
        Default: when the batch holds at least ``PARALLEL_MIN_AGENTS`` agents and numba
        has more than one thread (smaller batches finish before threads pay off, and on
        a machine whose other cores are busy a threaded call waits for them). The result
        is the same either way: each env is computed by one thread, in the same order.

    Returns
    -------
    BatchedPartition
        ``result.env(b)`` equals ``partition(points[b], domain, density, t[b],
        compute_mec=False, compute_rates=False)``.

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
    if method == "reference":
        parts = [
            engine.partition(
                p[b],
                domain,
                dens,
                tt[b],
                subdivisions=subdivisions,
                method="reference",
                compute_mec=False,
                compute_rates=False,
            )  # fmt: skip
            for b in range(B)
        ]
        return _from_partitions(parts, tt)
    if method != "fast":
        raise ValueError(f"method must be 'fast' or 'reference', got {method!r}")
    if B == 1:  # one env: the engine itself (less bookkeeping)
        one = engine.partition(
            p[0], domain, dens, tt[0], subdivisions=subdivisions, compute_mec=False,
            compute_rates=False,
        )  # fmt: skip
        return _wrap_one(one, tt)
    return _fast_partition(p, domain, dens, tt, subdivisions, parallel)


PARALLEL_MIN_AGENTS = 512  # smaller batches run on the calling thread by default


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


def _compiled_partition(
    p: _F, domain: ConvexPolygon, dens: Density, tt: _F, subdivisions: int | None,
    parallel: bool | None,
) -> BatchedPartition | None:  # fmt: skip
    """All B envs in one compiled call (:func:`_kernels.batched_cells`, over numba's threads
    when ``parallel``) for densities the kernels integrate themselves: uniform, or with a
    compiled form. None for the others."""
    B, n, _ = p.shape
    mode, value, table, tab_off, s, kind, form = engine._integration(
        dens, 2.0, float(tt[0]), subdivisions, p[0]
    )
    if mode == engine.MODE_NODES:
        return None
    forms = form[None] if mode == engine.MODE_UNIFORM else _forms(dens, tt)
    if forms is None:
        return None
    K = engine._k()
    qv, qn, qo = engine._domain_arrays(domain)
    if parallel is None:
        parallel = B > 1 and B * n >= PARALLEL_MIN_AGENTS and _num_threads() > 1
    kernel = K.batched_cells_parallel if parallel else K.batched_cells
    l_ref = float(engine._reference_edge(domain.bounds))
    cap = qv.shape[0] + 24
    while True:
        codes, verts, offs, nb_idx, nb_off, S, V, scal = kernel(
            p, qv, qn, qo, domain.diameter, cap, mode, value, table, tab_off, s, l_ref, kind,
            forms,
        )  # fmt: skip
        bad_envs = np.flatnonzero(codes >= 0)
        if bad_envs.size:
            b = int(bad_envs[0])
            try:
                domain.validate_points(p[b])
            except ValueError as err:
                raise ValueError(f"env {b}: {err}") from None
            raise ValueError(f"env {b}: points[{int(codes[b])}] is not valid")  # pragma: no cover
        if not (codes == -2).any():
            break
        cap = qv.shape[0] + n + 4  # each clip adds at most one vertex
    mass = S[:, K.S_MASS]
    return BatchedPartition(
        points=p,
        t=tt,
        vertices=verts,
        offsets=offs,
        mass=mass,
        centroid=V[:, K.V_CENTROID],
        cost_per_agent=S[:, K.S_COST],
        cost=scal[:, 1],
        polar_moment=S[:, K.S_POLAR],
        cost_lower_bound=scal[:, 2],
        gradient=V[:, K.V_GRAD],
        covering_radius=scal[:, 0],
        total_mass=mass.sum(axis=1),
        neighbor_index=nb_idx,
        neighbor_offsets=nb_off,
    )


def _num_threads() -> int:
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)  # the pool size (get_num_threads is slower)


def _fast_partition(
    p: _F, domain: ConvexPolygon, dens: Density, tt: _F, subdivisions: int | None,
    parallel: bool | None = None,
) -> BatchedPartition:  # fmt: skip
    """The batched path (see the module docstring); p (B, n, 2) C-contiguous, tt (B,)."""
    done = _compiled_partition(p, domain, dens, tt, subdivisions, parallel)
    if done is not None:
        return done
    B, n, _ = p.shape
    K = engine._k()
    qv, qn, qo = engine._domain_arrays(domain)
    todo = np.arange(n, dtype=np.int64)
    radius = np.inf  # exact Voronoi cells
    cap = qv.shape[0] + 24
    while True:
        cx = np.empty((B, n, cap))
        cy = np.empty((B, n, cap))
        cl = np.empty((B, n, cap), dtype=np.int64)
        cnt = np.zeros((B, n), dtype=np.int64)
        used = np.empty((B, n))
        status = np.zeros((B, n), dtype=np.int64)
        bad_env = bad = -1
        for b in range(B):  # the engine's own clipper, env by env
            bad = K._clip(
                p[b], qv, qn, qo, domain.diameter, todo, radius, False,
                cx[b], cy[b], cl[b], cnt[b], used[b], status[b],
            )  # fmt: skip
            if bad >= 0:
                bad_env = b
                break
        if bad_env >= 0:
            try:
                domain.validate_points(p[bad_env])
            except ValueError as err:
                raise ValueError(f"env {bad_env}: {err}") from None
            raise ValueError(f"env {bad_env}: points[{bad}] is not valid")  # pragma: no cover
        if not status.any():
            break
        cap = qv.shape[0] + n + 4  # each clip adds at most one vertex
    # here the density is called on the quadrature nodes (it has no compiled form)
    uniform = False
    s = int(dens.subdivisions if subdivisions is None else subdivisions)
    l_ref = float(engine._reference_edge(domain.bounds))
    table, tab_off = stacked_tables(s)  # subdivisions 0 .. 4 s
    # the engine's _assemble arguments after the cell buffers
    named = (
        domain.diameter, False, True, engine.MODE_NODES, 1.0, table, tab_off, s, l_ref, 0,
        engine._FORM0, False,
    )  # fmt: skip
    # Envs are integrated in chunks of about NODE_BUDGET quadrature nodes, so that the
    # node arrays and the density's temporaries stay in cache.
    per_env = 16 * s * s * cnt.sum(axis=1)  # (B,) estimated nodes per env (mode 1)
    chunks = [(0, B)] if uniform else _chunks(per_env, NODE_BUDGET)
    done = [
        _assemble_chunk(K, p, cx, cy, cl, cnt, b0, b1, uniform, named, dens, tt)
        for b0, b1 in chunks
    ]  # fmt: skip
    return done[0] if len(done) == 1 else _concat(done)


NODE_BUDGET = 1 << 15  # quadrature nodes per chunk of environments (measured: 2x faster than
# one chunk for the ring of Figure 2 at B = 128, no change for the Gaussian)


def _chunks(per_env: _I, budget: int) -> list[tuple[int, int]]:
    """Consecutive env ranges [b0, b1) holding about ``budget`` nodes each (at least one env)."""
    out = []
    b0 = 0
    acc = 0
    for b, k in enumerate(per_env.tolist()):
        if acc and acc + k > budget:
            out.append((b0, b))
            b0, acc = b, 0
        acc += k
    out.append((b0, per_env.shape[0]))
    return out


def _assemble_chunk(
    K: Any, p: _F, cx: _F, cy: _F, cl: _I, cnt: _I, b0: int, b1: int, uniform: bool,
    named: tuple[Any, ...], dens: Density, tt: _F,
) -> BatchedPartition:  # fmt: skip
    """Flatten and integrate the cells of envs [b0, b1) (stacked indices local to the chunk)
    with the engine's ``_assemble`` and ``reduce_nodes`` (packed outputs S, V)."""
    B = b1 - b0
    n = p.shape[1]
    cap = cx.shape[2]
    N = B * n
    stack_labels, env_cover, env_sums = _small_kernels()
    lab = cl[b0:b1]
    if B > 1:
        lab = lab.copy()
        stack_labels(lab, b0, n)  # neighbour labels -> stacked indices
    ps = p[b0:b1].reshape(N, 2)
    out = K._assemble(
        ps, cx[b0:b1].reshape(N, cap), cy[b0:b1].reshape(N, cap), lab.reshape(N, cap),
        cnt[b0:b1].reshape(N), *named,
    )  # fmt: skip
    verts, I, nb_idx, nodes, S, V, cov, _, _ = out
    offs, nb_off, node_off = I[0], I[1], I[2]
    t = tt[b0:b1]
    if not uniform:
        _reduce_batched(K, ps, node_off, nodes, dens, t, n, S, V)
    # covering radius per env: the farthest cell vertex from its generator
    cover = np.array([cov]) if B == 1 else env_cover(ps, verts, offs, n)
    cost, polar = S[K.S_COST], S[K.S_POLAR]
    # the engine sums H_i in index order in its compiled kernel: so does env_sums
    cost_tot, polar_tot = env_sums(cost, n), env_sums(polar, n)
    mass = S[K.S_MASS].reshape(B, n)
    return BatchedPartition(
        points=p[b0:b1],
        t=t,
        vertices=verts,
        offsets=offs,
        mass=mass,
        centroid=V[K.V_CENTROID].reshape(B, n, 2),
        cost_per_agent=cost.reshape(B, n),
        cost=cost_tot,
        polar_moment=polar.reshape(B, n),
        cost_lower_bound=polar_tot,
        gradient=V[K.V_GRAD].reshape(B, n, 2),
        covering_radius=cover,
        total_mass=mass.sum(axis=1),
        neighbor_index=nb_idx,
        neighbor_offsets=nb_off,
    )


def _concat(parts: list[BatchedPartition]) -> BatchedPartition:
    """Join chunk results (shifting offsets and stacked neighbour indices)."""
    offs = [np.zeros(1, dtype=np.int64)]
    noffs = [np.zeros(1, dtype=np.int64)]
    nbs = []
    v0 = e0 = a0 = 0
    for c in parts:
        offs.append(c.offsets[1:] + v0)
        noffs.append(c.neighbor_offsets[1:] + e0)
        nbs.append(c.neighbor_index + a0)
        v0 += c.vertices.shape[0]
        e0 += c.neighbor_index.shape[0]
        a0 += c.num_envs * c.n
    cat = lambda k: np.concatenate([getattr(c, k) for c in parts])  # noqa: E731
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
    )


def _reduce_batched(
    K: Any, ps: _F, node_off: _I, nodes: _F, dens: Density, t: _F, n: int, S: _F, V: _F
) -> None:
    """Density on all nodes of all environments (one call per distinct time when the
    density varies in time), then the engine's reduction over all cells into S, V."""
    q = nodes[:2].T  # (N, 2), column-major: each coordinate column is contiguous
    if dens.is_static or np.all(t == t[0]):
        phi = np.asarray(dens(q, float(t[0])), dtype=np.float64)
    else:
        B = t.shape[0]
        env_start = node_off[np.arange(B + 1) * n]  # node range of env b
        node_env = np.repeat(np.arange(B), np.diff(env_start))
        phi = np.empty(q.shape[0])
        for tv in np.unique(t):
            sel = np.flatnonzero(t == tv)
            mask = np.isin(node_env, sel)
            phi[mask] = np.asarray(dens(q[mask], float(tv)), dtype=np.float64)
    if phi.shape != (q.shape[0],):
        raise ValueError(f"density returned shape {phi.shape} for {q.shape[0]} points")
    bad, _, _ = K.reduce_nodes(ps, node_off, nodes, phi, _EMPTY_F, 2.0, S, V)
    if bad < 0:
        b = -1 - bad
        raise ValueError(
            f"density returned an invalid value phi={phi[b]!r} at q = {q[b].tolist()} "
            "(densities must be finite and non-negative)"
        )
