"""Packaging: the README's quick start runs as written (also on the lowest declared
dependency versions: make test-lowest), one version everywhere, wheel metadata, the lower
bounds are the versions CI installs, and the sdist carries what the README links to."""

from __future__ import annotations

import re
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _section(title: str) -> str:
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## )", README, re.S | re.M)
    assert m, f"README has no '## {title}' section"
    return m.group(1)


def test_readme_quick_start_runs() -> None:
    """Every python block of the quick start, in order, in a fresh namespace."""
    blocks = re.findall(r"```python\n(.*?)```", _section("Quick start"), re.S)
    assert blocks, "no python block in the quick start"
    ns: dict = {}
    exec(compile("\n".join(blocks), "README quick start", "exec"), ns)  # noqa: S102
    result = ns["result"]
    assert result.cost[-1] < 0.05 * result.cost[0]  # Lloyd covers the Figure 1 heptagon


def test_two_commands_stay_two() -> None:
    block = re.findall(r"```bash\n(.*?)```", _section("Two commands"), re.S)
    assert len(block) == 1
    cmds = [ln for ln in block[0].splitlines() if ln.strip()]
    assert [c.split("#")[0].strip() for c in cmds] == ["make demo", "make test"]


def _pyproject() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_single_version() -> None:
    import importlib.metadata

    import coverage_env
    from coverage_env import _version

    assert coverage_env.__version__ == _version.__version__
    assert importlib.metadata.version("coverage-env") == coverage_env.__version__
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert f"## {coverage_env.__version__}" in changelog


def test_metadata() -> None:
    import importlib.metadata

    meta = importlib.metadata.metadata("coverage-env")
    assert meta["Author"] or meta["Author-email"]
    classifiers = meta.get_all("Classifier") or []
    assert any(c.startswith("Programming Language :: Python :: 3.1") for c in classifiers)
    assert meta["Keywords"] and "pettingzoo" in meta["Keywords"]
    extras = set(meta.get_all("Provides-Extra") or [])
    assert {"render", "train", "torchrl", "tianshou", "benchmarl", "agilerl", "docs"} <= extras
    render = [r for r in meta.get_all("Requires-Dist") or [] if 'extra == "render"' in r]
    assert any(r.startswith("moviepy") for r in render), "RecordVideo needs moviepy"


def test_lower_bounds_are_what_ci_installs() -> None:
    """Each dependency's declared lower bound is the release make test-lowest installs."""
    pins = {}
    for line in (ROOT / "constraints-lowest.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[name.lower()] = version
    declared = {}
    for dep in _pyproject()["project"]["dependencies"]:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)>=([0-9.]+)", dep)
        assert m, f"dependency {dep!r} has no plain lower bound"
        declared[m.group(1).lower()] = m.group(2)
    assert set(pins) == set(declared)
    for name, low in declared.items():
        assert pins[name] == low or pins[name].startswith(low + "."), (name, low, pins[name])


def test_pettingzoo_without_registry() -> None:
    """pettingzoo < 1.27 has no env registry: importing coverage_env still works."""
    code = (
        "import pettingzoo\n"
        "for n in ('parallel_registry', 'register', 'make'):\n"
        "    pettingzoo.__dict__.pop(n, None)\n"
        "import coverage_env\n"
        "from coverage_env import voronoi_coverage_v0\n"
        "env = voronoi_coverage_v0.parallel_env(n_agents=3)\n"
        "print(len(env.possible_agents))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "3"


@pytest.fixture(scope="module")
def sdist(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    setuptools = pytest.importorskip("setuptools", reason="building the sdist needs setuptools")
    if int(setuptools.__version__.split(".")[0]) < 77:
        pytest.skip(f"building needs setuptools >= 77, found {setuptools.__version__}")
    out = tmp_path_factory.mktemp("sdist")
    code = f"from setuptools import build_meta as b; print(b.build_sdist({str(out)!r}))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    name = proc.stdout.strip().splitlines()[-1]
    with tarfile.open(out / name) as tar:
        return [m.name.split("/", 1)[1] for m in tar.getmembers() if "/" in m.name]


def test_sdist_has_what_the_readme_links(sdist: list[str]) -> None:
    links = re.findall(r"\]\(([^)#\s]+)\)", README)
    local = [u for u in links if "://" not in u and not u.startswith("mailto:")]
    assert "training/RESULTS.md" in local
    missing = [u for u in local if u not in sdist]
    assert not missing, f"README links missing from the sdist: {missing}"
    for must in ("CHANGELOG.md", "LICENSE", "training/RESULTS.md", "coverage_env/py.typed"):
        assert must in sdist
    assert not [m for m in sdist if m.endswith((".nbi", ".nbc"))], "numba cache in the sdist"


def test_readme_gif_small() -> None:
    gifs = re.findall(r"\]\(([^)]+\.gif)\)", README)
    assert gifs, "README shows no episode GIF"
    for g in gifs:
        size = (ROOT / g).stat().st_size
        assert size < 1024 * 1024, f"{g} is {size / 1024:.0f} KiB"


def test_record_video_wrapper(tmp_path: Path) -> None:
    """gymnasium's RecordVideo on the centralized env (needs moviepy from the render extra)."""
    pytest.importorskip(
        "moviepy", reason="moviepy not installed (pip install coverage-env[render])"
    )
    pytest.importorskip("pygame", reason="pygame-ce not installed (render extra)")
    import gymnasium
    from gymnasium.wrappers import RecordVideo

    import coverage_env  # noqa: F401  (registers the env)

    env = gymnasium.make(
        "coverage_env/CoverageCentralized-v0", render_mode="rgb_array", n_agents=4, max_cycles=10
    )
    env = RecordVideo(env, str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
