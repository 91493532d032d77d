# coverage-env developer commands. `make demo` and `make test` set everything up on a new machine.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
export NUMBA_CACHE_DIR ?= $(CURDIR)/.numba_cache
export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg

.PHONY: setup demo test test-all test-rllib lint format type bench figures clean

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev,render,train]'
	touch $@

setup: $(VENV)/.installed

## A short demo episode: Lloyd on the paper's Figure 1 scenario; prints costs, writes results/demo/lloyd_paper-fig1.png
demo: setup
	$(PY) -m baselines.demo

## Lint, format check, type check, then the fast test suite (slow tests: make test-all)
test: setup lint type
	$(PY) -m pytest -q

test-all: setup
	$(PY) -m pytest -q -m "slow or not slow"

## The Ray RLlib path in its own venv (ray[rllib] pins gymnasium 1.2.2): one training iteration
RLLIB_VENV ?= .venv-rllib
$(RLLIB_VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(RLLIB_VENV)/bin/python -m pip install --quiet -c constraints.txt -c constraints-rllib.txt -e '.[rllib]'
	touch $@

test-rllib: $(RLLIB_VENV)/.installed
	RAY_AUTH_MODE=disabled $(RLLIB_VENV)/bin/python -m pytest -q -p no:cacheprovider -m rllib tests/test_rllib.py

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

type: setup
	$(VENV)/bin/mypy

bench: setup
	$(PY) -m benchmarks

figures: setup
	$(PY) -m baselines.figures

clean:
	rm -rf $(VENV) $(RLLIB_VENV) .numba_cache .pytest_cache .mypy_cache
