"""Checks shared by the command lines of baselines/ and training/: run them before any work."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["check_output_dir"]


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
