# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test check lint typecheck pytest bench reliability clean

# One line per phase: the install takes a minute or more on a fresh machine, and pip --quiet is silent.
$(STAMP): pyproject.toml
	@echo "make: [1/3] creating the virtualenv $(VENV) with $(PYTHON)"
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@echo "make: [2/3] upgrading pip"
	$(BIN)/python -m pip install --quiet --upgrade pip
	@echo "make: [3/3] installing mtrr-kg and its dependencies (about a minute on a fresh machine)"
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)
	@echo "make: $(VENV) is ready"

# `make demo DEMO_ARGS="--http 127.0.0.1:8080"` serves the operator console during the demo.
demo: $(STAMP)
	@echo "make: running the demo (mtrr demo): stores in ./mtrr-demo"
	$(BIN)/mtrr demo $(DEMO_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check mtrr_kg tests benchmarks tools
	$(BIN)/ruff format --check mtrr_kg tests benchmarks tools

# mypy --strict-style on the library and the tests (the packages listed in pyproject.toml's [tool.mypy]).
typecheck: $(STAMP)
	$(BIN)/mypy -p mtrr_kg -p tests

pytest: $(STAMP)
	$(BIN)/pytest $(PYTEST_ARGS)

test: lint typecheck pytest

# The fast loop before a commit: lint, types, and the tests that need no server and take no seconds.
# Deselected: `real` (Mosquitto, PostgreSQL, MariaDB, Oxigraph, Virtuoso; tests/conftest.py marks every
# test using a server fixture), `slow` (fault injection, fuzzing) and `long` (whole-program runs, child
# processes, large inputs). `make test` runs them all.
CHECK_MARKERS := not real and not slow and not long
check: lint typecheck
	$(BIN)/pytest -q -m "$(CHECK_MARKERS)" --timeout 120 $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python -m benchmarks

# The long fault-injection and fuzzing runs (20+ crashes, 10,000+ fuzz cases); `make test` runs them small.
reliability: $(STAMP)
	MTRR_RELIABILITY=long $(BIN)/pytest -m slow $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache build dist
