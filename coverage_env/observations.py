"""Local observations: pure, vectorised over all agents at once.

Each agent observes only what it could sense: its own position in Q, its own velocity or
heading, its own (sensed) cell, its Voronoi neighbours and a patch of density samples
around it. Everything is expressed in the agent's frame and normalised by the domain's
diameter ``D``, so all entries lie in [-1, 1] on every domain:

- the *agent frame* is centred at p_i; for dynamics that declare ``rotates_frame`` (the
  unicycle) it is also rotated by -theta_i (x axis = heading), for the others (the
  integrators) it keeps the world's axes;
- relative vectors (cell vertices, neighbours, centroid offset, patch grid) are divided by D.

Flat layout (``observation="flat"``, default): one float32 vector per agent, the blocks of
:data:`OBSERVATION_BLOCKS` that the configuration has, in this order (``Vmax =
max_vertices``, ``Nmax = max_neighbors``, ``k = patch_size``; the table is generated from
the blocks' declarations):

__BLOCKS_TABLE__

Under partial knowledge (``knowledge="sensed"``) no block carries what the agent has not
sensed: the patch shows phi only at the sample points its own knowledge map holds (0
elsewhere, ``density_known`` marks them), and ``mass`` / ``centroid`` are those of the
density its map holds (phi where sensed, 0 elsewhere, by the midpoint rule on the raster):
M_i / (that density's mass over Q), 0 when nothing is known, and C_i = p_i when M_i = 0.
The geometric blocks (own state, cell, neighbours) need no density. The normalisers
(``phi_scale`` of the patch, ``phi_max`` of the maps' density channel) are constants of
the episode's density, the one scalar an observation takes from it.

Index ranges with the defaults (``max_vertices=12, max_neighbors=8, patch_size=5``):

__RANGES_TABLE__

:func:`observation_layout` returns the exact ``slice`` of every block for any configuration,
so learners can cut the flat vector apart; ``observation="dict"`` returns the same blocks as
a ``Dict`` space.

A cell with more than ``Vmax`` vertices keeps ``Vmax`` of them, evenly spaced along its
boundary (a coarser outline; all mask entries 1). More than ``Nmax`` neighbours: the nearest
``Nmax`` are kept. Under limited sensing (radius R_i) the cell is W(p_i, R_i) of eq. (5) and
the neighbours are the sensed ones: agents within R_i whose bisector bounds W(p_i, R_i).

Egocentric maps (``observation="maps"`` or ``"maps_flat"``, ``knowledge="sensed"`` only)
-------------------------------------------------------------------------------------------
Each agent also gets C = 5 maps of K x K cells (``map_size``, 32 by default) over a square
window of side S (``map_window`` in world units; by default 2 R for a communication range R,
CoverageControl's LPAC setting: 256 for R = 128, else four sensor sides) centred on p_i,
channels first (:class:`MapConfig`, names in :data:`MAP_CHANNELS`):

=== =============== ========================================================================
c   channel         value in cell (r, k), in [0, 1] (channels 3 and 4: [-1, 1])
=== =============== ========================================================================
0   ``density``     mean over the cell of phi / phi_max where the agent's knowledge map says
                    it has sensed phi, 0 elsewhere (phi_max: the largest value of the
                    episode's phi on the raster)
1   ``known``       share of the cell the agent has sensed
2   ``boundary``    share of the cell outside Q (off the raster counts as outside)
3   ``neighbors_x`` mean x offset / R, in the agent frame, of the agents within R (the
                    communication range) whose offset falls in the cell; 0 if none (and
                    always 0 without a range)
4   ``neighbors_y`` the same for y
=== =============== ========================================================================

Cell (r, k) covers the agent-frame offsets ``[-S/2 + k S/K, -S/2 + (k+1) S/K)`` in x and the
same with r in y: row 0 is the lowest y (the raster's orientation; flip the row axis for a
north-up image), column 0 the lowest x. The window turns with the unicycle's heading (x axis =
heading); for the integrators it keeps the world's axes. Channels 0-2 are the means of q x q
points per cell, q = ceil((S/K) / h) for raster pixels of side h (``map_resolution``), each
reading the pixel that holds it: a window whose cells are whole raster pixels (S/K a multiple
of h, window corner on a pixel corner) gives the exact pixel averages, and for S/K = h the
knowledge map itself. Neighbours within R but outside the window (S < 2 R) are not drawn.

Forms. ``"maps"``: ``Dict({"maps": Box(5, K, K), "vector": Box(D,)})`` float32, ``vector``
being the flat vector above (``observation="flat"``'s, position first).
``"maps_flat"``: one ``Box(5 K K + D,)``, the maps in (channel, row, column) order, then the
vector; :func:`map_observation_layout` gives the slices (``maps``, then every block of the
table above, shifted by 5 K K), :func:`split_map_observations` cuts it into the ``Dict``'s
arrays. With the defaults on ``lpac`` (K = 32, single integrator, ``patch_size=9``) the flat
form has 5120 + 224 entries. Memory: 5 K^2 float32 per agent (20 KiB at K = 32), so a
vector env of B ``lpac`` envs holds B x 32 x 21 KiB of observations (42 MiB at B = 64).

Where this differs from CoverageControl (``CoverageEnvUtils.get_maps``, the LPAC papers' CNN
inputs: a 256 x 256 local map of the robot's map, resized to 32 x 32 bilinearly with
antialiasing, communication maps x and y, and the obstacle map, 4 channels):

- the ``known`` channel is added: CoverageControl's robot map holds 0 where unsensed, which a
  sensed zero cannot be told from (its four channels in its order are
  ``maps[[0, 3, 4, 2]]``);
- channels 0-2 are box means of q x q samples on this raster (``lpac``: 4-unit pixels, q = 2)
  centred exactly on p_i, not a bilinear resize of a unit-pixel map centred on the rounded
  position;
- ``boundary`` marks the outside of any convex Q (CoverageControl: of its world square);
- agents sharing a cell give the mean of their offsets (CoverageControl sums them, so a cell
  may leave [-1, 1]); the cell index is the same, ``floor(offset K / S + K / 2)``;
- arrays are (row = y, column = x); CoverageControl's first map index is x.
"""

