# VSL Lab: the two quick-start commands are `make serve` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve test test-slow lint bench experiments clean

$(STAMP): pyproject.toml frontend_static/package-lock.json
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	npm ci --prefix frontend_static --no-audit --no-fund --loglevel=error
	touch $(STAMP)

# ESLint (a devDependency in the dashboard's lock file) for `make lint` and `make test`.
ESLINT := frontend_static/node_modules/.bin/eslint
$(ESLINT): frontend_static/package-lock.json
	npm ci --prefix frontend_static --no-audit --no-fund --loglevel=error
	touch $(ESLINT)

# The lab server on 127.0.0.1:8000 (API docs at /docs), the 3D viewer on 127.0.0.1:8080.
serve: $(STAMP)
	$(BIN)/vsl-lab db upgrade
	$(BIN)/vsl-lab serve

test: $(STAMP) $(ESLINT)
	$(BIN)/ruff check backend tests experiments benchmarks
	$(BIN)/mypy
	npm --prefix frontend_static run lint
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(STAMP) $(ESLINT)
	$(BIN)/ruff check backend tests experiments benchmarks
	$(BIN)/mypy
	npm --prefix frontend_static run lint

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_sim.py
	$(BIN)/python benchmarks/bench_planning.py
	$(BIN)/python benchmarks/bench_safety.py
	$(BIN)/python benchmarks/bench_server.py
	$(BIN)/python benchmarks/bench_dashboard.py
	$(BIN)/python benchmarks/bench_store.py
	$(BIN)/python benchmarks/bench_dask.py

experiments: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python experiments/01_motion_test.py --sensitivity
	MPLBACKEND=Agg $(BIN)/python experiments/02_impact_test.py --calibrate --fit --sensitivity

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
