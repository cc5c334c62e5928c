# Quickstart targets: `make demo` runs the project's main job, `make test` the whole test suite.
# Both create .venv on first use. The CPU build of torch is installed before anything pulls torch in.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install demo test bench

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) -m estimation.reproduce table1

test: $(STAMP)
	$(PY) -m pytest -q
