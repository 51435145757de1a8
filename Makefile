# Every target creates and uses the local virtual environment by itself (.venv, or VENV=path).
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.mixdepth-installed
ARGS ?=
# The folders that lint checks and format rewrites: the package, its experiment scripts and the tests.
LINT_PATHS := mixdepth experiments tests

.PHONY: help venv train eval sweep test test-full bench lint format clean reproduce-synthetic

help:  ## List the targets
	@grep -E '^[a-zA-Z_-]+:.*?## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*?## "}; {printf "  make %-20s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -e ".[dev,nyu]"
	@touch $(STAMP)

venv: $(STAMP)  ## Create .venv and install mixdepth with its dev tools

train: $(STAMP)  ## Train + evaluate the mixture model on the built-in synthetic data (CPU, minutes)
	$(PY) -m mixdepth.cli.train experiment=synthetic_cpu $(ARGS)

eval: $(STAMP)  ## Evaluate a checkpoint: make eval ARGS="ckpt_path=logs/train/runs/.../checkpoints/best.ckpt"
	$(PY) -m mixdepth.cli.eval $(ARGS)

sweep: $(STAMP)  ## Multirun over decoder x mode x model on synthetic data (CPU preset)
	$(PY) -m mixdepth.cli.train -m experiment=synthetic_cpu decoder=md2,hrdepth mode=M,S,MS model=mixture,baseline $(ARGS)

test: $(STAMP)  ## Fast test suite (what CI runs)
	$(PY) -m pytest -q $(ARGS)

test-full: $(STAMP)  ## All tests including the slow end-to-end ones
	$(PY) -m pytest -q -m "slow or not slow" $(ARGS)

bench: $(STAMP)  ## Benchmarks: loss and training-step time, mixture vs baseline (writes bench_results/*.json)
	$(PY) -m mixdepth.cli.bench $(ARGS)

reproduce-synthetic: $(STAMP)  ## The sharper-boundaries claim at synthetic scale (CPU, <= 1 h): runs, tables, figures
	$(PY) -m mixdepth.cli.reproduce $(ARGS)

lint: $(STAMP)  ## ruff check and format check
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/ruff format --check $(LINT_PATHS)

format: $(STAMP)  ## Apply ruff formatting and fixes
	$(VENV)/bin/ruff format $(LINT_PATHS)
	$(VENV)/bin/ruff check --fix $(LINT_PATHS)

clean:  ## Remove the virtual environment, caches and run outputs
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info logs bench_results
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