from __future__ import annotations

import functools
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coverage_env._compiled import env_kernels
from coverage_env._typing import F64 as _F
from coverage_env._typing import I64 as _I
from coverage_env.domain import ConvexPolygon
from coverage_env.dynamics import DYNAMICS_MODELS, dynamics_class
from coverage_env.geometry.engine import _FROM_DENSITY, _density_values, density_values

__all__ = [
    "ObservationBlock",
    "OBSERVATION_BLOCKS",
    "register_observation_block",
    "unregister_observation_block",
    "BlockContext",
    "fill_blocks",
    "observation_blocks_table",
    "ObservationConfig",
    "ObservationInputs",
    "observation_layout",
    "observation_size",
    "flat_observation_space",
    "dict_observation_space",
    "build_observations",
    "split_observations",
    "density_scale",
    "patch_offsets",
    "MAP_CHANNELS",
    "MAP_CHANNEL_SPECS",
    "MapChannel",
    "MapContext",
    "register_map_channel",
    "unregister_map_channel",
    "map_channel_bounds",
    "MapConfig",
    "map_observation_layout",
    "map_observation_size",
    "map_observation_space",
    "map_flat_observation_space",
    "split_map_observations",
    "agent_observation_space",
    "build_maps",
]

_EMPTY = np.zeros(0)
_EMPTY2 = np.zeros((0, 2))
_EMPTY_B = np.zeros(0, dtype=np.bool_)


