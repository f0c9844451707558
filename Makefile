# Everything here sets up its own virtual environment in .venv, installed from the committed
# lock (requirements.lock: every package at an exact version, checked against its hashes).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
RUN_LOCK := requirements-run.lock
PIP_TOOLS := pip-tools==7.7.0

.PHONY: run test bench lock wheel clean

# A new lock or pyproject rebuilds the environment from nothing, so no package survives from
# an earlier lock. The project itself is installed without its dependencies (they came from
# the lock) and without build isolation (the build backend, setuptools, is locked too).
$(STAMP): $(LOCK) pyproject.toml research/pyproject.toml
	$(PYTHON) -m venv --clear $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check --require-hashes --no-deps -r $(LOCK)
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
		-e . -e research
	touch $(STAMP)

## lock: resolve every dependency (pyproject's ranges, all extras, the build backend) and
## write requirements.lock with hashes, keeping the locked versions that still fit, then
## requirements-run.lock: the same versions for the runtime dependencies alone (what a lab
## installs beside the wheel). Run it after changing a dependency in pyproject.toml and commit
## the three files. `make lock UPGRADE=1` takes the newest releases inside the ranges instead.
lock:
	$(PYTHON) -m venv --clear .venv-lock
	.venv-lock/bin/pip install --quiet --disable-pip-version-check $(PIP_TOOLS)
	.venv-lock/bin/pip-compile --quiet --generate-hashes --allow-unsafe --all-extras \
		--all-build-deps --strip-extras --no-emit-index-url --no-emit-find-links \
		$(if $(UPGRADE),--upgrade) --output-file $(LOCK) pyproject.toml
	.venv-lock/bin/pip-compile --quiet --generate-hashes --allow-unsafe --build-deps-for wheel \
		--strip-extras --no-emit-index-url --no-emit-find-links --constraint $(LOCK) \
		--output-file $(RUN_LOCK) pyproject.toml
	rm -rf .venv-lock

## run: the daemon drives the simulated RunBot up track #1 in real time with the
## efference-copy body controller (w = 0.05) for 20 s (`runbot ctl status` from another
## terminal talks to it), then draws its log
run: $(STAMP)
	$(BIN)/runbot run --board 'sim://?track=1' --w 0.05 --duration 20 --log-dir logs \
		--note "make run" --tag source=make
	$(BIN)/runbot log list logs --tag source=make | tail -1
	$(BIN)/runbot log plot "$$(ls -t logs/run-*.mcap | head -1)" -o logs/run.png

## test: lint, type check, then the whole test suite
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/pytest -n 2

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

## wheel: dist/runbot_hw-VERSION-py3-none-any.whl, built with the locked setuptools; a lab PC
## installs it beside requirements-run.lock and runs `runbot service install` (docs/service.md)
wheel: $(STAMP)
	rm -rf build  # setuptools would put a stale build/ (a removed module too) into the wheel
	$(BIN)/pip wheel --quiet --disable-pip-version-check --no-deps --no-build-isolation -w dist .

clean:
	rm -rf $(VENV) .venv-lock build dist *.egg-info
