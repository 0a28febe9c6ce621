# The two commands a fresh machine needs: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint venv clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch==2.13.0 is pinned first so pip takes the CPU build that lies on this machine's disk.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/fieldbci demo

test: $(STAMP)
	$(BIN)/ruff check fieldbci tests
	$(BIN)/mypy
	# Both cores: pytest-xdist, three workers on the two cores (a worker waiting on a wall-clock trial,
	# a subprocess or a port leaves CPU that the third takes: session 17, nearly the same tests in
	# 25.5 min at 182 % CPU against 31.4 min with two, that run beside some profiling; session 18,
	# with one torch thread per process and the byte-compiled tree, 20.5 min, 2366 CPU s). Every port is
	# a free one (drawn at random outside the OS's port-0 range where a client binds it later).
	# loadgroup: tests go to whichever worker is free, except a module marked xdist_group, whose tests
	# share one worker so that its module-scoped flight is flown once (split, both workers flew it).
	# Byte-compile the project and its tests first: where PYTHONDONTWRITEBYTECODE is set (as on these
	# machines) no process writes a .pyc, so each of the suite's `fieldbci` subprocesses, trial vehicles
	# and workers compiled the project's ~190 modules from source again (0.4-0.5 CPU s per start).
	$(BIN)/python -m compileall -q fieldbci tests >/dev/null
	$(BIN)/python -m pytest -q -n 3 --dist loadgroup --durations=25 tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check fieldbci tests
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build *.egg-info
