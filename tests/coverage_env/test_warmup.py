"""``python -m coverage_env.warmup`` and the kernel cache it fills.

- the Makefile's targets and plain ``python`` resolve the same cache folder;
- after :func:`coverage_env.warmup.warmup`, no scenario (each observation mode, full and
  sensed knowledge, the vector env) and no knowledge-aware baseline compiles anything new;
- the compile line: a measured range, printed once, only when compiling takes a while, and
  above a tqdm bar.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# Every configuration a user reaches from a scenario name: each scenario with its defaults,
# every observation mode under sensed knowledge, the knowledge-aware baselines, the vector env.
BATTERY = r"""
import numpy as np
from coverage_env import voronoi_coverage_v0
from coverage_env.scenarios import get_scenario, scenario_names
from coverage_env.vector import VectorCoverageEnv
from baselines import rollout
from baselines.controllers import CONTROLLERS, make_controller

def episode(**kw):
    env = voronoi_coverage_v0.parallel_env(max_cycles=2, **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    while env.agents:
        env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    env.close()

def battery():
    for name in scenario_names():
        sensed = get_scenario(name).defaults.get("knowledge") == "sensed"
        for obs in ("flat", "dict", "maps", "maps_flat") if sensed else ("flat", "dict"):
            episode(scenario=name, observation=obs)
        venv = VectorCoverageEnv(2, scenario=name, max_cycles=2)
        venv.reset(seed=0)
        venv.step(np.zeros((2, venv.num_agents, 2), dtype=np.float32))
        venv.close()
    for ctrl in ("clairvoyant", "centralized_cvt", "decentralized_cvt", "lloyd", "pcenter"):
        for name in ("lpac-small", "lpac-peaks-small"):
            env = voronoi_coverage_v0.parallel_env(scenario=name, max_cycles=2)
            rollout(env, make_controller(ctrl), seed=0)
            env.close()
    for ctrl, spec in CONTROLLERS.items():
        if ctrl in ("clairvoyant", "centralized_cvt", "decentralized_cvt", "power_lloyd"):
            continue
        env = voronoi_coverage_v0.parallel_env(
            scenario="paper-fig1", max_cycles=2, dynamics=spec.supported_dynamics[0]
        )
        rollout(env, make_controller(ctrl), seed=0)
        env.close()
"""

PROBE = (
    BATTERY
    + r"""
import json
from coverage_env.warmup import compiled_signatures, warmup
warmup()
before = compiled_signatures()
battery()
after = compiled_signatures()
new = {k: sorted(v - before.get(k, set())) for k, v in after.items() if v - before.get(k, set())}
print("RESULT " + json.dumps(new))
"""
)


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(extra)
    return env


def test_make_and_python_share_one_cache(tmp_path: Path) -> None:
    """``make`` (its targets' environment) and plain ``python`` name the same folder, with
    and without ``NUMBA_CACHE_DIR`` (CI sets it explicitly)."""
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    home = tmp_path / "home"
    home.mkdir()
    cases = {
        "default": _clean_env(HOME=str(home)),
        "xdg": _clean_env(HOME=str(home), XDG_CACHE_HOME=str(tmp_path / "xdg")),
        "explicit": _clean_env(HOME=str(home), NUMBA_CACHE_DIR=str(tmp_path / "ci")),
    }
    for case, env in cases.items():
        plain = subprocess.run(
            [sys.executable, "-m", "coverage_env.warmup", "--print-cache-dir"],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert plain.returncode == 0, plain.stderr
        made = subprocess.run(
            ["make", "-s", "--no-print-directory", "cache-dir", f"PY={sys.executable}"],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert made.returncode == 0, made.stderr
        assert made.stdout.strip() == plain.stdout.strip(), case
    assert plain.stdout.strip() == str(tmp_path / "ci")
    assert Path(made.stdout.strip()).is_relative_to(tmp_path)


@pytest.mark.slow
def test_warmup_covers_every_scenario_kernel() -> None:
    """After warmup, every scenario in every observation mode, the vector env and the
    knowledge-aware baselines (CVT, clairvoyant) compile no new kernel signature."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    new = json.loads(line[len("RESULT ") :])
    assert new == {}, f"warmup does not compile: {new}"


def test_compile_line_once_with_a_measured_range(tmp_path: Path) -> None:
    """A cold compile prints one line, with warmup's recorded range once there is one, and
    above a running tqdm bar; a process that only loads from the cache prints none."""
    pytest.importorskip("tqdm")
    cache = tmp_path / "cache"
    code = textwrap.dedent(
        """
        import sys, numpy as np
        from tqdm import tqdm
        from coverage_env import _numba_setup
        _numba_setup._clock.after = 0.05
        if len(sys.argv) > 1:
            _numba_setup.record_compile_seconds(float(sys.argv[1]))
        bar = tqdm(total=2, file=sys.stderr)
        from coverage_env.geometry import minimum_enclosing_circle
        minimum_enclosing_circle(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]))
        bar.update(1)
        bar.close()
        """
    )
    env = _clean_env(NUMBA_CACHE_DIR=str(cache), HOME=str(tmp_path))
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, "-c", code, *a], env=env, cwd=ROOT, capture_output=True, text=True
    )
    first = run("117")
    assert first.returncode == 0, first.stderr
    lines = [ln for ln in first.stderr.split("\n") if "compiling numba kernels" in ln]
    assert len(lines) == 1, first.stderr
    assert "a full compile took 117 s" in lines[0]
    # what the terminal shows on that line (after the last carriage return) is the message
    # alone: the bar was cleared first, not continued by it
    assert lines[0].split("\r")[-1].startswith("coverage-env: "), repr(lines[0])
    again = run()
    assert again.returncode == 0, again.stderr
    assert "compiling" not in again.stderr  # loads from the cache are not compiles


def test_message_without_record_quotes_the_measured_range(tmp_path: Path, monkeypatch) -> None:
    from coverage_env import _numba_setup

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(_numba_setup, "_record_path", lambda: tmp_path / "none.json")
    lo, hi = _numba_setup.MEASURED_FULL_COMPILE_S
    assert f"{lo}-{hi} s" in _numba_setup.compile_message()
    monkeypatch.setattr(_numba_setup, "_record_path", lambda: tmp_path / "rec.json")
    for s in (150.2, 98.7, 120):
        assert _numba_setup.record_compile_seconds(s)
    assert _numba_setup.compile_seconds() == [150.2, 98.7, 120.0]
    assert "a full compile took 99-150 s" in _numba_setup.compile_message()


def test_no_script_picks_a_cache_of_its_own() -> None:
    """Scripts (benchmarks, the soak) use the package's cache rule: none sets a default
    ``NUMBA_CACHE_DIR`` of its own (benchmarks.compare gives each compared source tree its
    own cache on purpose, in the workers' environment only)."""
    offenders = []
    for pkg in ("coverage_env", "baselines", "training", "benchmarks", "scripts"):
        for f in (ROOT / pkg).rglob("*.py"):
            if _untracked(f):
                continue
            text = f.read_text(encoding="utf-8")
            if 'environ.setdefault("NUMBA_CACHE_DIR"' in text or (
                'os.environ["NUMBA_CACHE_DIR"] =' in text
            ):
                offenders.append(str(f.relative_to(ROOT)))
    assert not offenders, offenders


def _untracked(path: Path) -> bool:
    """A file git does not track (work in progress of a clone); False without git."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return False
    proc = subprocess.run(
        ["git", "ls-files", "--error-unmatch", str(path)], cwd=ROOT, capture_output=True
    )
    return proc.returncode != 0
