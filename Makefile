# Two commands: `make demo` (the main job on a shipped agent) and `make test` (the suite).
# Both create .venv if it is missing and install the project into it first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-robust-rl
PYTEST_WORKERS ?= 2

.PHONY: install demo test test-all bench lint docs clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[dev,plots]"
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/robust-rl sweep eval/demo.yaml --out runs/demo --workers 2
	$(VENV)/bin/robust-rl report runs/demo

test: $(STAMP)
	$(PY) -m pytest -q -n $(PYTEST_WORKERS)

test-all: $(STAMP)
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) -m "expensive or not expensive"

bench: $(STAMP)
	$(PY) benchmarks/las_cost.py

docs: $(STAMP)
	$(VENV)/bin/mkdocs build --strict   # the site, into runs/site/ (tests/test_docs.py builds it too)

lint: $(STAMP)
	$(VENV)/bin/ruff check robust_rl tests benchmarks

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
