"""Where the compiled kernels are cached, and deployments where nothing is writable.

Each case runs a fresh interpreter (numba reads its cache settings once per process). The
read-only folders are chmod'ed; run as root (CI), the child runs without the capabilities that
let root write through permission bits (``setpriv``), so they really are read-only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

import coverage_env
from coverage_env import _numba_setup

PKG = Path(coverage_env.__file__).resolve().parent
AS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
SETPRIV = shutil.which("setpriv")
# root without these capabilities obeys permission bits like any user
DROP = ["--bounding-set=-dac_override,-dac_read_search,-fowner", "--"]
needs_unprivileged = pytest.mark.skipif(
    AS_ROOT and SETPRIV is None,
    reason="running as root without setpriv (util-linux): cannot make a folder read-only",
)

# Child prelude: count compiles of coverage-env kernels, prove the read-only folders are.
PRELUDE = r"""
import json, os, sys, tempfile
import numpy as np
import coverage_env
from coverage_env import _numba_setup
from numba.core import event
# announce even the short compiles these cases run (the default waits 2 s of compiling)
_numba_setup._clock.after = 0.05

compiled = []
class L(event.Listener):
    def on_start(self, ev):
        m = ev.data["dispatcher"].py_func.__module__
        if m.startswith("coverage_env"):
            compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", L())

def writable(d):
    try:
        tempfile.TemporaryFile(dir=d).close()
        return True
    except OSError:
        return False

out = {"home_writable": writable(os.environ["HOME"])}
for name in json.loads(os.environ["CHECK_READ_ONLY"]):
    out[name + "_writable"] = writable(name)
"""

# A small public kernel (compiles in about a second): the minimum enclosing circle.
MEC = r"""
from coverage_env.geometry import minimum_enclosing_circle
c, r = minimum_enclosing_circle(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [0.5, 0.5]]))
out["mec"] = [float(c[0]), float(c[1]), float(r)]
"""
MEC_OK = [1.0, 1.0, 2.0**0.5]


def _mec_ok(res: dict) -> bool:
    return all(abs(a - b) < 1e-12 for a, b in zip(res["mec"], MEC_OK))


EPISODE = r"""
from coverage_env import voronoi_coverage_v0
env = voronoi_coverage_v0.parallel_env(max_cycles=3)
env.reset(seed=3)
rng = np.random.default_rng(0)
rewards = []
while env.agents:
    _, r, _, _, _ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    rewards.append(sum(float(v) for v in r.values()))
out["rewards"] = rewards
"""

EPILOGUE = r"""
out["compiled"] = compiled
out["status"] = _numba_setup.cache_status()
print("RESULT " + json.dumps(out))
"""


@pytest.fixture
def sandbox() -> Iterator[Path]:
    """A world-traversable temporary folder (pytest's own tmp_path is private to root)."""
    d = Path(tempfile.mkdtemp(prefix="coverage-env-numba-"))
    d.chmod(0o755)
    try:
        yield d
    finally:
        for p in [d, *d.rglob("*")]:
            if p.is_dir() and not p.is_symlink():
                p.chmod(0o755)
        shutil.rmtree(d, ignore_errors=True)


def _read_only(*dirs: Path) -> None:
    for d in dirs:
        for p in [*d.rglob("*"), d]:
            if p.is_dir():
                p.chmod(0o555)
            else:
                p.chmod(0o444)


def _run(
    body: str,
    *,
    home: Path,
    numba_cache_dir: Path | None = None,
    xdg: Path | None = None,
    as_user: bool = False,
    read_only: tuple[Path, ...] = (),
) -> tuple[dict, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(home), PYTHONDONTWRITEBYTECODE="1", CHECK_READ_ONLY=json.dumps([]))
    env["CHECK_READ_ONLY"] = json.dumps([str(p) for p in read_only])
    if numba_cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache_dir)
    if xdg is not None:
        env["XDG_CACHE_HOME"] = str(xdg)
    cmd = [sys.executable, "-c", PRELUDE + body + EPILOGUE]
    if as_user and AS_ROOT:
        assert SETPRIV is not None
        cmd = [SETPRIV, *DROP, *cmd]
    proc = subprocess.run(
        cmd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        cwd=str(home),
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :]), proc.stderr


