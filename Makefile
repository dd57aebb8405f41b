# Two commands on a fresh machine with Python >= 3.11 and pip:
#   make demo   set up .venv and run the main job on a small default
#   make test   set up .venv (with the dev/test extras) and run lint, format check, mypy, the
#               import contracts, the strict docs build and the tests
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
CORE := $(VENV)/.installed-core
DEV := $(VENV)/.installed-dev

.PHONY: demo test setup clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(CORE): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --no-compile -e .
	touch $(CORE)

$(DEV): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[dev,stl,ray,peers,video,docs]"
	touch $(DEV) $(CORE)

setup: $(DEV)

demo: $(CORE)
	$(BIN)/spt-dgpq reproduce --quick --out runs/quick

# pytest writes the package's bytecode even where the shell disables it: the tests' many
# subprocesses then import it compiled (a fresh clone's test run takes a minute less)
test: $(DEV)
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools
	$(BIN)/mypy src
	$(BIN)/lint-imports
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site
	PYTHONDONTWRITEBYTECODE= $(BIN)/pytest -q -n 2

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
