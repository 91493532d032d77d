"""Name registries: the one check and removal that the rewards, the scenarios and the
controllers share (each registry is a plain ``dict`` from name to entry, in registration
order; the entries registered at import are its built-in ones)."""

from __future__ import annotations

from collections.abc import Collection
from typing import TypeVar

__all__ = ["add_entry", "remove_entry"]

T = TypeVar("T")


def add_entry(registry: dict[str, T], name: object, entry: T, what: str) -> T:
    """Put ``entry`` into ``registry`` under ``name`` and return it. ValueError for an
    empty or non-string name, or a name another entry holds (registering the same entry
    again changes nothing)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"{what} {entry!r} needs a name (a non-empty string), got {name!r}")
    held = registry.get(name, entry)
    if held is not entry:
        raise ValueError(f"{what} name {name!r} is taken by {_label(held)}")
    registry[name] = entry
    return entry


def _label(entry: object) -> str:
    return entry.__qualname__ if isinstance(entry, type) else f"a {type(entry).__qualname__}"


def remove_entry(registry: dict[str, T], name: str, builtin: Collection[str], what: str) -> T:
    """Remove the entry ``name`` from ``registry`` and return it. ValueError for a built-in
    entry (a name in ``builtin``) or a name that is not registered."""
    if name in builtin:
        raise ValueError(f"{name!r} is a built-in {what} and cannot be removed")
    try:
        return registry.pop(name)
    except (KeyError, TypeError):
        raise ValueError(
            f"no {what} named {name!r}; the registered ones are {list(registry)}"
        ) from None
