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
	# Both cores: pytest-xdist, tests spread over two workers (ports are the OS's, so they cannot clash);
	# loadgroup: tests go to whichever worker is free, except a module marked xdist_group, whose tests
	# share one worker so that its module-scoped flight is flown once (split, both workers flew it).
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=25 tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check fieldbci tests
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build *.egg-info
