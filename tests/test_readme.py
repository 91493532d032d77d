"""Every ```python block of README.md and docs/quickstart.md runs on its own.

Each block is executed in a fresh namespace, in a temporary working folder (blocks that
write files write there). A block that imports a library of an optional extra
(``[project.optional-dependencies]`` of pyproject.toml: torchrl, tianshou, ...) is skipped
when that library is not installed. A block whose first lines hold the marker

    # test_readme: skip, <reason>

is skipped with that reason; the marker is kept for long training runs whose short forms
run in tests/integrations. Blocks marked so: :data:`MARKED` lists the reasons the suite
accepts (a new skip must be added there too).
"""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/quickstart.md")
MARKER = re.compile(r"^# test_readme: skip, (.+)$", re.M)
MARKED = {
    "a training run of 600,000 frames (tests/integrations runs a short one)",
    "a training run of 10 epochs (tests/integrations runs a short one)",
    "a training run of 500,000 steps (tests/integrations runs a short one)",
}
# import names of extras' distributions that differ from the distribution's name
IMPORT_NAMES = {"pygame-ce": "pygame", "coverage-control": "coverage_control"}


def _blocks() -> list[tuple[str, int, str]]:
    out = []
    for doc in DOCS:
        text = (ROOT / doc).read_text(encoding="utf-8")
        for m in re.finditer(r"^```python\n(.*?)^```", text, re.S | re.M):
            line = text.count("\n", 0, m.start()) + 1
            out.append((doc, line, m.group(1)))
    return out


def _optional_modules() -> set[str]:
    """Top-level import names of the libraries only an optional extra installs."""
    core, extra = set(), set()
    for req in importlib.metadata.requires("coverage-env") or []:
        dist = re.split(r"[<>=!~\[; ]", req, maxsplit=1)[0].lower()
        (extra if "extra ==" in req else core).add(dist)
    return {IMPORT_NAMES.get(d, d.replace("-", "_")) for d in extra - core - {"coverage-env"}}


BLOCKS = _blocks()


def test_blocks_found() -> None:
    docs = {doc for doc, _, _ in BLOCKS}
    assert docs == set(DOCS)
    reasons = [MARKER.search(code) for _, _, code in BLOCKS]
    marked = {m.group(1) for m in reasons if m}
    assert marked == MARKED, "a skip marker was added or removed: update MARKED"
    assert len(marked) <= 3, "keep the skipped blocks few"


@pytest.mark.slow  # about 25 s: full episodes, a GIF and an MP4
@pytest.mark.parametrize("doc,line,code", BLOCKS, ids=[f"{doc}:{line}" for doc, line, _ in BLOCKS])
def test_block_runs_alone(
    doc: str, line: int, code: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = MARKER.search(code)
    if marker:
        pytest.skip(marker.group(1))
    optional = _optional_modules()
    for mod in re.findall(r"^\s*(?:from|import)\s+([A-Za-z_]\w*)", code, re.M):
        if mod in optional:
            pytest.importorskip(mod, reason=f"{mod} (an optional extra) is not installed")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__readme__"}
    exec(compile(code, f"{doc}:{line}", "exec"), namespace)  # noqa: S102
