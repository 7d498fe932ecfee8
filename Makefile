# Two entry points: `make demo` (the main job) and `make test` (`make test-all`: its slow tests too). Each
# creates .venv and installs the project with every extra into it, at the exact versions of the lock
# (constraints.txt), when that has not happened yet (or pyproject.toml or the lock changed since).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
INSTALLED := $(VENV)/.installed
LOCK := constraints.txt
export MUJOCO_GL ?= egl

.PHONY: demo env-demo test test-all lint bench-env bench-smoke clean

$(INSTALLED): pyproject.toml $(LOCK)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c $(LOCK) -e ".[all,test]"
	touch $(INSTALLED)

demo: $(INSTALLED)
	$(PY) examples/rime_demo.py --run-dir runs/demo-$$(date +%Y%m%d-%H%M%S)

env-demo: $(INSTALLED)
	$(PY) examples/env_demo.py

# `make test`: every test not marked slow (pyproject.toml's addopts say -m 'not slow'; tests/conftest.py
# lists the slow ones), on a worker per core up to 4 (pytest-xdist). Tests that share a module's fixture
# run on one worker (--dist loadgroup, the groups set in tests/conftest.py). `make test-all`: every test,
# the slow ones too. TEST_WORKERS=1 make test runs on one core.
TEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); [ $$n -gt 4 ] && n=4; echo $$n)
PYTEST := $(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup

test: $(INSTALLED)
	$(VENV)/bin/ruff check .
	$(PYTEST)

test-all: $(INSTALLED)
	$(VENV)/bin/ruff check .
	$(PYTEST) -m 'slow or not slow'

lint: $(INSTALLED)
	$(VENV)/bin/ruff check .

bench-env: $(INSTALLED)
	$(PY) benchmarks/env_overhead.py --out benchmarks/results/env_overhead.json

bench-smoke: $(INSTALLED)
	$(VENV)/bin/pbrl-bench run --sweep benchmarks/sweeps/smoke.toml && $(VENV)/bin/pbrl-bench report /tmp/pbrl_smoke

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
