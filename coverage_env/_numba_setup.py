"""Where numba caches coverage-env's compiled kernels, and what happens when nothing is writable.

Imported first by ``coverage_env/__init__.py``; it does not import numba (importing
``coverage_env`` stays cheap). When numba is imported (by a kernel module on first use, or
by anything else), a cache locator for coverage-env's own source files is put in front of
numba's locators. It affects only functions defined in files of this package; other numba
users keep numba's rules.

Rules for coverage-env's kernels (``@njit(cache=True)``):

1. ``NUMBA_CACHE_DIR`` set: the cache lives there. Read-only (a container image or a cluster
   node shipping a prebuilt cache): its entries are loaded and whatever is missing is
   compiled in memory, never written.
2. Otherwise a per-user cache directory: ``$XDG_CACHE_HOME/coverage-env/numba``, else
   ``~/.cache/coverage-env/numba`` (``%LOCALAPPDATA%\\coverage-env\\numba`` on Windows,
   ``~/Library/Caches/coverage-env/numba`` on macOS); never site-packages. It is keyed by
   Python and numba versions, by a digest of the kernel sources
   (:func:`source_fingerprint`) and by package folder, not by install path: a new virtual
   environment with the same sources reuses it, and a change to any kernel module (numba
   checks only the stamp of the file a kernel is defined in, not of its callees') starts a
   fresh folder instead of loading stale code. ``make clean-cache`` removes old folders.
3. No writable location at all: the kernels compile without caching (every new process
   compiles again); nothing crashes.

The Makefile's targets use the same rules (they do not set ``NUMBA_CACHE_DIR``), so ``make
demo`` and plain ``python`` share one cache.

When compiling coverage-env's kernels in a process has taken :data:`ANNOUNCE_AFTER_S` seconds
(cache loads are not compiles and never count), one line goes to stderr, on its own line (through
``tqdm.write`` while a tqdm bar is shown), with the time a full compile takes: the range that
``python -m coverage_env.warmup`` measured on this cache (:func:`compile_seconds`), else
:data:`MEASURED_FULL_COMPILE_S`. Short compiles (one new signature) print nothing.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import os
import sys
import threading
from pathlib import Path
from typing import Any

__all__ = [
    "ANNOUNCE_AFTER_S",
    "MEASURED_FULL_COMPILE_S",
    "cache_root",
    "cache_status",
    "compile_message",
    "compile_seconds",
    "install",
    "record_compile_seconds",
    "source_fingerprint",
]

_PACKAGE_DIR = Path(__file__).resolve().parent
ANNOUNCE_AFTER_S = 2.0
"""Seconds of compiling in one process after which the compile line is printed."""
MEASURED_FULL_COMPILE_S = (104, 200)
"""A cold compile, seconds, measured on 2 CPU cores: 104-130 s for the kernels of the README's
Quick start, 200 s (CPU time) for every kernel ``python -m coverage_env.warmup`` compiles.
The message quotes it until warmup has measured the machine it runs on."""
_RECORD_NAME = "compile_seconds.json"
_RECORD_KEEP = 5
_installed = False
_lock = threading.Lock()
_status: dict[str, str] = {}


def _user_cache_home() -> Path:
    """The per-user cache folder of this platform (what platformdirs calls user_cache_dir)."""
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or os.path.join(
            os.path.expanduser("~"), "AppData", "Local"
        )
        return Path(base)
    if sys.platform == "darwin":
        return Path(os.path.expanduser("~/Library/Caches"))
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg and os.path.isabs(xdg):
        return Path(xdg)
    return Path(os.path.expanduser("~")) / ".cache"


def cache_root() -> tuple[Path, str]:
    """The folder coverage-env's kernels are cached under and where the choice came from
    (``"NUMBA_CACHE_DIR"`` or ``"user cache"``). Read at every call, so it follows the
    environment; numba itself reads ``NUMBA_CACHE_DIR`` once, when it is imported."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if "numba" in sys.modules:
        from numba.core import config

        env = getattr(config, "CACHE_DIR", "") or None
    if env:
        return Path(env), "NUMBA_CACHE_DIR"
    return _user_cache_home() / "coverage-env" / "numba", "user cache"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        import tempfile

        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def cache_status() -> dict[str, str]:
    """How the kernels of this process are cached: ``mode`` (``"read-write"``,
    ``"read-only"`` or ``"none"``), ``path`` and ``source``; empty before the first kernel."""
    return dict(_status)


_fingerprints: dict[Path, str] = {}


