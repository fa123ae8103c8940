# Set-up and everyday commands.  Every target creates the virtual environment on first use,
# from the pinned versions in requirements.lock, so a fresh machine needs only Python 3.11+.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out

.PHONY: run drop test test-all lint format typecheck bench clean

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c requirements.lock -e '.[dev,gym,rl,dask,export]'
	touch $(STAMP)

## The main job, with defaults: train, evaluate, map and report (about 12.5 minutes on 2 quiet cores: see README, Quick start).
run: $(STAMP)
	$(BIN)/hopper reproduce --out $(OUT)/reproduce

## A single drop under Raibert's controller, with a strobe picture (seconds).
drop: $(STAMP)
	$(BIN)/hopper simulate --controller raibert --body-angle 0.3 --hip-angle -0.6 \
		--out $(OUT)/drop --strobe $(OUT)/drop/strobe.png

## The default test run (fast tests; slow ones are marked and skipped).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

## Everything, including the slow tests.
test-all: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 -m ''

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts

format: $(STAMP)
	$(BIN)/ruff format src tests benchmarks scripts
	$(BIN)/ruff check --fix src tests benchmarks scripts

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_simulator.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
