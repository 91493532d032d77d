"""Command lines from typed dataclasses: each field's docstring is its ``--help`` text.

The training scripts follow CleanRL: a typed ``Args`` dataclass with a docstring under every
field is the whole command line. :func:`parse_args` builds an ``argparse`` parser from it
(``--field-name``; ``bool`` fields get ``--flag/--no-flag``; ``X | None`` fields accept
``none``; usage line ``python -m <module>``) and returns a filled instance; a field made by
:func:`registry_choice` takes the names of a registry (read when the parser is built, so
that a reward or scenario registered later is a valid choice), listed in its help;
:func:`usage_error` reports bad arguments with exit status 2 (the exit codes of
:mod:`baselines._cli`). :func:`check_env_kwargs` and
:func:`check_run_dir` validate a run before anything is created.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import os
import shutil
import sys
import textwrap
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn, TypeVar

from baselines._cli import bad_arguments, check_output_dir

__all__ = [
    "build_parser",
    "registry_choice",
    "reward_choices",
    "scenario_choices",
    "module_prog",
    "parse_args",
    "usage_error",
    "field_docs",
    "check_env_kwargs",
    "check_run_dir",
    "make_run_dir",
    "rounded_budget",
]

T = TypeVar("T")


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each annotated field of a dataclass, read from its source."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for stmt, nxt in zip(body, body[1:]):
        if (
            isinstance(stmt, ast.AnnAssign)
            and isinstance(stmt.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[stmt.target.id] = " ".join(nxt.value.value.split())
    return docs


def registry_choice(default: str, names: Callable[[], Mapping[str, str] | Iterable[str]]) -> Any:
    """A ``str`` field of an ``Args`` dataclass whose value is one of ``names()``, called
    when the parser is built: the names, or a mapping name -> one-line summary. Its help
    text's ``{choices}`` becomes the names (with their summaries)."""
    return dataclasses.field(default=default, metadata={"choices": names})


def reward_choices() -> dict[str, str]:
    """The registered rewards (:data:`coverage_env.rewards.REWARDS`) and their summaries."""
    from coverage_env.rewards import REWARDS

    return {name: r.summary for name, r in REWARDS.items()}


def scenario_choices() -> tuple[str, ...]:
    """The registered scenario names (:func:`coverage_env.scenarios.scenario_names`)."""
    from coverage_env.scenarios import scenario_names

    return scenario_names()


def _choices(f: dataclasses.Field, help_text: str) -> tuple[list[str] | None, str]:
    """The allowed values of field ``f`` (None: any) and its help with ``{choices}`` filled."""
    names = f.metadata.get("choices")
    if names is None:
        return None, help_text
    got = names()
    summaries = dict(got) if isinstance(got, Mapping) else dict.fromkeys(got, "")
    listed = ", ".join(f"{k} ({v})" if v else k for k, v in summaries.items())
    if "{choices}" in help_text:
        help_text = help_text.replace("{choices}", listed)
    else:
        help_text = f"{help_text} (one of {listed})".lstrip()
    return list(summaries), help_text


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _converter(tp: Any, optional: bool):
    # argparse prefixes the message with "argument --flag-name: "
    def convert(text: str) -> Any:
        if optional and text.lower() in ("none", "null", ""):
            return None
        try:
            return tp(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"cannot read {text!r} as {tp.__name__}") from None

    convert.__name__ = getattr(tp, "__name__", "value")
    return convert


def module_prog(module: str) -> str:
    """``python -m <module>``: the usage line's program name of a command line defined in
    ``module`` (``__main__`` resolves to the module ``python -m`` ran)."""
    if module == "__main__":
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        module = getattr(spec, "name", None) or module
    return f"python -m {module}"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Adds ``(default: X)`` unless the help text states its default itself (it says
    "default" or, for an option whose default is None, what none means)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text.lower() or action.default is None:
            return text
        return super()._get_help_string(action) or text


