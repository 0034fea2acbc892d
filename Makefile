# softarm: two commands on a fresh machine with Python 3.11:
#   make demo   runs the main job on the built-in simulated arm
#   make test   lint, type check and the default test suite
# Python >= 3.11: python3.11 if present, else python3 (checked below).
PYTHON ?= $(shell command -v python3.11 >/dev/null 2>&1 && echo python3.11 || echo python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow lint bench clean clean-cache

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null || \
		{ echo "softarm needs Python >= 3.11 (found: $(PYTHON)); set PYTHON=..."; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,hardware]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/softarm pick-and-place --trials 50 --out runs/demo --force
	$(BIN)/softarm report runs/demo
	@echo "results in runs/demo: report.html (open it in a browser), metrics.json, figures/"

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy

# The tests paced by the wall clock (marker `realtime`) run alone, then the rest on
# TEST_WORKERS pytest-xdist workers. Either run fails on pytest's exit code 5 (no test).
TEST_WORKERS ?= 2

test: lint
	$(BIN)/python -m pytest -m "realtime and not slow" -q
	$(BIN)/python -m pytest -m "not realtime and not slow" -q -n $(TEST_WORKERS)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow -q

bench: $(STAMP)
	$(BIN)/softarm bench --out runs/bench --force
	cp runs/bench/metrics.json benchmarks/results/twin_speed.json

clean: clean-cache
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache

clean-cache:
	rm -rf $${XDG_CACHE_HOME:-$$HOME/.cache}/softarm
