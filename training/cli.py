"""Command lines from typed dataclasses: each field's docstring is its ``--help`` text.

The training scripts follow CleanRL: a typed ``Args`` dataclass with a docstring under every
field is the whole command line. :func:`parse_args` builds an ``argparse`` parser from it
(``--field-name``; ``bool`` fields get ``--flag/--no-flag``; ``X | None`` fields accept
``none``) and returns a filled instance.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import types
import typing
from collections.abc import Sequence
from typing import Any, TypeVar

__all__ = ["parse_args", "field_docs"]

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


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _converter(tp: Any, optional: bool, name: str):
    def convert(text: str) -> Any:
        if optional and text.lower() in ("none", "null", ""):
            return None
        try:
            return tp(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--{name}: cannot read {text!r} as {tp.__name__}"
            ) from None

    convert.__name__ = getattr(tp, "__name__", "value")
    return convert


def parse_args(cls: type[T], argv: Sequence[str] | None = None, description: str = "") -> T:
    """Parse ``argv`` (default: ``sys.argv[1:]``) into an instance of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    parser = argparse.ArgumentParser(
        description=description or (inspect.getdoc(cls) or "").split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        flag = "--" + f.name.replace("_", "-")
        tp, optional = _unwrap_optional(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        help_text = docs.get(f.name, "")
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
                type=_converter(tp, optional, f.name),
                default=default,
                help=help_text,
                metavar=tp.__name__.upper(),
            )
        else:
            raise TypeError(f"field {f.name!r} of {cls.__name__} has unsupported type {tp!r}")
    ns = parser.parse_args(argv)
    return cls(**vars(ns))
