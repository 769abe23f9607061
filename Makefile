# fare-patrol: `make demo` and `make test` work on a fresh machine (they create .venv).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: demo dist test test-install test-all check lint format typecheck layers shape docs test-fast test-slow bench map clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/fare-patrol demo --out out/demo

# the whole suite, real-map (slow) runs included; only the benchmark-sized sweeps are left out
test: $(STAMP) check
	$(BIN)/python -m pytest -m "not extended and not install" $(PYTEST_ARGS)

# sdist + wheel in dist/, reproducible for a given SOURCE_DATE_EPOCH (default: the last commit)
SOURCE_DATE_EPOCH ?= $(shell git log -1 --format=%ct 2>/dev/null || echo 0)
dist: $(STAMP)
	rm -rf dist
	SOURCE_DATE_EPOCH=$(SOURCE_DATE_EPOCH) $(BIN)/python -m build --outdir dist .
	SOURCE_DATE_EPOCH=$(SOURCE_DATE_EPOCH) $(BIN)/python .ci/normalize_sdist.py dist/*.tar.gz
	$(BIN)/python -m twine check --strict dist/*

# the robot install as a new user does it: build sdist + wheel (reproducibly), twine check,
# install the wheel into a fresh venv outside the checkout, run plan/demo/report/init-robot
test-install: $(STAMP)
	$(BIN)/python -m pytest -m install tests/install $(PYTEST_ARGS)

test-all: $(STAMP) check
	$(BIN)/python -m pytest -m "not install" $(PYTEST_ARGS)

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow and not extended and not install" $(PYTEST_ARGS)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m "slow and not extended and not install" $(PYTEST_ARGS)

check: lint typecheck layers shape

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# mypy reads the fare_patrol namespace from a tree of links to the source folders (it cannot
# follow setuptools' editable-install import hook); errors name the real files
TYPEROOT := $(VENV)/typecheck
typecheck: $(STAMP)
	mkdir -p $(TYPEROOT)/fare_patrol
	for pkg in daemon planner sim; do ln -sfn $(CURDIR)/$$pkg $(TYPEROOT)/fare_patrol/$$pkg; done
	MYPYPATH=$(TYPEROOT) $(BIN)/mypy -p fare_patrol.planner -p fare_patrol.daemon -p fare_patrol.sim

layers: $(STAMP)
	$(BIN)/python .ci/check_layers.py

shape: $(STAMP)
	$(BIN)/python .ci/check_shape.py

docs: $(STAMP)
	$(BIN)/python .ci/import_graph.py

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

map: $(STAMP)
	$(BIN)/python -m fare_patrol.planner.sitegen --seed 7 --out configs/maps/recycling_yard

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
