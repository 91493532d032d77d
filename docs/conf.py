"""Sphinx configuration of the coverage-env documentation (``make docs``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import coverage_env  # noqa: E402

project = "coverage-env"
author = "the coverage-env authors"
copyright = "2026, the coverage-env authors"  # noqa: A001
release = coverage_env.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "make_readme_gif.py"]
myst_heading_anchors = 3

# The docstrings are numpy style; the env's documentation page uses PettingZoo's sections.
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_custom_sections = [
    "Description",
    "Architecture",
    "Action Space",
    "Observation Space",
    "State",
    "Rewards",
    "Infos",
    "Starting State",
    "Episode End",
    "Arguments",
    "Version History",
    "Usage",
    "Spaces",
    "Semantics (what SB3 expects of a ``VecEnv``)",
    "Same env, same numbers",
    "Not supported here",
    "Auto-reset (Gymnasium's ``AutoresetMode.SAME_STEP``)",
    "Agent failures (variable agents)",
]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": False}
# Optional libraries of coverage_env.integrations are not needed to build the docs.
autodoc_mock_imports = [
    "torchrl",
    "tensordict",
    "tianshou",
    "benchmarl",
    "agilerl",
    "ray",
    "stable_baselines3",
    "torch",
]
# Several classes document attributes of the same name (``positions``, ``name``): an
# unqualified reference to one is ambiguous, not broken.
suppress_warnings = ["ref.python"]

html_theme = "furo"
html_title = f"coverage-env {release}"
html_static_path: list[str] = []