def _in_tree_cache_files() -> set[Path]:
    return {p for p in PKG.rglob("*.nb[ic]")}


def test_user_cache_folder_by_default_not_the_package(sandbox: Path) -> None:
    home = sandbox / "home"
    home.mkdir()
    xdg = sandbox / "xdg"
    before = _in_tree_cache_files()
    res, err = _run(MEC, home=home, xdg=xdg)
    assert _mec_ok(res)
    assert res["status"]["mode"] == "read-write"
    assert res["status"]["source"] == "user cache"
    root = xdg / "coverage-env" / "numba"
    assert Path(res["status"]["root"]) == root
    assert list(root.rglob("*.nbi")), "nothing cached in the user folder"
    assert _in_tree_cache_files() == before, "wrote a cache next to the package sources"
    # one line, once, saying what takes the time and how to do it ahead
    msgs = [x for x in err.splitlines() if x.startswith("coverage-env: compiling numba kernels")]
    assert len(msgs) == 1 and "coverage_env.warmup" in msgs[0], err
    # a second process loads it: nothing compiled, no message
    res2, err2 = _run(MEC, home=home, xdg=xdg)
    assert res2["compiled"] == [] and "compiling" not in err2
    assert _mec_ok(res2)


@pytest.mark.slow
def test_home_fallback_without_xdg(sandbox: Path) -> None:
    home = sandbox / "home"
    home.mkdir()
    res, _ = _run(MEC, home=home)
    assert Path(res["status"]["root"]) == home / ".cache" / "coverage-env" / "numba"
    assert list((home / ".cache" / "coverage-env" / "numba").rglob("*.nbi"))


@pytest.mark.slow
@needs_unprivileged
def test_nothing_writable_compiles_without_cache(sandbox: Path) -> None:
    """Read-only HOME, no NUMBA_CACHE_DIR, read-only sources: compiles, never crashes
    (numba alone raises "cannot cache function ...: no locator available")."""
    home = sandbox / "home"
    home.mkdir()
    _read_only(home)
    before = _in_tree_cache_files()
    res, err = _run(MEC, home=home, as_user=True)
    assert res["home_writable"] is False, "the test's HOME is writable: it proves nothing"
    assert _mec_ok(res)
    assert res["status"]["mode"] == "none"
    assert res["compiled"], "no kernel was compiled"
    assert "not cached" in err
    assert _in_tree_cache_files() == before


def _copy_project_cache(dest: Path) -> None:
    """Seed ``dest`` with this test session's coverage-env cache (saves a cold compile)."""
    root, _ = _numba_setup.cache_root()
    v = sys.version_info
    import numba

    sub = f"py{v[0]}{v[1]}-numba{numba.__version__}"
    if (root / sub).is_dir():
        shutil.copytree(root / sub, dest / sub)
    dest.mkdir(exist_ok=True)


@needs_unprivileged
def test_read_only_prebuilt_cache_is_loaded(sandbox: Path) -> None:
    """A complete cache shipped read-only (NUMBA_CACHE_DIR) with a read-only HOME: the env's
    kernels load from it (no compile) and the episode is the one the writable run gave."""
    home = sandbox / "home"
    home.mkdir()
    cache = sandbox / "cache"
    _copy_project_cache(cache)
    build, _ = _run(EPISODE + MEC, home=home, numba_cache_dir=cache)
    assert build["status"]["mode"] == "read-write"
    _read_only(home, cache)
    res, err = _run(
        EPISODE + MEC,
        home=home,
        numba_cache_dir=cache,
        as_user=True,
        read_only=(cache,),
    )
    assert res["home_writable"] is False and res[str(cache) + "_writable"] is False
    assert res["status"]["mode"] == "read-only"
    assert res["compiled"] == [], f"recompiled {res['compiled']} despite a complete cache"
    assert "compiling" not in err
    assert res["rewards"] == build["rewards"]
    assert _mec_ok(res)


