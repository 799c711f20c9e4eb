# Two entry points, both self-contained on a fresh clone (see README):
#   make bench   install into .venv, then run the quick benchmark (the main job)
#   make test    install into .venv, then run the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= runs/quick

.PHONY: install bench test
install: $(VENV)/.installed

# torch 2.13.0 first: it is a CPU build on this machine's disk; the pyproject range accepts it.
$(VENV)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[test,ray]"
	touch $@

bench: install
	$(BIN)/dacph compare --quick --task pendulum --out $(OUT)

# one pytest-xdist worker per core (at most 4), a test file to a worker (tests/conftest.py)
test: install
	$(BIN)/python -m pytest -n auto --maxprocesses 4 --dist loadfile
