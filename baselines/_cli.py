"""What the command lines of baselines/, training/ and benchmarks/ share.

Exit codes, the same for every command line (``python -m baselines.evaluate``,
``python -m training.train_ppo``, ...):

- 0: done;
- 2: bad arguments or inputs they name (argparse's usage line and ``error: ...`` on stderr,
  before any work: an unknown option, a value out of range, an unwritable ``--out``, a model
  file that is missing or of another kind);
- 1: a failure while running (a traceback).

Outputs: a command line that writes files writes them under ``results/`` (ignored by git)
unless ``--out`` says otherwise (:data:`RESULTS`), never into a shipped model's folder.
JSON files hold ``null`` where a number is not finite (JSON has no NaN; :func:`to_json`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NoReturn

__all__ = [
    "RESULTS",
    "BadArguments",
    "bad_arguments",
    "check_output_dir",
    "json_safe",
    "report_bad_arguments",
    "to_json",
    "write_json",
]

RESULTS = Path("results")
"""The folder command lines write under by default (relative to the working folder)."""


class BadArguments(SystemExit):
    """Exit status 2 (bad arguments); ``str()`` is the ``error: ...`` line that was printed."""

    def __init__(self, message: str) -> None:
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return f"error: {self.message}"


def report_bad_arguments(parser: argparse.ArgumentParser, err: BaseException | str) -> int:
    """Print ``parser``'s usage and ``prog: error: err`` to stderr (as ``parser.error``
    does) and return the exit status of bad arguments, 2 (for a ``main`` that returns it)."""
    parser.print_usage(sys.stderr)
    print(f"{parser.prog}: error: {err}", file=sys.stderr)
    return 2


def bad_arguments(parser: argparse.ArgumentParser, err: BaseException | str) -> NoReturn:
    """:func:`report_bad_arguments`, then exit with status 2 (the raised
    :class:`BadArguments` carries the message)."""
    report_bad_arguments(parser, err)
    raise BadArguments(str(err))


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, +-inf) as None, numpy scalars and arrays as
    Python numbers and lists, tuples as lists, mapping keys as strings; other objects as
    they are (``to_json`` writes them with ``str``)."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays
    if callable(tolist) and type(obj).__module__ == "numpy":
        return json_safe(tolist())
    return obj


def to_json(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`json_safe` ``(obj)`` with ``allow_nan=False`` (strict JSON:
    ``null`` where a value is not finite); objects JSON has no form for are written by
    ``str``."""
    kwargs.setdefault("default", str)
    return json.dumps(json_safe(obj), allow_nan=False, **kwargs)


def write_json(path: str | os.PathLike[str], obj: Any, indent: int | None = 2) -> Path:
    """Write :func:`to_json` ``(obj)`` to ``path``; returns the path."""
    p = Path(path)
    p.write_text(to_json(obj, indent=indent) + "\n")
    return p


def check_output_dir(path: str | os.PathLike[str], flag: str = "--out") -> Path:
    """``path`` as a Path once it is certain that it is, or can become, a writable folder.

    Creates nothing: the nearest existing ancestor must be a folder in which a file can be
    created (a temporary file is made there and removed at once, which also catches
    read-only file systems where permission bits say otherwise).

    Raises
    ------
    ValueError
        Naming ``flag`` and the path, if it is a file, lies under a file, or cannot be
        written.
    """
    p = Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise ValueError(f"{flag} {str(path)!r} is a file, not a folder")
    anc = p
    while not anc.exists() and anc.parent != anc:
        anc = anc.parent
    if not anc.is_dir():
        raise ValueError(
            f"{flag} {str(path)!r} cannot be created: {str(anc)!r} is a file, not a folder"
        )
    try:
        with tempfile.TemporaryFile(dir=anc):
            pass
    except OSError as e:
        raise ValueError(
            f"{flag} {str(path)!r} is not writable ({e.strerror or e} in {str(anc)!r})"
        ) from None
    return p
