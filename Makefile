# The two commands of the README:
#   make demo   set up (venv + dependencies) and run the main job on the simulated crane
#   make test   set up and run the whole test suite (ruff, mypy, pytest, README snippets), then
#               the control and sim tests once more bounds-checked (NUMBA_BOUNDSCHECK=1, fresh cache)
# Each creates .venv with the Python 3.11 found on the machine and installs what it needs.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench setup clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[canopen,dask,dev]'
	$(VENV)/bin/robocrane cache warm
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/robocrane demo

test: $(STAMP)
	test -x /usr/bin/chromium || (apt-get update -qq && apt-get install -y -qq chromium)
	$(PY) -m pytest
	@echo "bounds-checked: the control and sim tests again with NUMBA_BOUNDSCHECK=1 in a fresh kernel cache"
	tmp=$$(mktemp -d) && NUMBA_BOUNDSCHECK=1 NUMBA_CACHE_DIR=$$tmp $(PY) -m pytest -q tests/control tests/sim; \
	  status=$$?; rm -rf $$tmp; exit $$status

bench: $(STAMP)
	$(VENV)/bin/robocrane bench

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
