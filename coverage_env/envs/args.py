"""The env's keyword arguments, declared once.

:class:`EnvArgs` is a frozen dataclass of the task's arguments (name, type, default and a
one-line meaning each, the meaning in the field's metadata) and :class:`RenderArgs` of the
three rendering arguments of the parallel env. From them:

- :func:`resolve` merges a call's arguments with its scenario's defaults, in one place:
  the field defaults, then the scenario's ``defaults``, then the explicit values of the
  call (``None`` for an argument whose default is None means "the scenario's value", so it
  does not override); an unknown name, in a call or in a scenario's defaults, is an
  :class:`UnknownArgumentError` (a ``ValueError``) that names it and suggests a close match;
- :func:`~coverage_env.envs.spec.make_task` validates the resolved arguments;
- :func:`signature` gives the front-ends (the parallel env, its entry points, the vector
  env, the centralized twin) their keyword signature for ``inspect.signature``, ``help``
  and the docs, so that the front-ends take ``**kwargs`` and check the names here;
- :func:`argument_table` writes the table of the env's module docstring (:func:`write_table`
  puts it there; a test checks that the docstring holds it).
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import textwrap
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from coverage_env.densities import Density
    from coverage_env.domain import ConvexPolygon
    from coverage_env.envs.core import Start
    from coverage_env.rewards import Reward

__all__ = [
    "EnvArgs",
    "RenderArgs",
    "UnknownArgumentError",
    "ARG_NAMES",
    "RENDER_NAMES",
    "argument_table",
    "check_names",
    "resolve",
    "signature",
]

_NO_FALLBACK = object()


def _arg(default: Any, doc: str, *, shown: str | None = None, fallback: Any = _NO_FALLBACK) -> Any:
    """A field with its one-line meaning ``doc`` (``{scenarios}`` is replaced by the
    registered scenario names, ``{rewards}`` by the registered rewards but the default),
    how the table shows its default (``shown``; else the default itself) and, for a None
    default, the value used when neither the call nor the scenario gives one
    (``fallback``)."""
    meta: dict[str, Any] = {"doc": doc}
    if shown is not None:
        meta["shown"] = shown
    if fallback is not _NO_FALLBACK:
        meta["fallback"] = fallback
    return field(default=default, metadata=meta)


@dataclass(frozen=True, eq=False)
class EnvArgs:
    """The arguments of a coverage task, as the parallel env, the vector env and the
    centralized twin take them (keywords of the same names); ``None`` where the scenario
    gives the value. :func:`resolve` fills in the scenario's defaults and
    :func:`~coverage_env.envs.spec.make_task` validates them."""

    scenario: str = _arg("paper-fig1", "one of {scenarios}")
    n_agents: int | None = _arg(None, "team size", shown="None (16 for fig1)")
    domain: ConvexPolygon | ArrayLike | None = _arg(None, "a ConvexPolygon or its (k, 2) vertices")
    density: Density | Any | None = _arg(
        None,
        "a Density or a vectorised callable phi(q) (read when the env is built: a static "
        "density edited in place later is not seen), or a ``scenarios.DensityDraw`` (a new "
        "density from the env's generator per reset)",
    )
    max_cycles: int | None = _arg(None, "truncation step", shown="None (200)", fallback=200)
    dt: float | None = _arg(None, "step length", shown="None (0.1)", fallback=0.1)
    max_speed: float | None = _arg(None, "v_max", shown="None (1.0)", fallback=1.0)
    dynamics: str = _arg(
        "single_integrator", "or ``double_integrator``, ``unicycle``", shown="single_integrator"
    )
    max_accel: float | None = _arg(None, "double integrator's a_max", shown="None (2 v_max)")
    max_turn_rate: float | None = _arg(None, "unicycle's omega_max", shown="None (pi)")
    initial_positions: str | ArrayLike | Start | None = _arg(
        None,
        '``"uniform"``, ``"clustered"``, an (n, 2) array or a ``Start``',
        fallback="uniform",
    )
    cluster_corner: int | str | None = _arg(
        None,
        'vertex index for ``"clustered"``, or ``"random"`` (scenario default, else random)',
    )
    sensing_radius: float | str | None = _arg(None, 'None (exact cell), R > 0, or ``"adaptive"``')
    observation: str = _arg(
        "flat",
        'or ``"dict"``; under ``sensed`` also ``"maps"`` / ``"maps_flat"`` (egocentric maps)',
    )
    max_vertices: int = _arg(12, "cell vertices observed")
    max_neighbors: int = _arg(8, "neighbours observed")
    patch_size: int | None = _arg(
        None, "k of the k x k density patch (0: none)", shown="None (5)", fallback=5
    )
    patch_extent: float | None = _arg(
        None, "patch half-width / D", shown="None (0.15)", fallback=0.15
    )
    include_mass_centroid: bool = _arg(False, "add M_i / M_total and (C_i - p_i) / D")
    observation_scale: str = _arg(
        "diameter",
        'lengths in units of D, or ``"local"``: of ``3 sqrt(area(Q) / n)`` (v1\'s default)',
    )
    reward: str | Reward = _arg(
        "team",
        "or {rewards} or a ``Reward`` object",
    )
    terminate_on_convergence: float | None = _arg(None, "tolerance (fraction of D) or None")
    failure_schedule: dict[int, Any] | None = _arg(
        None, "``{k: [agent names or indices]}``, k >= 1"
    )
    failure_prob: float = _arg(0.0, "per-agent, per-step failure probability")
    arrival_schedule: dict[int, Any] | None = _arg(
        None, "``{k: {agent: (x, y) or None}}`` or ``{k: [agents]}``: agents joining in step k"
    )
    weights: ArrayLike | None = _arg(None, "(n,) power-partition weights (see below)")
    subdivisions: int | None = _arg(
        None, "quadrature subdivision (density's own choice; 4 for ``line``)"
    )
    integration_tol: float | None = _arg(
        None, "relative tolerance of the density integrals", shown="None (1e-6)"
    )
    performance: Any = _arg(
        "d2",
        'f(d) of eq. (1), or ``("power", alpha)``, alpha >= 1: cost, rewards and infos follow',
    )
    geometry_method: str = _arg("fast", 'or ``"reference"`` (shapely oracle, slow)')
    info_level: str = _arg("full", 'or ``"minimal"``, ``"ragged"`` (see Infos)')
    knowledge: str | None = _arg(
        None,
        '``"full"`` or ``"sensed"`` (see Partial knowledge)',
        shown='None (``"full"``)',
        fallback="full",
    )
    sensor_size: float | None = _arg(
        None, "side of the square sensed around an agent", shown="None (0.2 D)"
    )
    sensor_shape: str = _arg("square", 'or ``"disk"`` (diameter ``sensor_size``)')
    communication_range: float | None = _arg(
        None, "agents within it are neighbours; under ``sensed`` the observed cell is W(p_i, R)"
    )
    share_maps: bool = _arg(False, "merge neighbours' maps every step")
    map_resolution: int | None = _arg(
        None, "pixels of the knowledge maps (longer side)", shown="None (128)", fallback=128
    )
    map_size: int | None = _arg(None, "K of the K x K egocentric maps", shown="None (32)")
    map_window: float | None = _arg(
        None,
        "side of their window (world units; 2 R, or 4 ``sensor_size`` without a range R)",
        shown="None (2 R)",
    )

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any], where: str = "EnvArgs") -> EnvArgs:
        """The arguments ``kwargs`` (names checked: :class:`UnknownArgumentError`)."""
        check_names(kwargs, ARG_NAMES, where)
        return cls(**kwargs)

    def given(self) -> dict[str, Any]:
        """The arguments that differ from their field defaults (what a call passed)."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if not _same(getattr(self, f.name), f.default)
        }

    def as_kwargs(self) -> dict[str, Any]:
        """Every argument as a keyword dict (``make_task(**a.as_kwargs())``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True, eq=False)
class RenderArgs:
    """The parallel env's rendering arguments (not part of the task)."""

    render_mode: str | None = _arg(None, '``"human"`` or ``"rgb_array"``')
    render_size: int = _arg(512, "frame width and height in pixels")
    trail_length: int = _arg(30, "steps of trajectory drawn")