@pytest.mark.slow
@needs_unprivileged
def test_read_only_cache_missing_entries_compile_in_memory(sandbox: Path) -> None:
    """A read-only NUMBA_CACHE_DIR that lacks a kernel: that kernel compiles, nothing is
    written, the result is right."""
    home = sandbox / "home"
    home.mkdir()
    cache = sandbox / "cache"
    cache.mkdir()
    _read_only(home, cache)
    res, err = _run(MEC, home=home, numba_cache_dir=cache, as_user=True)
    assert _mec_ok(res)
    assert res["compiled"], "no kernel was compiled"
    assert "read-only" in err
    assert not [p for p in cache.rglob("*") if p.is_file()]


@pytest.mark.slow
@needs_unprivileged
def test_nothing_writable_full_episode(sandbox: Path) -> None:
    """The issue's deployment, cold: a whole episode compiles in memory, rewards finite."""
    home = sandbox / "home"
    home.mkdir()
    _read_only(home)
    res, _ = _run(EPISODE, home=home, as_user=True)
    assert res["status"]["mode"] == "none"
    assert len(res["rewards"]) == 3 and all(abs(r) < float("inf") for r in res["rewards"])


def test_locator_only_claims_package_files() -> None:
    """Other numba users keep numba's rules: the locator declines files outside the package."""
    _numba_setup.install()
    from numba.core import caching

    ours = caching.CacheImpl._locator_classes[0]
    assert ours.__name__ == "CoverageEnvLocator"

    def f() -> int:
        return 1

    assert ours.from_function(f, __file__) is None


VECTOR = r"""
from coverage_env.vector import VectorCoverageEnv
venv = VectorCoverageEnv(3, scenario="paper-fig1", n_agents=6)
venv.reset(seed=0)
venv.step(np.zeros((3, 6, 2), dtype=np.float32))
"""


@pytest.mark.slow
def test_warmup_compiles_what_an_episode_needs(sandbox: Path) -> None:
    """After ``python -m coverage_env.warmup`` in a fresh cache, a default episode and a
    vector-env step compile nothing (cold: one to two minutes)."""
    home = sandbox / "home"
    home.mkdir()
    xdg = sandbox / "xdg"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(xdg))
    proc = subprocess.run(
        [sys.executable, "-m", "coverage_env.warmup"], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "read-write" in proc.stdout and str(xdg) in proc.stdout
    res, err = _run(EPISODE + VECTOR, home=home, xdg=xdg)
    assert res["compiled"] == [], f"warmup missed {res['compiled']}"
    assert "compiling" not in err


def test_cache_folder_follows_every_kernel_source(tmp_path):
    """A cached kernel is only checked against the stamp of its own file; the folder digest
    covers every kernel module, so editing a callee's file moves all entries to a fresh
    folder, while files without kernels and other checkouts of the same sources do not."""
    from coverage_env import _numba_setup as ns

    def tree(root, callee):
        (root / "geometry").mkdir(parents=True)
        (root / "geometry" / "_k_a.py").write_text("@njit(cache=True)\ndef f(x): return g(x)\n")
        (root / "geometry" / "_k_b.py").write_text(
            f"@njit(cache=True)\ndef g(x): return {callee}\n"
        )
        (root / "notes.py").write_text("x = 1\n")
        return root

    a = ns.source_fingerprint(tree(tmp_path / "a", "x"))
    same = ns.source_fingerprint(tree(tmp_path / "same", "x"))
    assert a == same  # another checkout of the same sources shares the cache
    (tmp_path / "same" / "notes.py").write_text("x = 2\n")
    ns._fingerprints.clear()
    assert ns.source_fingerprint(tmp_path / "same") == a  # no kernel in it
    assert ns.source_fingerprint(tree(tmp_path / "edited", "x + 1")) != a
    assert ns.source_fingerprint() in ns._subpath(ns.__file__)
