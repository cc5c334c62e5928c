# Quickstart targets: `make demo` runs the project's main job (the comparison, python -m train.compare on
# train/specs/demo.toml; its report goes to runs/demo, which git ignores: results/ is the full study's),
# `make test` the whole test suite; `make test-fast` the tests that start no SUMO and train nothing.
# Both create .venv on first use. The CPU build of torch is installed before anything pulls torch in.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install demo test test-fast test-sumo19 bench sumo19 screenshots report
BENCH_VENV := .venv-bench
SUMO19_VENV := .venv-sumo19

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test,render,sweep,resco]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) -m train.compare

# Every committed study result made again by its registered command (results/index.toml; hours: the comparison
# alone is 30 min; SUMO 1.9.2 installed first for the results that run it; the timing and external ones are
# left out, named they run), then the docs check (docs/numbers.toml). `python -m train.report --check` is the check alone.
report: $(STAMP) $(SUMO19_VENV)/.installed
	$(PY) -m train.report all --check

# On every core (pytest-xdist); the tests of one xdist_group (Ray's, the study's) stay on one worker.
XDIST := -n auto --dist loadgroup

test: $(STAMP)
	$(PY) -m pytest -q $(XDIST)

test-fast: $(STAMP)
	$(PY) -m pytest -q $(XDIST) -m "not slow"

# Speed measurements (not tests): the estimator against filterpy, the env against a bare
# libsumo loop and against sumo-rl, which gets a venv of its own so it cannot disturb .venv.
$(BENCH_VENV)/.installed:
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install -q sumo-rl==1.4.5 eclipse-sumo libsumo
	touch $@

bench: $(STAMP) $(BENCH_VENV)/.installed
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) benchmarks/estimator.py
	$(PY) benchmarks/env_throughput.py --network both --sumo-rl-python $(BENCH_VENV)/bin/python

# SUMO 1.9.2, the version RESCO was tested with (docs/resco.md): only its `sumo` binary is used, through
# EnvConfig.sumo_binary (--sumo-binary $(SUMO19_VENV)/bin/sumo), which drives it over TraCI.
$(SUMO19_VENV)/.installed:
	$(PYTHON) -m venv $(SUMO19_VENV)
	$(SUMO19_VENV)/bin/python -m pip install -q eclipse-sumo==1.9.2
	touch $@

sumo19: $(SUMO19_VENV)/.installed

# The tests that run SUMO 1.9.2 (tests/test_sumo19.py and the sumo19 specs of tests/test_sweep.py); make test runs
# them too once .venv-sumo19 exists, and skips them, saying so, before. .ci/run installs it first.
test-sumo19: $(STAMP) $(SUMO19_VENV)/.installed
	$(PY) -m pytest -q $(XDIST) -k sumo19 tests/test_sumo19.py tests/test_sweep.py

# docs/figures' pictures of the frame, the human window and sumo-gui (python -m envs.screenshots: needs Xvfb)
screenshots: $(STAMP)
	$(PY) -m envs.screenshots --out docs/figures