def source_fingerprint(package_dir: Path = _PACKAGE_DIR) -> str:
    """A digest of every kernel module below ``package_dir`` (the ``.py`` files that define
    ``njit`` functions): names and contents.

    numba checks the stamp of the file a cached kernel is defined in, not of the files its
    callees come from, so a kernel that calls into a changed module would load stale
    machine code. Cache entries are filed under this digest: a change to any kernel module
    (an upgrade, a branch switch, an edit) starts a fresh cache folder for all of them."""
    key = Path(package_dir).resolve()
    if key not in _fingerprints:
        import hashlib

        h = hashlib.sha256()
        for path in sorted(key.rglob("*.py")):
            data = path.read_bytes()
            if b"njit" in data:
                h.update(str(path.relative_to(key)).encode())
                h.update(b"\0")
                h.update(data)
                h.update(b"\0")
        _fingerprints[key] = h.hexdigest()[:16]
    return _fingerprints[key]


def _subpath(py_file: str) -> str:
    import numba

    rel = Path(py_file).resolve().parent.relative_to(_PACKAGE_DIR)
    folder = ".".join(("coverage_env", *rel.parts))
    v = sys.version_info
    return os.path.join(
        f"py{v[0]}{v[1]}-numba{numba.__version__}", f"src-{source_fingerprint()}", folder
    )


def _make_locator_classes() -> tuple[type, type]:
    from numba.core import caching

    class CoverageEnvLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):  # type: ignore[name-defined,misc]
        """Caches a coverage-env kernel under :func:`cache_root` (read-write)."""

        read_only = False

        def __init__(self, py_func: Any, py_file: str, path: Path) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(path)

        def get_cache_path(self) -> str:
            return self._cache_path

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            try:
                Path(py_file).resolve().relative_to(_PACKAGE_DIR)
            except (ValueError, OSError):
                return None  # not ours: numba's own locators decide
            if not os.path.exists(py_file):
                return None
            root, source = cache_root()
            path = root / _subpath(py_file)
            if _writable(path):
                _status.update(mode="read-write", path=str(path), root=str(root), source=source)
                return cls(py_func, py_file, path)
            # Nothing writable: load what a prebuilt (read-only) cache holds, else nothing.
            mode = "read-only" if root.is_dir() else "none"
            _status.update(mode=mode, path=str(path), root=str(root), source=source)
            return ReadOnlyLocator(py_func, py_file, path)

    class ReadOnlyLocator(CoverageEnvLocator):
        """Loads what the folder holds; never writes (see the patched save below)."""

        read_only = True

        def ensure_cache_path(self) -> None:
            return None

    return CoverageEnvLocator, ReadOnlyLocator


def _record_path() -> Path | None:
    """The file beside this Python's and numba's cache entries that holds warmup's timings."""
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency
        return None
    v = sys.version_info
    root, _ = cache_root()
    return root / f"py{v[0]}{v[1]}-numba{numba.__version__}" / _RECORD_NAME


def compile_seconds() -> list[float]:
    """The seconds of the last full (cold) compiles that ``coverage_env.warmup`` measured
    on this cache, oldest first; empty if none was recorded (or the record is unreadable)."""
    import json

    path = _record_path()
    try:
        data = json.loads(path.read_text()) if path is not None else []
        return [float(x) for x in data if float(x) > 0]
    except (OSError, ValueError, TypeError):
        return []


def record_compile_seconds(seconds: float) -> bool:
    """Append a measured full compile (seconds) to the record beside the cache (the last
    few are kept); False when the cache folder cannot be written."""
    import json

    path = _record_path()
    if path is None or not _writable(path.parent):
        return False
    kept = [*compile_seconds(), round(float(seconds), 1)][-_RECORD_KEEP:]
    try:
        path.write_text(json.dumps(kept))
    except OSError:
        return False
    return True


def _seconds_text() -> str:
    measured = compile_seconds()
    if measured:
        lo, hi = min(measured), max(measured)
        span = f"{lo:.0f} s" if round(lo) == round(hi) else f"{lo:.0f}-{hi:.0f} s"
        return f"a full compile took {span} on this machine"
    lo, hi = MEASURED_FULL_COMPILE_S
    return f"a cold compile takes about {lo}-{hi} s on 2 CPU cores"


def compile_message() -> str:
    """The line printed when compiling takes a while (see the module docstring)."""
    status = cache_status()
    if status.get("mode") == "read-write":
        where = f"cached in {status['root']}"
    elif status.get("mode") == "read-only":
        where = f"not saved: {status['source']} {status['root']} is read-only"
    else:
        where = "not cached: no writable cache directory (set NUMBA_CACHE_DIR)"
    once = "once" if status.get("mode") == "read-write" else "in every new process"
    return (
        f"coverage-env: compiling numba kernels, {once} ({_seconds_text()}; {where}); "
        "`python -m coverage_env.warmup` compiles ahead"
    )


