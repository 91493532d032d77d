"""The soak script (scripts/soak.py) on a bounded budget: hostile domains, numpy scalar
arguments, bad seeds, extreme actions, team events (failures, arrivals, both in one step)
drawn together with sensed knowledge, egocentric maps, power weights and ``performance=``,
in the parallel and the vector env; no crash, hang, non-finite value or failed check."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
FEATURES = ("sensed", "maps", "weights", "performance", "team events", "team events + sensed")


def _soak_module():
    spec = importlib.util.spec_from_file_location("soak", REPO / "scripts" / "soak.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(*extra: str) -> str:
    env = dict(os.environ)  # the kernel cache of the package's rule (NUMBA_CACHE_DIR if set)
    cmd = [sys.executable, str(REPO / "scripts" / "soak.py"), *extra]
    out = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=7200)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "crashes: 0" in out.stdout and "hangs: 0" in out.stdout
    assert "non-finite outputs: 0" in out.stdout
    return out.stdout


def _agent_steps(stdout: str) -> int:
    return int(stdout.split("soak: ")[1].split(" agent-steps")[0].replace(",", ""))


def test_soak__configurations_draw_every_feature_and_are_valid():
    """The drawn configurations combine team events with sensed knowledge, maps, weights
    and performance, and every one is a valid env (construction only)."""
    from coverage_env import voronoi_coverage_v0

    soak = _soak_module()
    rng = np.random.default_rng(0)
    seen: Counter = Counter()
    both_in_one_step = 0
    for _ in range(300):
        _, cfg = soak.hostile_config(rng)
        seen.update(soak._features(cfg))
        voronoi_coverage_v0.parallel_env(**cfg)  # raises on an invalid combination
        arrive, fail = cfg.get("arrival_schedule"), cfg.get("failure_schedule")
        if arrive and fail and set(fail) & set(arrive):
            both_in_one_step += 1
    assert all(seen[f] > 0 for f in FEATURES), seen
    assert both_in_one_step > 0


@pytest.mark.slow
def test_soak__bounded_run_finds_nothing():
    out = _run("--agent-steps=50000", "--budget-seconds=90", "--hang-seconds=60", "--seed=11")
    assert _agent_steps(out) >= 5000  # it really ran
    line = out.split("by feature: ")[1].splitlines()[0]
    for feat in ("sensed", "team events", "team events + sensed"):
        assert f"{feat} " in line, line


@pytest.mark.slow
@pytest.mark.soak
def test_soak__a_million_agent_steps_find_nothing():
    """The full soak (about 10 minutes on one core): at least 1e6 agent-steps (``make soak``)."""
    out = _run("--agent-steps=1000000", "--hang-seconds=120", "--seed=27")
    assert _agent_steps(out) >= 1_000_000
