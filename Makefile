# trajcheck: `make demo` runs the main job, `make test` runs the tests. Both create .venv and
# install what is missing first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# torch is installed on its own first so that the rest resolves against it. On CPU-only
# machines point this at a CPU build, e.g.
#   make test TORCH_SPEC="torch --index-url https://download.pytorch.org/whl/cpu"
# (the default pin matches the CPU wheel kept on this project's build machines).
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.trajcheck-installed
# `make demo` needs the package alone (no test tools, no Ray, no baselines): its own, lighter
# install, skipped where `make test`'s full one is already there.
DEMO_STAMP := $(VENV)/.trajcheck-demo-installed

.PHONY: install demo test lint format bench clean

# The venv and torch, first, for both installs.
define venv_and_torch
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install --quiet $(TORCH_SPEC)
endef

$(STAMP): pyproject.toml
	$(venv_and_torch)
	$(PY) -m pip install --quiet -e ".[dev,ray,baselines,physics]"
	touch $@

$(DEMO_STAMP): pyproject.toml
	$(venv_and_torch)
	test $(STAMP) -nt pyproject.toml || $(PY) -m pip install --quiet -e .
	touch $@

install: $(STAMP)

demo: $(DEMO_STAMP)
	$(VENV)/bin/trajcheck demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

bench: $(STAMP)
	$(PY) -m pytest tests/benchmarks -s -q -p no:cacheprovider -o addopts=""

clean:
	rm -rf $(VENV) build *.egg-info
