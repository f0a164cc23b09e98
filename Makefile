# VSL Lab: the two quick-start commands are `make serve` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
SERVE_STAMP := $(VENV)/.installed-serve
TEST_STAMP := $(VENV)/.installed-test
NPM_CI := npm ci --prefix frontend_static --ignore-scripts --no-audit --no-fund --loglevel=error

.PHONY: serve test test-slow test-busy lint bench experiments clean

# What serving needs: the package with its run-time dependencies, and the dashboard's browser
# libraries (npm's dependencies, not the devDependencies such as ESLint).
$(SERVE_STAMP): pyproject.toml frontend_static/package-lock.json
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	$(NPM_CI) --omit=dev
	touch $(SERVE_STAMP)

# What the tests, lint, benchmarks and experiments need besides: the test extras and ESLint.
$(TEST_STAMP): pyproject.toml frontend_static/package-lock.json
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(NPM_CI)
	touch $(TEST_STAMP) $(SERVE_STAMP)

# ESLint (a devDependency in the dashboard's lock file) for `make lint` and `make test`.
ESLINT := frontend_static/node_modules/.bin/eslint
$(ESLINT): frontend_static/package-lock.json
	$(NPM_CI)
	touch $(ESLINT)

# The lab server on 127.0.0.1:8000 (API docs at /docs), the 3D viewer on 127.0.0.1:8080.
serve: $(SERVE_STAMP)
	$(BIN)/vsl-lab db upgrade
	$(BIN)/vsl-lab serve

# pytest-xdist: one worker per core (PYTEST_WORKERS=N to change); a module whose tests share a
# module-scoped server, emulator or cluster runs on one worker, and the fleet tests one after
# the other on one worker, beside the rest (tests/conftest.py groups them).
PYTEST_WORKERS ?= auto
PYTEST := $(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadgroup

test: $(TEST_STAMP) $(ESLINT)
	$(BIN)/ruff check backend tests experiments benchmarks
	$(BIN)/mypy
	npm --prefix frontend_static run lint
	$(PYTEST) --durations=20 -m "not slow"

test-slow: $(TEST_STAMP)
	$(PYTEST) -m slow

# The fast suite of `make test` with two CPU-bound processes beside it (a loaded machine).
test-busy: $(TEST_STAMP)
	@$(BIN)/python -c 'while True: pass' & a=$$!; \
	 $(BIN)/python -c 'while True: pass' & b=$$!; \
	 trap 'kill $$a $$b 2>/dev/null' EXIT INT TERM; \
	 $(PYTEST) --durations=20 -m "not slow"

lint: $(TEST_STAMP) $(ESLINT)
	$(BIN)/ruff check backend tests experiments benchmarks
	$(BIN)/mypy
	npm --prefix frontend_static run lint

bench: $(TEST_STAMP)
	$(BIN)/python benchmarks/bench_sim.py
	$(BIN)/python benchmarks/bench_planning.py
	$(BIN)/python benchmarks/bench_safety.py
	$(BIN)/python benchmarks/bench_server.py
	$(BIN)/python benchmarks/bench_estop_load.py
	$(BIN)/python benchmarks/bench_dashboard.py
	$(BIN)/python benchmarks/bench_store.py
	$(BIN)/python benchmarks/bench_dask.py
	$(BIN)/python benchmarks/bench_identify.py

experiments: $(TEST_STAMP)
	MPLBACKEND=Agg $(BIN)/python experiments/01_motion_test.py --sensitivity
	MPLBACKEND=Agg $(BIN)/python experiments/02_impact_test.py --calibrate --fit --sensitivity
	MPLBACKEND=Agg $(BIN)/python experiments/03_calibration.py
	MPLBACKEND=Agg $(BIN)/python experiments/04_second_contact.py
	MPLBACKEND=Agg $(BIN)/python experiments/05_tradeoff_campaign.py
	MPLBACKEND=Agg $(BIN)/python experiments/06_contact_identification.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
