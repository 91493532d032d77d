"""Declared step state: what a reset or a step writes, and its snapshot and restore.

The parts of the simulation core (:class:`~coverage_env.envs.batch.BatchCore`, its
:class:`~coverage_env.envs.knowledge_state.KnowledgeState` and
:class:`~coverage_env.envs.team_state.TeamState`, the vector env's
:class:`~coverage_env.envs.teams.TeamBatch`) each declare their attributes in three lists:

- ``STATE``: what reset and step write (arrays in place or by replacement, counters,
  generators). :meth:`Declared.snapshot` saves them (a copy of every array, the bit
  generator state of every generator, a list's items one by one) and
  :meth:`Declared.restore` puts them back, the generator objects themselves kept (their
  state is set back), so a reference a user holds stays valid;
- ``SETTINGS``: what the constructor (or a front-end, between episodes) sets and reset and
  step only read;
- ``PARTS``: nested declared objects (None, or a list of them: one per env), saved and
  restored by their own lists.

:func:`undeclared` names any attribute of an object that none of the three lists holds:
the test suite runs it on every part after resets and steps of every kind, so an array
added to a part without a declaration fails there instead of silently escaping the
snapshot.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from coverage_env.dynamics import AgentState

__all__ = ["Declared", "undeclared"]


class _Gen:
    """A saved generator: the object and its bit generator's state."""

    __slots__ = ("rng", "state")

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.state = rng.bit_generator.state

    def back(self) -> np.random.Generator:
        self.rng.bit_generator.state = self.state
        return self.rng


def _save(value: Any) -> Any:
    """A saved copy of one state value (arrays copied, generators by their state)."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, np.random.Generator):
        return _Gen(value)
    if isinstance(value, AgentState):
        return AgentState(value.positions.copy(), value.velocities.copy(), value.headings.copy())
    if isinstance(value, list):
        return [_save(v) for v in value]
    return value  # immutable, or an object that step and reset replace and never write


def _load(saved: Any) -> Any:
    if isinstance(saved, _Gen):
        return saved.back()
    if isinstance(saved, np.ndarray):
        return saved.copy()  # the snapshot stays valid for another restore
    if isinstance(saved, list):
        return [_load(v) for v in saved]
    return saved


class Declared:
    """Base of the state-holding parts of the core: ``STATE``, ``SETTINGS`` and ``PARTS``
    (see the module docstring) and the snapshot and restore they define."""

    STATE: ClassVar[tuple[str, ...]] = ()
    SETTINGS: ClassVar[tuple[str, ...]] = ()
    PARTS: ClassVar[tuple[str, ...]] = ()

    def snapshot(self) -> dict[str, Any]:
        """Everything :meth:`restore` needs to put this object (and its parts) back as it
        is now, generators included."""
        snap: dict[str, Any] = {k: _save(getattr(self, k)) for k in self.STATE}
        for k in self.PARTS:
            part = getattr(self, k)
            if isinstance(part, list):  # a declared part per env
                snap[k] = (list(part), [None if p is None else p.snapshot() for p in part])
            else:
                snap[k] = (part, None if part is None else part.snapshot())
        return snap

    def restore(self, snap: dict[str, Any]) -> None:
        """Back to the state of :meth:`snapshot` (the same snapshot may serve again)."""
        for k in self.STATE:
            setattr(self, k, _load(snap[k]))
        for k in self.PARTS:
            part, sub = snap[k]
            if isinstance(part, list):
                setattr(self, k, list(part))
                for p, s in zip(part, sub):
                    if p is not None:
                        p.restore(s)
            else:
                setattr(self, k, part)
                if part is not None:
                    part.restore(sub)


def undeclared(obj: Declared) -> list[str]:
    """The attributes of ``obj`` that its ``STATE``, ``SETTINGS`` and ``PARTS`` leave out,
    and the declared names it lacks (both empty for a well-declared part)."""
    names = set(type(obj).STATE) | set(type(obj).SETTINGS) | set(type(obj).PARTS)
    have = set(vars(obj))
    return sorted(have - names) + [f"missing {k}" for k in sorted(names - have)]
