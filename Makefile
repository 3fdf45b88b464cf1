# Two entry points for a fresh machine; each creates .venv and installs what it needs.
PY ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: sim test lint

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PY) -m venv $(VENV)
	$(VENV)/bin/pip install -q -U pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $(STAMP)

## The main job: closed-loop exploration of the default world in the simulator; writes out/sim/.
sim: $(STAMP)
	$(VENV)/bin/monospheres sim --out out/sim

## The test suite (what CI runs). The daemon flight tests run in a process of their own: in one
## process with the rest of the suite their first flight sometimes never moves (not understood yet).
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest -q --deselect tests/daemon/test_daemon_flight.py
	$(VENV)/bin/python -m pytest -q tests/daemon/test_daemon_flight.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .
