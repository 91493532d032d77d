"""The wheel holds what users import: coverage_env, baselines, training; not benchmarks
(timing scripts of a clone) nor tests. Built from a copy of the tracked files, so the
working tree gets no build/ folder."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel_names(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    setuptools = pytest.importorskip("setuptools", reason="building the wheel needs setuptools")
    if int(setuptools.__version__.split(".")[0]) < 77:
        pytest.skip(f"building needs setuptools >= 77, found {setuptools.__version__}")
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs a git clone (the wheel is built from the tracked files)")
    tracked = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split("\0")
    src = tmp_path_factory.mktemp("src")
    for rel in filter(None, tracked):
        f = ROOT / rel
        if f.is_file() and not rel.startswith(("tests/golden/", "docs/img/")):
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, src / rel)
    out = tmp_path_factory.mktemp("wheel")
    code = f"from setuptools import build_meta as b; print(b.build_wheel({str(out)!r}))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=src)
    assert proc.returncode == 0, proc.stderr[-3000:]
    name = proc.stdout.strip().splitlines()[-1]
    with zipfile.ZipFile(out / name) as whl:
        return whl.namelist()


def test_wheel_top_level_packages(wheel_names: list[str]) -> None:
    tops = {n.split("/", 1)[0] for n in wheel_names if "/" in n and ".dist-info" not in n}
    assert tops == {"coverage_env", "baselines", "training"}, tops
    assert "benchmarks/__init__.py" not in wheel_names


def test_wheel_has_the_public_entry_points(wheel_names: list[str]) -> None:
    for must in (
        "baselines/rollout.py",
        "baselines/evaluate.py",
        "training/evaluate.py",
        "coverage_env/voronoi_coverage_v0.py",
        "coverage_env/py.typed",
    ):
        assert must in wheel_names, must
    assert not [n for n in wheel_names if n.endswith((".nbi", ".nbc"))]


def test_baselines_says_which_distribution_it_is() -> None:
    """How to tell this ``baselines`` from OpenAI Baselines' package of the same name."""
    import baselines

    assert baselines.DISTRIBUTION == "coverage-env"
    assert callable(baselines.rollout)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "OpenAI Baselines" in readme and "baselines.DISTRIBUTION" in readme
