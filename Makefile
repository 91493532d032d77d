# coverage-env developer commands. `make demo` and `make test` set everything up on a new machine.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# The compiled kernels: make targets and plain python share one cache, the package's rule
# (NUMBA_CACHE_DIR when set, else a per-user folder); `make cache-dir` prints it.
export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg

.PHONY: setup demo test test-slow soak test-all test-rllib test-lowest test-marl test-benchmarl test-agilerl test-integrations warmup cache-dir clean-cache docs docs-check lint format type bench figures clean

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev,render,train]'
	touch $@

setup: $(VENV)/.installed

## A short demo episode: Lloyd on the paper's Figure 1 scenario; prints costs, writes results/demo/lloyd_paper-fig1.png
demo: setup
	$(PY) -m baselines.demo

## Lint, format check, type check, then the fast test suite (slow tests: make test-slow; both: make test-all)
test: setup lint type
	$(PY) -m pytest -q

## The tests marked slow (PPO training runs, subprocesses, the soak): their own step in .ci/run
test-slow: setup
	$(PY) -m pytest -q -m "slow and not soak"

## The 1e6 agent-step soak (scripts/soak.py through tests/test_soak.py; about 10 minutes on one core)
soak: setup
	$(PY) -m pytest -q -m soak tests/test_soak.py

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
	RAY_AUTH_MODE=disabled $(RLLIB_VENV)/bin/python -m pytest -q -p no:cacheprovider -m rllib tests/training/test_train_rllib.py

## The lowest declared dependency versions (constraints-lowest.txt) in their own venv: the quick start and the env tests
LOWEST_VENV ?= .venv-lowest
$(LOWEST_VENV)/.installed: pyproject.toml constraints-lowest.txt
	$(PYTHON) -m venv $(LOWEST_VENV)
	$(LOWEST_VENV)/bin/python -m pip install --quiet -c constraints-lowest.txt -e . pytest pytest-timeout hypothesis
	touch $@

test-lowest: $(LOWEST_VENV)/.installed
	$(LOWEST_VENV)/bin/python -m pip list 2>/dev/null | grep -iE '^(numpy|scipy|shapely|numba|gymnasium|pettingzoo) '
	$(LOWEST_VENV)/bin/python -m pytest -q -p no:cacheprovider tests/test_packaging.py -k quick_start

## MARL libraries, each a short real run (tests/integrations/test_integration_*.py). TorchRL and Tianshou share a venv;
## BenchMARL (torchrl < 0.12) and AgileRL (pettingzoo < 1.27, peft) get their own.
MARL_VENV ?= .venv-marl
$(MARL_VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(MARL_VENV)
	$(MARL_VENV)/bin/python -m pip install --quiet -c constraints.txt -e '.[torchrl,tianshou]' pytest pytest-timeout
	touch $@

test-marl: $(MARL_VENV)/.installed
	$(MARL_VENV)/bin/python -m pytest -q -p no:cacheprovider -m integration tests/integrations/test_integration_torchrl.py tests/integrations/test_integration_tianshou.py

BENCHMARL_VENV ?= .venv-benchmarl
$(BENCHMARL_VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(BENCHMARL_VENV)
	$(BENCHMARL_VENV)/bin/python -m pip install --quiet -c constraints.txt -e '.[benchmarl]' pytest pytest-timeout
	touch $@

test-benchmarl: $(BENCHMARL_VENV)/.installed
	$(BENCHMARL_VENV)/bin/python -m pytest -q -p no:cacheprovider -m integration tests/integrations/test_integration_benchmarl.py

AGILERL_VENV ?= .venv-agilerl
$(AGILERL_VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(AGILERL_VENV)
	$(AGILERL_VENV)/bin/python -m pip install --quiet -c constraints.txt -e '.[agilerl]' pytest pytest-timeout
	touch $@

test-agilerl: $(AGILERL_VENV)/.installed
	$(AGILERL_VENV)/bin/python -m pytest -q -p no:cacheprovider -m integration tests/integrations/test_integration_agilerl.py

test-integrations: test-marl test-benchmarl test-agilerl

## Compile every numba kernel ahead (python -m coverage_env.warmup)
warmup: setup
	$(PY) -m coverage_env.warmup

## Print the folder the compiled kernels are cached in (the same one plain python uses)
cache-dir:
	@$(PY) -m coverage_env.warmup --print-cache-dir

## Remove the compiled kernels (every source digest's folder)
clean-cache:
	@dir="$$($(PY) -m coverage_env.warmup --print-cache-dir)" && test -n "$$dir" && rm -rf "$$dir" && echo "removed $$dir"

## The documentation site (Sphinx + MyST): docs/ pages + docstrings -> site/, warnings are errors
DOCS_VENV ?= .venv-docs
$(DOCS_VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(DOCS_VENV)
	$(DOCS_VENV)/bin/python -m pip install --quiet -c constraints.txt -e '.[docs,render]'
	touch $@

docs: $(DOCS_VENV)/.installed
	$(DOCS_VENV)/bin/python docs/gen_gallery.py
	$(DOCS_VENV)/bin/sphinx-build -W --keep-going -q -b html docs site

## Build the docs, open the index and env pages in headless Chromium, check and keep screenshots
docs-check: docs
	$(DOCS_VENV)/bin/python docs/check_site.py site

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
	rm -rf $(VENV) $(RLLIB_VENV) $(LOWEST_VENV) $(MARL_VENV) $(BENCHMARL_VENV) $(AGILERL_VENV) $(DOCS_VENV) site .numba_cache .pytest_cache .mypy_cache
