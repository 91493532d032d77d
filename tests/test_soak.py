"""The soak script (scripts/soak.py) on a bounded budget: hostile domains, numpy scalar
arguments, bad seeds, extreme actions; no crash, hang, non-finite value or failed check."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_soak__bounded_run_finds_nothing():
    env = dict(os.environ, NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR", "/tmp/numba_cache"))
    cmd = [
        sys.executable,
        str(REPO / "scripts" / "soak.py"),
        "--agent-steps=50000",
        "--budget-seconds=90",
        "--hang-seconds=60",
        "--seed=11",
    ]
    out = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "crashes: 0" in out.stdout and "hangs: 0" in out.stdout
    assert "non-finite outputs: 0" in out.stdout
    steps = int(out.stdout.split("soak: ")[1].split(" agent-steps")[0].replace(",", ""))
    assert steps >= 5000  # it really ran
