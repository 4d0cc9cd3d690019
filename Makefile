# jaxloc: `make run` (install + default experiment), `make test`, `make bench`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install run test bench lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(PY) -m experiments.run $(ARGS)

# Two pytest workers (pytest-xdist): the suite is dominated by XLA compilation, which
# is mostly single-threaded, so two processes use both cores; work stealing keeps the
# long end-to-end tests from piling up on one worker. `make test WORKERS=0` runs in
# one process.
WORKERS ?= 2

test: $(STAMP)
	$(PY) -m pytest tests -n $(WORKERS) --dist worksteal $(ARGS)

bench: $(STAMP)
	$(PY) -m experiments.bench $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check jaxloc experiments tests

clean:
	rm -rf $(VENV) outputs multirun bench.json
