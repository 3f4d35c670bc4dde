# Set-up is part of every target: the first run makes .venv and installs evofleet into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := schemas coordinator workers memo_store robot_agents evofleet

.PHONY: up test check bytecode clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# An editable install leaves the sources uncompiled, and where PYTHONDONTWRITEBYTECODE is set
# every process of a fleet would compile them again at start; compileall skips what is current.
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q $(PACKAGES) benchmarks

up: bytecode
	$(BIN)/evofleet up --task reaching --env A --workers 2 --seed 1

test: bytecode
	$(BIN)/python -m pytest -q

check: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
