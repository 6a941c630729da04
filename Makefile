# `make demo` and `make test` work on a fresh machine with only python3, pip and gcc.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
NP      ?= 2
export NUMBA_NUM_THREADS = 1

.PHONY: setup demo test bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml analysis/pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ./analysis -e '.[mpi,test]'
	touch $@

# The main job: a small demo campaign on the embedded default configuration.
demo: setup
	$(BIN)/mpiexec -n $(NP) $(BIN)/rvlp run jobs/demo.toml
	$(BIN)/rvlp status runs/demo
	$(BIN)/rvlp-analyze report runs/demo

test: setup
	$(BIN)/python -m pytest -q tests

bench: setup
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache
