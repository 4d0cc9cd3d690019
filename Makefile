# jaxloc: `make run` (install + default experiment), `make test` (`test-slow`, `test-all`), `make bench`, `make report`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The exact versions the numbers were produced with; pyproject.toml gives only bounds.
CONSTRAINTS := .ci/constraints.txt

.PHONY: install run test test-slow test-all bench report lint docs clean

# One environment for everything: the library editable, with the experiments, benchmark
# and test dependencies (the `dev` extra), each at its version in $(CONSTRAINTS).
$(STAMP): pyproject.toml $(CONSTRAINTS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c $(CONSTRAINTS) -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(PY) -m experiments.run $(ARGS)

# Two pytest workers (pytest-xdist): the suite is dominated by XLA compilation, which
# is mostly single-threaded, so two processes use both cores. Each test file runs in one
# worker (--dist loadfile): its module fixtures, and the eager operations of its shapes,
# compile once instead of in both workers. `make test WORKERS=0` runs in one process.
# XLA's CPU compiler (jax 0.10.2) now and then crashes a worker with a segmentation fault
# while it compiles; a test whose worker crashed is run again, up to twice, in a fresh
# worker (pytest-rerunfailures; tests/_crash_reruns.py lets it reschedule under loadfile).
# Only crashes are rerun: a test that fails is a failure.
# The suite includes the docstring examples (tests/test_doctests.py) and the README's code
# blocks (tests/test_readme.py). Tests marked `slow` (end-to-end experiment runs, whole
# pipelines, anything that compiles for more than a few seconds) are left out of
# `make test`, which runs lint first and then the rest in under 10 minutes; `make
# test-slow` runs only them, `make test-all` everything in one run. CI (.ci/run) runs
# `make test`, then `make test-slow`.
WORKERS ?= 2
PYTEST := $(PY) -m pytest tests -n $(WORKERS) --dist loadfile \
	--reruns 2 --only-rerun "crashed while running"

test: $(STAMP) lint
	$(PYTEST) -m "not slow" $(ARGS)

test-slow: $(STAMP)
	$(PYTEST) -m slow $(ARGS)

test-all: $(STAMP) lint
	$(PYTEST) $(ARGS)

bench: $(STAMP)
	$(PY) -m experiments.bench $(ARGS)

# Rerun the experiments the docs quote (papers/*/runs.yaml; RUNS="name ..." for some of
# them), keep their metrics in papers/results/, and rewrite the docs' numbers from them.
report: $(STAMP)
	$(PY) -m experiments.report run $(RUNS)
	$(PY) -m experiments.report write

# ruff's rules (pyproject.toml: undefined names included, the jaxtyping dimension names
# declared as builtins) and its formatter, in check mode.
lint: $(STAMP)
	$(VENV)/bin/ruff check jaxloc experiments tests
	$(VENV)/bin/ruff format --check jaxloc experiments tests

# The API reference, generated from the docstrings by pdoc (Google style) into docs/api/
# (open docs/api/index.html; not committed). pdoc cannot evaluate the jaxtyping strings of
# NamedTuple fields (it shows them as written): that one kind of warning is silenced.
docs: $(STAMP)
	rm -rf docs/api
	$(PY) -W "ignore:Error parsing type annotation ForwardRef:UserWarning" -m pdoc \
		--docformat google --output-directory docs/api jaxloc

clean:
	rm -rf $(VENV) outputs multirun bench.json build dist
