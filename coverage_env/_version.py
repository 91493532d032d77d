"""The release of coverage-env: the single source of the version (pyproject.toml reads it)."""

__version__ = "0.1.0"
