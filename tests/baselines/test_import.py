"""``import baselines`` inside the tests gets this project's package: tests/baselines (a
folder of the same name, no ``__init__.py``) is not a namespace portion of it, and it is not
OpenAI Baselines (which shares the import name)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_import_baselines_is_this_projects_package():
    import baselines

    assert Path(baselines.__file__).resolve() == REPO / "baselines" / "__init__.py"
    # a regular package with one folder: no tests/baselines portion merged into it
    assert [Path(p).resolve() for p in baselines.__path__] == [REPO / "baselines"]
    assert baselines.DISTRIBUTION == "coverage-env"  # OpenAI Baselines defines no such name
    assert callable(baselines.rollout) and baselines.rollout.__module__ == "baselines.rollout"
    spec = importlib.util.find_spec("baselines.controllers")
    assert spec is not None and Path(spec.origin).resolve().parent == REPO / "baselines"


def test_this_test_module_is_not_imported_as_part_of_baselines():
    # importlib import mode: test modules never take a package name such as baselines.*
    assert not __name__.startswith("baselines")
    assert not any(
        name.startswith("baselines.") and "test" in name.rsplit(".", 1)[-1] for name in sys.modules
    )


def test_the_tests_folder_first_on_the_path_does_not_shadow_the_package():
    # a python started in tests/ has tests/ first on sys.path, where tests/baselines (no
    # __init__.py) is only a namespace portion: the regular package later on the path wins
    code = (
        "import sys; sys.path.append(sys.argv[1]); import baselines, pathlib; "
        "print(sys.path[0] == ''); print(pathlib.Path(baselines.__file__).resolve()); "
        "print(baselines.DISTRIBUTION)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(REPO)],
        cwd=REPO / "tests",
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert out == ["True", str(REPO / "baselines" / "__init__.py"), "coverage-env"]