ARG_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EnvArgs))
RENDER_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RenderArgs))
_FIELDS = {f.name: f for f in (*dataclasses.fields(EnvArgs), *dataclasses.fields(RenderArgs))}


def _same(value: object, default: object) -> bool:
    """``value`` is the field default (identity, or equal plain scalars of one type)."""
    if value is default:
        return True
    return (
        type(value) is type(default) and isinstance(value, (str, int, float)) and (value == default)
    )


class UnknownArgumentError(ValueError, TypeError):
    """An argument name that the env does not take. A ``ValueError`` (the rule for bad
    input) and, as Python's own unexpected-keyword error is, a ``TypeError``."""


def check_names(kwargs: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """:class:`UnknownArgumentError` naming the first name of ``kwargs`` not in ``allowed``
    (with its value and the closest allowed names)."""
    allowed = tuple(allowed)
    bad = [k for k in kwargs if k not in allowed]
    if not bad:
        return
    k = bad[0]
    close = difflib.get_close_matches(str(k), allowed, n=3, cutoff=0.6)
    hint = (
        f"did you mean {' or '.join(repr(c) for c in close)}?"
        if close
        else f"the arguments are {', '.join(allowed)}"
    )
    raise UnknownArgumentError(f"{where} got an unknown argument {k!s}={kwargs[k]!r}; {hint}")


def resolve(given: Mapping[str, Any]) -> EnvArgs:
    """The arguments of a call (``given``: the keywords it passed) with its scenario's
    defaults merged: field defaults (or the field's fallback), then the scenario's
    ``defaults``, then the call's values (but ``None`` for an argument whose default is
    None, which leaves the scenario's value). Unknown names, in the call or in the
    scenario's defaults, raise :class:`UnknownArgumentError`."""
    from coverage_env.scenarios import get_scenario

    check_names(given, ARG_NAMES, "make_task()")
    sc = get_scenario(given.get("scenario", EnvArgs.scenario))
    check_names(sc.defaults, ARG_NAMES, f"scenario {sc.name!r}'s defaults")
    values: dict[str, Any] = {
        f.name: f.metadata["fallback"]
        for f in dataclasses.fields(EnvArgs)
        if "fallback" in f.metadata
    }
    values.update(sc.defaults)
    for k, v in given.items():
        if v is not None or _FIELDS[k].default is not None:
            values[k] = v
    values["scenario"] = sc.name
    return EnvArgs(**values)


def signature(
    names: Iterable[str] | None = None,
    *,
    render: Iterable[str] = RENDER_NAMES,
    defaults: Mapping[str, Any] | None = None,
    leading: Iterable[inspect.Parameter] = (),
    self: bool = False,
) -> inspect.Signature:
    """A front-end's signature: ``leading`` parameters, then the keyword-only arguments
    ``names`` (default: all of :class:`EnvArgs`, in their order) and ``render``, with the
    field defaults (or ``defaults``' values) and types; ``self`` prepends a ``self``
    parameter (for an ``__init__``)."""
    params: list[inspect.Parameter] = []
    if self:
        params.append(inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD))
    params.extend(leading)
    over = dict(defaults or {})
    for k in (*(ARG_NAMES if names is None else tuple(names)), *render):
        f = _FIELDS[k]
        params.append(
            inspect.Parameter(
                k,
                inspect.Parameter.KEYWORD_ONLY,
                default=over.get(k, f.default),
                annotation=f.type,
            )
        )
    return inspect.Signature(params, return_annotation=None if self else inspect.Signature.empty)


