# Everything here sets up its own virtual environment in .venv from PyPI.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

## run: the simulated RunBot walks up track #1 with the efference-copy body controller
## (w = 0.05); prints the outcome, writes the MCAP log and a PNG
run: $(STAMP)
	$(BIN)/runbot sim --track 1 --w 0.05 --duration 30 --plot logs/sim-walk.png

## test: lint, type check, then the whole test suite
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/pytest

## bench: the benchmarks (a few minutes); results go into docs/benchmarks.md by hand
bench: $(STAMP)
	$(BIN)/python benchmarks/bench_pipeline.py
	$(BIN)/python benchmarks/bench_sim.py
	$(BIN)/python benchmarks/bench_writer_child.py
	$(BIN)/python benchmarks/sim_checks.py
	$(BIN)/python benchmarks/bench_loop.py
	$(BIN)/python benchmarks/bench_replay_train.py
	$(BIN)/python benchmarks/bench_serial.py
	$(BIN)/python benchmarks/bench_usbdux.py

clean:
	rm -rf $(VENV) build *.egg-info