def build_parser(
    cls: type, description: str = "", prog: str | None = None
) -> argparse.ArgumentParser:
    """The ``argparse`` parser of dataclass ``cls`` (see the module docstring); ``prog``
    defaults to ``python -m <the module defining cls>``."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    parser = argparse.ArgumentParser(
        prog=prog or module_prog(cls.__module__),
        description=description or (inspect.getdoc(cls) or "").split("\n\n")[0],
        formatter_class=_HelpFormatter,
    )
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        flag = "--" + f.name.replace("_", "-")
        tp, optional = _unwrap_optional(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        choices, help_text = _choices(f, docs.get(f.name, ""))
        if tp is bool:
            parser.add_argument(
                flag,
                dest=f.name,
                action=argparse.BooleanOptionalAction,
                default=default,
                help=help_text,
            )
        elif tp in (int, float, str):
            parser.add_argument(
                flag,
                dest=f.name,
                type=_converter(tp, optional),
                default=default,
                help=help_text,
                metavar=tp.__name__.upper(),
                choices=choices,
            )
        else:
            raise TypeError(f"field {f.name!r} of {cls.__name__} has unsupported type {tp!r}")
    return parser


def parse_args(
    cls: type[T], argv: Sequence[str] | None = None, description: str = "", prog: str | None = None
) -> T:
    """Parse ``argv`` (default: ``sys.argv[1:]``) into an instance of dataclass ``cls``."""
    ns = build_parser(cls, description, prog).parse_args(argv)
    return cls(**vars(ns))


def usage_error(cls: type, err: BaseException | str, prog: str | None = None) -> NoReturn:
    """Bad arguments of the command line of ``cls``: its usage line and ``error: err`` on
    stderr, exit status 2 (:func:`baselines._cli.bad_arguments`)."""
    bad_arguments(build_parser(cls, prog=prog), err)


def check_env_kwargs(kwargs: dict[str, Any], flag: str = "--env-kwargs") -> int:
    """Build (and reset once) the env of ``kwargs``; return its number of agents.

    Raises
    ------
    ValueError
        Naming the bad key (and ``flag``, where unknown keys come from) with the list of
        the arguments the env takes, or the env's own message for a value it rejects.
    """
    from coverage_env.envs.voronoi_coverage import VoronoiCoverageEnv

    params = inspect.signature(VoronoiCoverageEnv.__init__).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    valid = [name for name in params if name != "self"]
    unknown = [k for k in kwargs if k not in valid]
    if unknown and not takes_any:
        raise ValueError(
            f"the env takes no argument {unknown[0]!r} (given in {flag}); it takes "
            + ", ".join(valid)
        )
    try:
        env = VoronoiCoverageEnv(**kwargs)
        env.reset(seed=0)
    except (TypeError, ValueError) as e:
        raise ValueError(f"the env rejects its arguments {kwargs}: {e}") from None
    n = len(env.possible_agents)
    env.close()
    return n


def check_run_dir(runs_dir: str, run_name: str, overwrite: bool) -> Path:
    """The run folder ``runs_dir/run_name``, checked before anything is created.

    Raises
    ------
    ValueError
        If ``run_name`` is not a plain folder name, ``runs_dir`` cannot be written, or the
        run folder exists and is not empty while ``overwrite`` is false.
    """
    if not run_name or run_name in (".", "..") or "/" in run_name or os.sep in run_name:
        raise ValueError(f"--run-name must be a plain folder name, got {run_name!r}")
    root = check_output_dir(runs_dir, "--runs-dir")
    run_dir = root / run_name
    if run_dir.exists():
        if not run_dir.is_dir():
            raise ValueError(f"run folder {str(run_dir)!r} exists and is a file")
        if any(run_dir.iterdir()) and not overwrite:
            raise ValueError(
                f"run folder {str(run_dir)!r} exists; pass --overwrite to replace it, or "
                "choose another --run-name"
            )
    return run_dir


def make_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Create the (checked) run folder; with ``overwrite`` an existing one is emptied first."""
    if overwrite and run_dir.is_dir():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)


def rounded_budget(total: int, rollout: int) -> int:
    """``total`` rounded up to whole rollouts of ``rollout`` steps (PPO trains no less)."""
    return int(math.ceil(total / rollout)) * rollout