def _int_at_least(name: str, value: object, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class ObservationConfig:
    """What the observation contains.

    Parameters
    ----------
    max_vertices : cell vertices kept (padding/mask beyond the cell's own count), >= 3.
    max_neighbors : neighbours kept, nearest first, >= 0.
    patch_size : k of the k x k density patch (0 turns the patch off).
    patch_extent : half-width of the patch as a fraction of the length scale (the diameter
        by default), in (0, 1].
    include_mass_centroid : append M_i / M_total and the centroid offset (off by default).
    dynamics : a name of :data:`coverage_env.dynamics.DYNAMICS_MODELS`
        (``"single_integrator"``, ``"double_integrator"``, ``"unicycle"`` or a registered
        model); its declarations decide the ``velocity`` block and the frame's rotation.
    length_scale : the length that relative vectors (cell vertices, neighbours, centroid
        offset) and the patch extent are measured in. None (v0): the diameter D of Q; a
        number L > 0 (v1 uses ``3 sqrt(area(Q) / n)``, three typical cell widths): the
        observation then does not change with the size of Q or the team size n. The own
        position is always ``(p - centroid(Q)) / D``.
    density_known : add the ``density_known`` block (k x k, 1 where the agent has sensed the
        patch's sample point, else 0; the patch then holds 0 where it has not): the
        partial-knowledge setting (``knowledge="sensed"``).
    """

    max_vertices: int = 12
    max_neighbors: int = 8
    patch_size: int = 5
    patch_extent: float = 0.15
    include_mass_centroid: bool = False
    dynamics: str = "single_integrator"
    length_scale: float | None = None
    density_known: bool = False
    blocks: tuple[ObservationBlock, ...] = field(default=(), init=False, repr=False)
    """The blocks of :data:`OBSERVATION_BLOCKS` this configuration has, in layout order
    (fixed when the configuration is made)."""
    _slices: dict[str, slice] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _int_at_least("max_vertices", self.max_vertices, 3)
        _int_at_least("max_neighbors", self.max_neighbors, 0)
        _int_at_least("patch_size", self.patch_size, 0)
        e = self.patch_extent
        if not (isinstance(e, (int, float)) and np.isfinite(e) and 0 < e <= 1):
            raise ValueError(f"patch_extent must be a number in (0, 1], got {e!r}")
        if not isinstance(self.include_mass_centroid, (bool, np.bool_)):
            raise ValueError(
                f"include_mass_centroid must be a bool, got {self.include_mass_centroid!r}"
            )
        if not isinstance(self.dynamics, str) or self.dynamics not in DYNAMICS_MODELS:
            raise ValueError(f"unknown dynamics {self.dynamics!r}")
        ls = self.length_scale
        if ls is not None and not (
            isinstance(ls, (int, float, np.floating)) and np.isfinite(ls) and ls > 0
        ):
            raise ValueError(f"length_scale must be None or a positive number, got {ls!r}")
        blocks = tuple(b for b in OBSERVATION_BLOCKS if b.present(self))
        object.__setattr__(self, "blocks", blocks)
        start = 0
        for b in blocks:
            size = b.width(self)
            self._slices[b.name] = slice(start, start + size)
            start += size

    def scale(self, diameter: float) -> float:
        """The length relative vectors are divided by (``length_scale`` or D)."""
        return float(diameter if self.length_scale is None else self.length_scale)

    @property
    def has_velocity(self) -> bool:
        """Whether the layout has the ``velocity`` block (the dynamics observe a motion)."""
        return dynamics_class(self.dynamics).observed_motion is not None

    @property
    def rotates(self) -> bool:
        """Whether the agent frame turns with the heading (the dynamics' rotates_frame)."""
        return dynamics_class(self.dynamics).rotates_frame


# ---------------------------------------------------------------------- blocks
class ObservationBlock:
    """One block of the flat observation vector: its declaration and how it is filled.

    A new block is one subclass (its class attributes, :meth:`shape`, :meth:`present` and
    :meth:`fill`) whose instance is given to :func:`register_observation_block`; the flat
    layout, the ``flat``/``dict``/``maps`` spaces, :func:`split_observations` and the docs
    table follow from it. Registered blocks come after the built-in ones, so the offsets of
    the built-in blocks never move.

    Attributes
    ----------
    name : the block's key in the layout and in ``observation="dict"``.
    low, high : the bounds of every entry (the spaces'; :meth:`fill`'s values are clipped
        to them).
    width_doc : the width as the docs table writes it (``"2 Vmax"``).
    doc : one paragraph for the docs table.
    kernel_slot : the column of the compiled pass's layout array that writes this block
        (the built-in blocks; see ``coverage_env._env_kernels.fill_observations``), or
        None: :meth:`fill` writes it after the compiled pass.
    dims : the shape (:meth:`shape`): numbers, or names of :class:`ObservationConfig`
        fields (``("max_vertices", 2)``).
    when : names of :class:`ObservationConfig` attributes that must all be true (non-zero)
        for the block to be present (:meth:`present`; none: always).
    """

    name: ClassVar[str] = ""
    low: ClassVar[float] = -1.0
    high: ClassVar[float] = 1.0
    width_doc: ClassVar[str] = ""
    doc: ClassVar[str] = ""
    kernel_slot: ClassVar[int | None] = None
    dims: ClassVar[tuple[int | str, ...]] = ()
    when: ClassVar[tuple[str, ...]] = ()

    def present(self, cfg: ObservationConfig) -> bool:
        """Whether a configuration has this block: every attribute of ``when`` is true."""
        return all(getattr(cfg, w) for w in self.when)

    def shape(self, cfg: ObservationConfig) -> tuple[int, ...]:
        """The block's shape in ``observation="dict"`` (its width is the product), from
        ``dims``."""
        if not self.dims:
            raise NotImplementedError(f"observation block {self.name!r} declares no dims")
        return tuple(int(getattr(cfg, d)) if isinstance(d, str) else int(d) for d in self.dims)

    def width(self, cfg: ObservationConfig) -> int:
        """The block's length in the flat vector."""
        return int(np.prod(self.shape(cfg), dtype=np.int64))

    def fill(self, out: NDArray[np.float32], ctx: BlockContext) -> None:
        """Write the block of all m agents into ``out`` (m, width), a view of the flat
        observations (blocks with a ``kernel_slot`` are written by the compiled pass)."""
        raise NotImplementedError(f"observation block {self.name!r} has no fill")

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

    # a block is its class: copies and unpickled configurations compare equal
    def __eq__(self, other: object) -> bool:
        return type(other) is type(self)

    def __hash__(self) -> int:
        return hash(type(self))

    def __deepcopy__(self, memo: dict[int, Any]) -> ObservationBlock:
        return self


class _Position(ObservationBlock):
    name, width_doc, kernel_slot, dims = "position", "2", 0, (2,)
    doc = "(p_i - centroid(Q)) / D, world frame"


class _Velocity(ObservationBlock):
    name, width_doc, kernel_slot, dims, when = "velocity", "2", 1, (2,), ("has_velocity",)
    doc = (
        "the dynamics' observed motion: v_i / v_max in the agent frame (observed_motion "
        '"velocity": double integrator) or (cos theta_i, sin theta_i) ("heading": '
        "unicycle); absent when it is None (single integrator)"
    )


class _Cell(ObservationBlock):
    name, width_doc, kernel_slot, dims = "cell", "2 Vmax", 2, ("max_vertices", 2)
    doc = "cell vertices (x0, y0, x1, y1, ...) CCW, relative to p_i / D"


class _CellMask(ObservationBlock):
    name, width_doc, kernel_slot, dims, low = "cell_mask", "Vmax", 3, ("max_vertices",), 0.0
    doc = "1 for a real vertex, 0 for padding"


class _Neighbors(ObservationBlock):
    name, width_doc, kernel_slot, dims = "neighbors", "2 Nmax", 4, ("max_neighbors", 2)
    doc = "Voronoi neighbours p_j - p_i, nearest first, / D"


class _NeighborMask(ObservationBlock):
    name, width_doc, kernel_slot, low = "neighbor_mask", "Nmax", 5, 0.0
    dims = ("max_neighbors",)
    doc = "1 for a real neighbour, 0 for padding"


class _DensityPatch(ObservationBlock):
    name, width_doc, kernel_slot, when = "density_patch", "k k", 6, ("patch_size",)
    dims = ("patch_size", "patch_size")
    doc = (
        "phi / phi_scale on a k x k grid of half-width ``patch_extent * D`` around p_i "
        "(agent frame, row-major, y outer, x inner), clipped to [0, 1]; -1 outside Q"
    )


class _DensityKnown(ObservationBlock):
    name, width_doc, low = "density_known", "k k", 0.0
    dims, when = ("patch_size", "patch_size"), ("patch_size", "density_known")
    doc = (
        "partial knowledge (``knowledge='sensed'``): 1 where the agent has sensed the "
        "patch's sample point, else 0 (0 here; the env's knowledge pass writes it)"
    )

    def fill(self, out: NDArray[np.float32], ctx: BlockContext) -> None:
        out[...] = 0.0


class _Mass(ObservationBlock):
    name, width_doc, kernel_slot, low = "mass", "1", 7, 0.0
    dims, when = (1,), ("include_mass_centroid",)
    doc = "optional (``include_mass_centroid``): M_i / M_total"


class _Centroid(ObservationBlock):
    name, width_doc, kernel_slot = "centroid", "2", 8
    dims, when = (2,), ("include_mass_centroid",)
    doc = "optional: (C_i - p_i) / D in the agent frame"


OBSERVATION_BLOCKS: list[ObservationBlock] = [
    _Position(), _Velocity(), _Cell(), _CellMask(), _Neighbors(), _NeighborMask(),
    _DensityPatch(), _DensityKnown(), _Mass(), _Centroid(),
]  # fmt: skip
"""Every observation block in layout order (:func:`register_observation_block` appends)."""

_KERNEL_SLOTS = 9  # columns of the compiled pass's layout array before Vmax, Nmax, k^2


def register_observation_block(block: ObservationBlock) -> ObservationBlock:
    """Append ``block`` to :data:`OBSERVATION_BLOCKS` (configurations made from then on
    have it where its :meth:`~ObservationBlock.present` says so). Returns ``block``.
    ValueError for a block that is not an :class:`ObservationBlock`, has no name, a name
    already taken, bounds with ``low > high``, or a ``kernel_slot`` (the compiled pass
    writes the built-in blocks only)."""
    if not isinstance(block, ObservationBlock):
        raise ValueError(f"block must be an ObservationBlock instance, got {block!r}")
    name = block.name
    if not isinstance(name, str) or not name:
        raise ValueError(f"observation block {block!r} needs a name, got {name!r}")
    if name in {b.name for b in OBSERVATION_BLOCKS} or name in ("maps", "vector"):
        raise ValueError(f"observation block name {name!r} is taken")
    _check_bounds(f"observation block {name!r}", block.low, block.high)
    if block.kernel_slot is not None:
        raise ValueError(f"block {name!r}: kernel_slot must be None (fill writes it)")
    OBSERVATION_BLOCKS.append(block)
    return block


def unregister_observation_block(name: str) -> ObservationBlock:
    """Remove the registered block ``name`` (not a built-in one) and return it."""
    return _remove(OBSERVATION_BLOCKS, name, _N_BUILTIN, "observation block")


def _check_bounds(what: str, low: float, high: float) -> None:
    if not (np.isfinite(low) and np.isfinite(high) and low <= high):
        raise ValueError(f"{what}: bounds must be finite with low <= high, got {low!r}, {high!r}")


def _remove(registry: list[Any], name: str, builtin: int, what: str) -> Any:
    """Remove the entry ``name`` of ``registry`` (ValueError for the first ``builtin``)."""
    for i, item in enumerate(registry):
        if item.name == name:
            if i < builtin:
                raise ValueError(f"{name!r} is a built-in {what}")
            return registry.pop(i)
    raise ValueError(f"no {what} named {name!r}")


_N_BUILTIN = len(OBSERVATION_BLOCKS)


@dataclass(frozen=True, eq=False)
class BlockContext:
    """What :meth:`ObservationBlock.fill` reads: the inputs of the m agents, the
    configuration and the episode's constants."""

    inputs: ObservationInputs
    config: ObservationConfig
    domain: ConvexPolygon
    density: Any
    max_speed: float = 1.0
    phi_scale: float = 1.0

    @property
    def scale(self) -> float:
        """The length relative vectors are divided by (``config.scale(D)``)."""
        return self.config.scale(self.domain.diameter)

    def to_agent_frame(self, vectors: _F) -> _F:
        """World vectors (m, ..., 2) of the m agents in their agent frames (turned by
        -theta_i when the dynamics rotate the frame)."""
        v = np.asarray(vectors, dtype=np.float64)
        if not self.config.rotates:
            return v
        h = self.inputs.headings.reshape((-1,) + (1,) * (v.ndim - 2))
        c, s = np.cos(h), np.sin(h)
        x, y = v[..., 0], v[..., 1]
        return np.stack([c * x + s * y, c * y - s * x], axis=-1)


def observation_layout(cfg: ObservationConfig) -> dict[str, slice]:
    """Block name -> slice of the flat observation vector (see the module docstring)."""
    return dict(cfg._slices)


@functools.lru_cache(maxsize=64)
def observation_size(cfg: ObservationConfig) -> int:
    """Length of the flat observation vector."""
    return sum(b.width(cfg) for b in cfg.blocks)


def flat_observation_space(cfg: ObservationConfig) -> spaces.Box:
    """``Box`` of shape (observation_size,), float32, with per-entry bounds."""
    low = np.empty(observation_size(cfg), dtype=np.float32)
    high = np.empty_like(low)
    for b, sl in zip(cfg.blocks, observation_layout(cfg).values()):
        low[sl], high[sl] = b.low, b.high
    return spaces.Box(low=low, high=high, dtype=np.float32)


def dict_observation_space(cfg: ObservationConfig) -> spaces.Dict:
    """``Dict`` of the blocks, each of its :meth:`ObservationBlock.shape` (pair blocks
    (m, 2), the patch blocks (k, k))."""
    d: dict[str, spaces.Space] = {
        b.name: spaces.Box(b.low, b.high, shape=b.shape(cfg), dtype=np.float32) for b in cfg.blocks
    }
    return spaces.Dict(d)


def split_observations(flat: NDArray[np.float32], cfg: ObservationConfig) -> dict[str, NDArray]:
    """Cut flat observations (..., size) into the blocks of :func:`dict_observation_space`."""
    out = {}
    lead = flat.shape[:-1]
    for b, sl in zip(cfg.blocks, observation_layout(cfg).values()):
        block = flat[..., sl]
        shape = b.shape(cfg)
        out[b.name] = block.reshape(*lead, *shape) if len(shape) > 1 else block
    return out


def observation_blocks_table(cfg: ObservationConfig | None = None, style: str = "rst") -> str:
    """The table of the blocks (name, width, content): of ``cfg``, or of every block of
    :data:`OBSERVATION_BLOCKS` (None). ``style``: ``"rst"`` or ``"markdown"``."""
    blocks = OBSERVATION_BLOCKS if cfg is None else cfg.blocks
    rows = [(f"``{b.name}``", b.width_doc, " ".join(b.doc.split())) for b in blocks]
    if style == "markdown":
        lines = ["| block | width | content |", "| --- | --- | --- |"]
        lines += [f"| {n.replace('``', '`')} | {w} | {d.replace('``', '`')} |" for n, w, d in rows]
        return "\n".join(lines)
    if style != "rst":
        raise ValueError(f"style must be 'rst' or 'markdown', got {style!r}")
    w0 = max(18, *(len(r[0]) for r in rows))
    w1 = max(12, *(len(r[1]) for r in rows))
    rule = f"{'=' * w0} {'=' * w1} {'=' * 59}"
    out = [rule, f"{'block':<{w0}} {'length':<{w1}} content", rule]
    for n, w, d in rows:
        wrapped = textwrap.wrap(d, 59) or [""]
        out.append(f"{n:<{w0}} {w:<{w1}} {wrapped[0]}")
        out += [f"{'':<{w0}} {'':<{w1}} {line}" for line in wrapped[1:]]
    out.append(rule)
    return "\n".join(out)


def _ranges_table() -> str:
    """Index ranges of the defaults (with ``mass``/``centroid``) for the single integrator
    and for the models with a ``velocity`` block."""
    cols = [("single integrator", "single_integrator")]
    cols.append(("double integrator / unicycle", "double_integrator"))
    lays = [
        observation_layout(ObservationConfig(include_mass_centroid=True, dynamics=d))
        for _, d in cols
    ]
    names = [b.name for b in OBSERVATION_BLOCKS if any(b.name in lay for lay in lays)]
    optional = {b.name for b in OBSERVATION_BLOCKS if not b.present(ObservationConfig())}
    optional -= {"velocity"}

    def cell(lay: dict[str, slice], name: str) -> str:
        if name not in lay:
            return "--"
        sl = lay[name]
        return f"{sl.start}:{sl.stop}" + (" (optional)" if name in optional else "")

    w = [18, 19, 29]
    rule = " ".join("=" * k for k in w)
    out = [rule, f"{'block':<{w[0]}} {cols[0][0]:<{w[1]}} {cols[1][0]}", rule]
    for n in names:
        out.append(f"{'``' + n + '``':<{w[0]}} {cell(lays[0], n):<{w[1]}} {cell(lays[1], n)}")
    out.append(rule)
    return "\n".join(out)


def patch_offsets(cfg: ObservationConfig, diameter: float) -> _F:
    """The (k*k, 2) grid offsets of the density patch in the agent frame (row-major,
    y outer, x inner)."""
    k = cfg.patch_size
    if k == 0:
        return np.zeros((0, 2))
    h = cfg.patch_extent * cfg.scale(diameter)
    g = np.linspace(-h, h, k) if k > 1 else np.zeros(1)
    gx, gy = np.meshgrid(g, g)  # (k, k): row = y
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def density_scale(density, domain: ConvexPolygon, t: float = 0.0, grid: int = 64) -> float:
    """A normaliser for density samples: the largest value of phi on a grid x grid raster
    of Q's bounding box at time t (points inside Q), or 1 if that is zero."""
    xmin, ymin, xmax, ymax = domain.bounds
    gx, gy = np.meshgrid(np.linspace(xmin, xmax, grid), np.linspace(ymin, ymax, grid))
    q = np.stack([gx.ravel(), gy.ravel()], axis=1)
    q = np.concatenate([q[domain.contains(q)], domain.vertices, domain.centroid[None]])
    from coverage_env.geometry.engine import _call_density

    m = float(np.max(_call_density(density, q, t)))
    return m if np.isfinite(m) and m > 0 else 1.0


@dataclass(frozen=True, eq=False)
class ObservationInputs:
    """Everything :func:`build_observations` reads (one env, m live agents).

    Attributes
    ----------
    positions : (m, 2); velocities : (m, 2); headings : (m,).
    cell_vertices : (V, 2) flat cell vertices; cell_offsets : (m + 1,).
    neighbor_index : (E,) neighbour indices into the m agents, nearest first;
    neighbor_offsets : (m + 1,).
    sensing_radii : (m,) or None; neighbours farther than R_i are dropped.
    mass : (m,) or None; centroid : (m, 2) or None (only with include_mass_centroid).
    total_mass : M_total for the mass normalisation.
    t : time for the density patch.
    """

    positions: _F
    velocities: _F
    headings: _F
    cell_vertices: _F
    cell_offsets: _I
    neighbor_index: _I
    neighbor_offsets: _I
    sensing_radii: _F | None = None
    mass: _F | None = None
    centroid: _F | None = None
    total_mass: float = 1.0
    t: float = 0.0


_kernels = env_kernels  # compiled on first use


@functools.lru_cache(maxsize=64)
def _layout_array(cfg: ObservationConfig) -> _I:
    """The compiled pass's layout: the start column of the block of each kernel slot (-1
    when absent), then Vmax, Nmax, k^2."""
    a = [-1] * _KERNEL_SLOTS
    for b, sl in zip(cfg.blocks, observation_layout(cfg).values()):
        if b.kernel_slot is not None:
            a[b.kernel_slot] = sl.start
    return np.array(a + [cfg.max_vertices, cfg.max_neighbors, cfg.patch_size**2], dtype=np.int64)


def _filled_blocks(cfg: ObservationConfig) -> tuple[tuple[ObservationBlock, slice], ...]:
    """The blocks :meth:`ObservationBlock.fill` writes (no kernel slot), with their slices."""
    lay = observation_layout(cfg).values()
    return tuple((b, sl) for b, sl in zip(cfg.blocks, lay) if b.kernel_slot is None)


def fill_blocks(
    out: NDArray[np.float32],
    inp: ObservationInputs,
    cfg: ObservationConfig,
    domain: ConvexPolygon,
    density: Any,
    *,
    max_speed: float = 1.0,
    phi_scale: float = 1.0,
) -> None:
    """Write the blocks without a kernel slot (their :meth:`ObservationBlock.fill`, clipped
    to their bounds) into the flat observations ``out`` (m, observation_size(cfg))."""
    fills = _kernel_constants(cfg)[7]
    if fills:
        _fill(out, fills, BlockContext(inp, cfg, domain, density, max_speed, phi_scale))


def _fill(
    out: NDArray[np.float32],
    fills: tuple[tuple[ObservationBlock, slice], ...],
    ctx: BlockContext,
) -> None:
    for b, sl in fills:
        view = out[:, sl]
        b.fill(view, ctx)
        np.clip(view, b.low, b.high, out=view)


@functools.lru_cache(maxsize=64)
def _flags(cfg: ObservationConfig, use_radii: bool) -> _I:
    return np.array(
        [cfg.has_velocity, cfg.rotates, use_radii, cfg.include_mass_centroid], dtype=np.int64
    )


def build_observations(
    inp: ObservationInputs,
    cfg: ObservationConfig,
    domain: ConvexPolygon,
    density,
    *,
    max_speed: float = 1.0,
    phi_scale: float = 1.0,
    offsets_grid: _F | None = None,
) -> NDArray[np.float32]:
    """Flat observations (m, observation_size(cfg)) float32 of all m agents at once.

    ``offsets_grid`` is :func:`patch_offsets` (pass it to avoid recomputing it each step);
    ``density`` is evaluated once on all m k^2 patch points; everything else runs in one
    compiled pass.
    """
    f64, i64 = np.float64, np.int64
    return _build_from_arrays(
        cfg,
        domain,
        density,
        np.ascontiguousarray(inp.positions, dtype=f64),
        np.ascontiguousarray(inp.velocities, dtype=f64),
        inp.headings,
        np.ascontiguousarray(inp.cell_vertices, dtype=f64),
        np.ascontiguousarray(inp.cell_offsets, dtype=i64),
        np.ascontiguousarray(inp.neighbor_index, dtype=i64),
        np.ascontiguousarray(inp.neighbor_offsets, dtype=i64),
        None if inp.sensing_radii is None else np.asarray(inp.sensing_radii, dtype=f64),
        None if inp.mass is None else np.asarray(inp.mass, dtype=f64),
        None if inp.centroid is None else np.asarray(inp.centroid, dtype=f64),
        float(inp.total_mass),
        inp.t,
        max_speed,
        phi_scale,
        offsets_grid,
    )


def _kernel_constants(cfg: ObservationConfig) -> tuple:
    # per-config constants, cached on the (frozen) config: hashing it per step costs more
    const = cfg.__dict__.get("_kernel_constants")
    if const is None:
        const = (
            observation_size(cfg),
            _layout_array(cfg),
            _flags(cfg, False),
            _flags(cfg, True),
            cfg.rotates,
            cfg.patch_size * cfg.patch_size,
            cfg.include_mass_centroid,
            _filled_blocks(cfg),
        )
        object.__setattr__(cfg, "_kernel_constants", const)
    return const


def _build_from_arrays(
    cfg: ObservationConfig,
    domain: ConvexPolygon,
    density,
    positions: _F,
    velocities: _F,
    headings: _F,
    cell_vertices: _F,
    cell_offsets: _I,
    neighbor_index: _I,
    neighbor_offsets: _I,
    sensing_radii: _F | None,
    mass: _F | None,
    centroid: _F | None,
    total_mass: float,
    t: float,
    max_speed: float,
    phi_scale: float,
    offsets_grid: _F | None,
    form: Any = _FROM_DENSITY,
) -> NDArray[np.float32]:
    """:func:`build_observations` over plain arrays (the fields of
    :class:`ObservationInputs`, in order), without converting them: float64 and int64
    ndarrays as :class:`~coverage_env.geometry.types.Partition` holds them. The env's step
    calls this directly (building the inputs record and converting costs more than the
    compiled passes at small m)."""
    k = _kernels()
    size, layout, flags_exact, flags_sensed, rotates, kk, inc_mc, fills = _kernel_constants(cfg)
    if inc_mc and (mass is None or centroid is None):
        raise ValueError("include_mass_centroid needs mass and centroid inputs")
    m = positions.shape[0]
    out = np.empty((m, size), dtype=np.float32)
    if rotates:
        cos, sin = np.cos(headings), np.sin(headings)
    else:
        cos = sin = _EMPTY
    if kk > 0:
        g = patch_offsets(cfg, domain.diameter) if offsets_grid is None else offsets_grid
        q = np.empty((m * kk, 2))
        inside = np.empty(m * kk, dtype=np.bool_)
        tol = 1e-12 * max(1.0, domain.diameter)
        nrm, off = domain.edge_normals, domain.edge_offsets
        k.patch_points(positions, cos, sin, rotates, g, nrm, off, tol, q, inside)
        # the compiled form of built-in densities (``form``: the caller's, when it holds it)
        vals = (
            density_values(density, q, t)
            if form is _FROM_DENSITY
            else _density_values(density, q, t, form)
        )
    else:
        vals, inside = _EMPTY, _EMPTY_B
    k.fill_observations(
        out,
        layout,
        positions,
        velocities,
        cos,
        sin,
        flags_exact if sensing_radii is None else flags_sensed,
        cell_vertices,
        cell_offsets,
        neighbor_index,
        neighbor_offsets,
        _EMPTY if sensing_radii is None else sensing_radii,
        _EMPTY if mass is None else mass,
        _EMPTY2 if centroid is None else centroid,
        vals,
        inside,
        domain.centroid,
        1.0 / domain.diameter,
        1.0 / cfg.scale(domain.diameter),
        1.0 / max_speed,
        1.0 / phi_scale,
        total_mass,
    )
    if fills:
        inp = ObservationInputs(
            positions, velocities, headings, cell_vertices, cell_offsets, neighbor_index,
            neighbor_offsets, sensing_radii, mass, centroid, total_mass, t,
        )  # fmt: skip
        _fill(out, fills, BlockContext(inp, cfg, domain, density, max_speed, phi_scale))
    return out


# ---------------------------------------------------------------------- egocentric maps
@dataclass(frozen=True)
class MapChannel:
    """One channel of the egocentric maps: its name, bounds and docs line. The compiled
    pass ``egocentric_maps`` writes the built-in channels; a registered channel
    (:func:`register_map_channel`) has a ``fill(out, ctx)`` that writes ``out`` (Bs, m, K, K)
    float32 of all agents from a :class:`MapContext` (values clipped to the bounds)."""

    name: str
    low: float
    high: float
    doc: str
    fill: Callable[[NDArray[np.float32], MapContext], None] | None = None


MAP_CHANNEL_SPECS: list[MapChannel] = [
    MapChannel("density", 0.0, 1.0, "sensed phi / phi_max, cell mean (0 where unsensed)"),
    MapChannel("known", 0.0, 1.0, "share of the cell the agent has sensed"),
    MapChannel("boundary", 0.0, 1.0, "share of the cell outside Q"),
    MapChannel("neighbors_x", -1.0, 1.0, "mean x offset / R of the agents within R"),
    MapChannel("neighbors_y", -1.0, 1.0, "mean y offset / R of the agents within R"),
]
"""The egocentric maps' channels, in order (see :class:`MapConfig`;
:func:`register_map_channel` appends)."""

MAP_CHANNELS = tuple(c.name for c in MAP_CHANNEL_SPECS)
"""Channel names of the built-in egocentric maps, in order (see :class:`MapConfig`)."""

_N_KERNEL_CHANNELS = len(MAP_CHANNEL_SPECS)  # the channels the compiled pass writes


def register_map_channel(channel: MapChannel) -> MapChannel:
    """Append ``channel`` (with a ``fill``) to :data:`MAP_CHANNEL_SPECS`: maps configured
    from then on have it after the built-in channels. ValueError for a taken name, bounds
    with ``low > high`` or no ``fill``."""
    if not isinstance(channel, MapChannel):
        raise ValueError(f"channel must be a MapChannel, got {channel!r}")
    if not channel.name or channel.name in {c.name for c in MAP_CHANNEL_SPECS}:
        raise ValueError(f"map channel name {channel.name!r} is empty or taken")
    _check_bounds(f"map channel {channel.name!r}", channel.low, channel.high)
    if channel.fill is None:
        raise ValueError(f"map channel {channel.name!r} needs a fill")
    MAP_CHANNEL_SPECS.append(channel)
    return channel


def unregister_map_channel(name: str) -> MapChannel:
    """Remove the registered map channel ``name`` (not a built-in one) and return it."""
    return _remove(MAP_CHANNEL_SPECS, name, _N_KERNEL_CHANNELS, "map channel")


def map_channel_bounds(
    maps: MapConfig | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(C,) lower and upper bounds of the channels of ``maps`` (None: the built-in ones)."""
    specs = MAP_CHANNEL_SPECS[:_N_KERNEL_CHANNELS] if maps is None else maps.channel_specs
    low = np.array([c.low for c in specs], dtype=np.float32)
    high = np.array([c.high for c in specs], dtype=np.float32)
    return low, high


MAX_MAP_SIZE = 256


@dataclass(frozen=True)
class MapConfig:
    """The egocentric local maps of the partial-knowledge setting (``observation="maps"``
    or ``"maps_flat"``; layout in the module docstring).

    Parameters
    ----------
    size : K, the maps' side in cells (an integer in [2, ``MAX_MAP_SIZE``]).
    window : S, the side of the square window in world units, centred on the agent.
    communication_range : R, neighbours within it are drawn in the neighbour channels
        (None: none are); their offsets are divided by R.
    rotates : the window turns with the agent's heading (the unicycle), else it keeps the
        world's axes.
    """

    size: int = 32
    window: float = 256.0
    communication_range: float | None = None
    rotates: bool = False
    channel_specs: tuple[MapChannel, ...] = field(default=(), init=False, repr=False)
    """The channels of :data:`MAP_CHANNEL_SPECS` when the configuration was made."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "channel_specs", tuple(MAP_CHANNEL_SPECS))
        k = self.size
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise ValueError(f"map_size must be an integer in [2, {MAX_MAP_SIZE}], got {k!r}")
        if not 2 <= k <= MAX_MAP_SIZE:
            raise ValueError(f"map_size must be an integer in [2, {MAX_MAP_SIZE}], got {k!r}")
        w = self.window
        if (
            isinstance(w, bool)
            or not isinstance(w, (int, float, np.number))
            or not (np.isfinite(w) and w > 0)
        ):
            raise ValueError(f"map_window must be a finite positive number, got {w!r}")
        r = self.communication_range
        if r is not None and not (np.isfinite(r) and r > 0):
            raise ValueError(f"communication_range must be positive, got {r!r}")

    @property
    def channels(self) -> int:
        return len(self.channel_specs)

    @property
    def channel_names(self) -> tuple[str, ...]:
        """The channels' names, in order."""
        return tuple(c.name for c in self.channel_specs)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, K, K) of one agent's maps."""
        return (self.channels, int(self.size), int(self.size))

    @property
    def flat_size(self) -> int:
        """C K K, the length of the maps in the flat form."""
        return self.channels * int(self.size) ** 2

    @property
    def cell(self) -> float:
        """Side S / K of one map cell in world units."""
        return float(self.window) / int(self.size)

    def subsamples(self, pixel: float) -> int:
        """q: each map cell averages q x q points, q = ceil(cell / pixel) (one point per
        raster pixel or more)."""
        return max(1, int(np.ceil(self.cell / pixel - 1e-9)))


def map_observation_layout(cfg: ObservationConfig, maps: MapConfig) -> dict[str, slice]:
    """Block name -> slice of the flat form of ``observation="maps_flat"``: ``maps``
    (C K K, channels first, then rows, then columns) followed by every block of
    :func:`observation_layout`, shifted by C K K."""
    off = maps.flat_size
    out = {"maps": slice(0, off)}
    for name, sl in observation_layout(cfg).items():
        out[name] = slice(sl.start + off, sl.stop + off)
    return out


def map_observation_size(cfg: ObservationConfig, maps: MapConfig) -> int:
    """Length of the flat form of ``observation="maps_flat"``."""
    return maps.flat_size + observation_size(cfg)


def _map_bounds(maps: MapConfig) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    C, K, _ = maps.shape
    lo, hi = map_channel_bounds(maps)
    low = np.broadcast_to(lo[:, None, None], (C, K, K)).copy()
    return low, np.broadcast_to(hi[:, None, None], (C, K, K)).copy()


def map_observation_space(cfg: ObservationConfig, maps: MapConfig) -> spaces.Dict:
    """``Dict({"maps": Box(C, K, K), "vector": Box(D,)})`` float32 of ``observation="maps"``
    (``vector`` is :func:`flat_observation_space`)."""
    low, high = _map_bounds(maps)
    return spaces.Dict(
        {
            "maps": spaces.Box(low, high, dtype=np.float32),
            "vector": flat_observation_space(cfg),
        }
    )


def map_flat_observation_space(cfg: ObservationConfig, maps: MapConfig) -> spaces.Box:
    """``Box(C K K + D,)`` float32 of ``observation="maps_flat"`` (maps, then vector)."""
    low, high = _map_bounds(maps)
    vec = flat_observation_space(cfg)
    return spaces.Box(
        np.concatenate([low.ravel(), vec.low]),
        np.concatenate([high.ravel(), vec.high]),
        dtype=np.float32,
    )


def agent_observation_space(
    mode: str, cfg: ObservationConfig, maps: MapConfig | None = None
) -> spaces.Space:
    """One agent's observation space (a new object) for the env's ``observation`` mode:
    ``"flat"``, ``"dict"``, ``"maps"`` or ``"maps_flat"`` (the last two need ``maps``)."""
    if mode == "flat":
        return flat_observation_space(cfg)
    if mode == "dict":
        return dict_observation_space(cfg)
    if maps is None or mode not in ("maps", "maps_flat"):
        raise ValueError(f"observation mode {mode!r} needs a MapConfig (maps) or is unknown")
    if mode == "maps":
        return map_observation_space(cfg, maps)
    return map_flat_observation_space(cfg, maps)


def split_map_observations(
    flat: NDArray[np.float32], cfg: ObservationConfig, maps: MapConfig
) -> dict[str, NDArray[np.float32]]:
    """Cut flat ``maps_flat`` observations (..., C K K + D) into the blocks of
    :func:`map_observation_space`: ``maps`` (..., C, K, K) and ``vector`` (..., D)
    (views; :func:`split_observations` cuts ``vector`` further)."""
    n = maps.flat_size
    lead = flat.shape[:-1]
    return {"maps": flat[..., :n].reshape(*lead, *maps.shape), "vector": flat[..., n:]}


@dataclass(frozen=True, eq=False)
class MapContext:
    """What a registered map channel's ``fill`` reads (the arguments of
    :func:`build_maps`): ``positions`` (Bs, m, 2), ``headings`` (Bs, m), ``known`` (B, m, H,
    W), ``phi`` (B, H, W), ``inside`` (H, W), the raster's ``origin`` and ``pixel``,
    ``inv_scale`` (B,) and ``envs`` (Bs,), the env of each row."""

    maps: MapConfig
    positions: _F
    headings: _F
    known: NDArray[np.bool_]
    phi: _F
    inside: NDArray[np.bool_]
    origin: _F
    pixel: float
    inv_scale: _F
    envs: _I

    def cell_offsets(self) -> _F:
        """(K, K, 2) agent-frame offsets of the map cells' centres: cell (r, k) at
        ``(-S/2 + (k + 1/2) S/K, -S/2 + (r + 1/2) S/K)``."""
        K, S = int(self.maps.size), float(self.maps.window)
        g = -S / 2 + (np.arange(K) + 0.5) * (S / K)
        gx, gy = np.meshgrid(g, g)  # row = y
        return np.stack([gx, gy], axis=-1)

    def cell_centres(self) -> _F:
        """(Bs, m, K, K, 2) world coordinates of every agent's map cell centres (the window
        turned by the heading when ``maps.rotates``)."""
        off = self.cell_offsets()[None, None]
        p = np.asarray(self.positions, dtype=np.float64)[:, :, None, None, :]
        if not self.maps.rotates:
            return p + off
        h = np.asarray(self.headings, dtype=np.float64)[:, :, None, None]
        c, s = np.cos(h), np.sin(h)
        x, y = off[..., 0], off[..., 1]
        return p + np.stack([c * x - s * y, s * x + c * y], axis=-1)


def build_maps(
    out: NDArray[np.float32],
    maps: MapConfig,
    positions: _F,
    headings: _F,
    known: NDArray[np.bool_],
    phi: _F,
    inside: NDArray[np.bool_],
    origin: _F,
    pixel: float,
    inv_scale: _F,
    envs: _I,
) -> None:
    """Write the egocentric maps of all agents of Bs envs into ``out[..., :C K K]``.

    All agents are done in one compiled pass; each map cell averages q x q points of the
    window (:meth:`MapConfig.subsamples`), so a window whose cells are raster pixels
    reproduces the raster exactly.

    Parameters
    ----------
    out : (Bs, m, >= C K K) float32, written in place (the maps block of the flat form).
    maps : the maps' constants.
    positions : (Bs, m, 2) the agents' positions.
    headings : (Bs, m) their headings (read when ``maps.rotates``).
    known : (B, m, H, W) bool knowledge maps.
    phi : (B, H, W) phi at the pixel centres.
    inside : (H, W) whether a pixel centre lies in Q.
    origin : (2,) the raster's lower-left corner
        (:class:`~coverage_env.knowledge.Raster`).
    pixel : the side of a raster pixel.
    inv_scale : (B,) 1 / the largest value of phi on the raster (the density normaliser).
    envs : (Bs,) which of the B envs each row of ``positions`` is.
    """
    if out.shape[0] == 0 or out.shape[1] == 0:
        return
    if maps.rotates:
        cos, sin = np.cos(headings), np.sin(headings)
    else:
        cos = sin = np.zeros(positions.shape[:2])
    r = maps.communication_range
    _kernels().egocentric_maps(
        np.ascontiguousarray(positions, dtype=np.float64),
        cos,
        sin,
        bool(maps.rotates),
        np.asarray(envs, dtype=np.int64),
        known,
        phi,
        inside,
        float(origin[0]),
        float(origin[1]),
        float(pixel),
        np.asarray(inv_scale, dtype=np.float64),
        float(maps.window),
        int(maps.size),
        maps.subsamples(pixel),
        -1.0 if r is None else float(r),
        out,
    )
    if maps.channels > _N_KERNEL_CHANNELS:
        ctx = MapContext(
            maps, positions, headings, known, phi, inside, origin, pixel, inv_scale, envs
        )
        K = int(maps.size)
        KK = K * K
        for c in range(_N_KERNEL_CHANNELS, maps.channels):
            ch = maps.channel_specs[c]
            assert ch.fill is not None  # register_map_channel checks it
            block = np.zeros((out.shape[0], out.shape[1], K, K), dtype=np.float32)
            ch.fill(block, ctx)
            np.clip(block, ch.low, ch.high, out=block)
            out[..., c * KK : (c + 1) * KK] = block.reshape(out.shape[0], out.shape[1], KK)


if __doc__:  # the tables of the module docstring, from the blocks' declarations
    __doc__ = __doc__.replace("__BLOCKS_TABLE__", observation_blocks_table()).replace(
        "__RANGES_TABLE__", _ranges_table()
    )