# ---------------------------------------------------------------------- documentation table
_ROW = (29, 19, 45)  # column widths of the argument table


def _shown(f: dataclasses.Field) -> str:
    if "shown" in f.metadata:
        return str(f.metadata["shown"])
    d = f.default
    return f'``"{d}"``' if isinstance(d, str) else repr(d)


def _doc(f: dataclasses.Field) -> str:
    text = str(f.metadata["doc"])
    if "{scenarios}" in text:
        from coverage_env.scenarios import scenario_names

        text = text.replace("{scenarios}", ", ".join(f"``{s}``" for s in scenario_names()))
    if "{rewards}" in text:  # the registered rewards besides the field's default
        from coverage_env.rewards import reward_kinds

        others = [f'``"{k}"``' for k in reward_kinds() if k != f.default]
        text = text.replace("{rewards}", ", ".join(others))
    return text


def _keep_literals(text: str) -> str:
    """``text`` with the spaces inside its ``literals`` as NUL (not broken by wrapping)."""
    parts = text.split("``")
    return "``".join(p.replace(" ", "\0") if i % 2 else p for i, p in enumerate(parts))


def argument_table() -> str:
    """The RST table (argument, default, meaning) of every :class:`EnvArgs` and
    :class:`RenderArgs` field, as the env's module docstring holds it."""
    wa, wd, wm = _ROW
    rule = f"{'=' * wa} {'=' * wd} {'=' * wm}"
    lines = [rule, f"{'argument':<{wa}} {'default':<{wd}} meaning".rstrip(), rule]
    for f in (*dataclasses.fields(EnvArgs), *dataclasses.fields(RenderArgs)):
        name, shown = f"``{f.name}``", _shown(f)
        body = [
            line.replace("\0", " ")
            for line in textwrap.wrap(
                _keep_literals(_doc(f)), wm, break_on_hyphens=False, break_long_words=False
            )
        ]
        lines.append(f"{name:<{wa}} {shown:<{wd}} {body[0]}".rstrip())
        lines.extend(f"{'':<{wa}} {'':<{wd}} {more}" for more in body[1:])
    lines.append(rule)
    return "\n".join(lines)


def _docstring_table(doc: str) -> tuple[int, int]:
    """The start and end offsets of the argument table in a module docstring (the first
    table after its ``Arguments`` heading)."""
    head = doc.index("Arguments\n---------\n")
    rule = f"{'=' * _ROW[0]} {'=' * _ROW[1]} {'=' * _ROW[2]}"
    start = doc.index(rule, head)
    second = doc.index(rule, doc.index(rule, start + 1) + 1)  # the closing rule
    return start, second + len(rule)


def docstring_table(doc: str) -> str:
    """The argument table as it stands in a module docstring ``doc``."""
    a, b = _docstring_table(doc)
    return doc[a:b]


def write_table(path: str | None = None) -> bool:
    """Put :func:`argument_table` into the module docstring of the file ``path`` (default:
    :mod:`coverage_env.envs.voronoi_coverage`); True when the file changed."""
    if path is None:
        from coverage_env.envs import voronoi_coverage

        path = str(voronoi_coverage.__file__)
    with open(path, encoding="utf-8") as fh:
        src = fh.read()
    a, b = _docstring_table(src)
    new = src[:a] + argument_table() + src[b:]
    if new == src:
        return False
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(new)
    return True