def _emit(line: str) -> None:
    """Print ``line`` to stderr on its own line, above any tqdm bar that is being shown."""
    tqdm_mod = sys.modules.get("tqdm")
    bars = getattr(getattr(tqdm_mod, "tqdm", None), "_instances", None)
    if tqdm_mod is not None and bars:
        try:
            tqdm_mod.tqdm.write(line, file=sys.stderr)
            return
        except Exception:  # pragma: no cover - fall back to a plain line
            pass
    print(line, file=sys.stderr, flush=True)


class _CompileClock:
    """Adds up the time spent compiling coverage-env kernels in this process and prints
    :func:`compile_message` once, when the sum reaches :data:`ANNOUNCE_AFTER_S` (a timer
    fires during a long compile, so the line comes before the wait, not after it)."""

    def __init__(self, after: float = ANNOUNCE_AFTER_S) -> None:
        self.after = after
        self.spent = 0.0
        self.depth = 0
        self.started = 0.0
        self.announced = False
        self.timer: threading.Timer | None = None
        self.lock = threading.Lock()

    def start(self) -> None:
        import time

        with self.lock:
            self.depth += 1
            if self.depth > 1 or self.announced:
                return
            self.started = time.perf_counter()
            self.timer = threading.Timer(max(self.after - self.spent, 0.0), self.announce)
            self.timer.daemon = True
            self.timer.start()

    def end(self) -> None:
        import time

        with self.lock:
            self.depth = max(self.depth - 1, 0)
            if self.depth:
                return
            self.spent += time.perf_counter() - self.started
            if self.timer is not None:
                self.timer.cancel()
                self.timer = None

    def announce(self) -> None:
        with self.lock:
            if self.announced:
                return
            self.announced = True
        _emit(compile_message())


_clock = _CompileClock()


def _ours(ev: Any) -> bool:
    try:
        module = ev.data["dispatcher"].py_func.__module__ or ""
    except (AttributeError, KeyError, TypeError):
        return False
    return module == "coverage_env" or module.startswith("coverage_env.")


def _register_listener() -> None:
    """Feed :data:`_clock` from numba's compile events (fired for real compiles only:
    a kernel loaded from the cache fires none)."""
    from numba.core import event

    class Listener(event.Listener):  # type: ignore[misc]
        def on_start(self, ev: Any) -> None:
            if _ours(ev):
                _clock.start()

        def on_end(self, ev: Any) -> None:
            if _ours(ev):
                _clock.end()

    event.register("numba:compile", Listener())


def _patch_save() -> bool:
    """Make numba's cache skip saving for :class:`ReadOnlyLocator` (numba writes after
    compiling and would raise on a read-only folder). Only our locators are affected."""
    from numba.core import caching

    cache_cls = getattr(caching, "Cache", None)
    original = getattr(cache_cls, "save_overload", None)
    if cache_cls is None or original is None:
        return False
    if getattr(original, "_coverage_env", False):
        return True

    def save_overload(self: Any, sig: Any, data: Any) -> Any:
        locator = getattr(getattr(self, "_impl", None), "locator", None)
        if getattr(locator, "read_only", False):
            return None
        return original(self, sig, data)

    save_overload._coverage_env = True  # type: ignore[attr-defined]
    cache_cls.save_overload = save_overload
    return True


def install() -> None:
    """Put coverage-env's locator first in numba's list (idempotent; imports numba)."""
    global _installed
    with _lock:
        if _installed:
            return
        _installed = True
        from numba.core import caching

        impl: Any = caching.CacheImpl
        if not _patch_save():
            return  # an unknown numba: keep numba's own behaviour
        locator, _ = _make_locator_classes()
        impl._locator_classes = [locator, *impl._locator_classes]
        try:
            _register_listener()
        except Exception:  # pragma: no cover - the message is a courtesy
            pass


class _Loader(importlib.abc.Loader):
    """numba's own loader, then :func:`install` once numba's package is executed."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def create_module(self, spec: Any) -> Any:
        return self._inner.create_module(spec)

    def exec_module(self, module: Any) -> None:
        self._inner.exec_module(module)
        install()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _Finder(importlib.abc.MetaPathFinder):
    """Waits for ``import numba`` (from anywhere) and installs the locator right after."""

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        if fullname != "numba":
            # numba imported through a finder other than sys.path's: install before the
            # next coverage-env module (a kernel module) runs.
            if not _installed and fullname.startswith("coverage_env.") and "numba" in sys.modules:
                install()
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return None
        spec.loader = _Loader(spec.loader)
        return spec


def _hook() -> None:
    if "numba" in sys.modules:
        install()
    elif not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())


_hook()
