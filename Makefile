# sma-lab: every target sets up .venv itself (once; later runs only check it is current).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PORT   ?= 8888
# the notebook `make lab` opens: the student copy (instructors: NOTEBOOK=notebooks/00_start_here.ipynb)
NOTEBOOK ?= student/00_start_here.ipynb
JOBS   ?= 2
# Jupyter refuses to run as root unless told; containers and CI machines often are root.
ROOT_ARGS := $(if $(filter 0,$(shell id -u)),--allow-root)

.PHONY: lab test reproduce bench student site clean-venv setup

setup: $(STAMP)

# The install goes through uv (from PyPI, into the venv): the same packages and versions as pip
# resolves, in under a minute instead of 2.5 on a new machine (which counts in a fresh clone's
# `make test`); pip does it where uv cannot be had. --compile-bytecode as pip does: where
# PYTHONDONTWRITEBYTECODE is set, nothing compiles the .pyc files later, and every kernel would
# compile its imports from source (the grading tests took 2.5x as long).
INSTALL = $(BIN)/python -m uv pip install --python $(BIN)/python --quiet --compile-bytecode
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet uv || true
	$(INSTALL) -e ".[dev,cluster,fast]" || $(BIN)/python -m pip install --quiet -e ".[dev,cluster,fast]"
	@touch $(STAMP)

lab: $(STAMP)
	$(BIN)/jupyter lab --ip=127.0.0.1 --port=$(PORT) \
	  --ServerApp.root_dir=. $(ROOT_ARGS) $(LAB_ARGS) $(NOTEBOOK)

# The notebooks (the longest runs) go first and idle workers steal queued tests, so the long
# runs do not end up queued behind each other at the end.
# One BLAS thread per process: the tests run two workers and their notebook kernels on two cores,
# and OpenBLAS's spinning threads on a busy machine made the small SVDs and solves 5-10x slower
# (notebook 04's rank table: 8 s alone, 78 s beside another notebook, 8 s again with one thread).
test: $(STAMP)
	$(BIN)/ruff check sma_lab tests conftest.py
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(BIN)/python -m pytest -n $(JOBS) --dist worksteal --durations=25 --nbmake notebooks tests

reproduce: $(STAMP)
	$(BIN)/sma-lab reproduce --out results

bench: $(STAMP)
	$(INSTALL) -e ".[dev,cluster,fast,bench]" || $(BIN)/python -m pip install --quiet -e ".[dev,cluster,fast,bench]"
	$(BIN)/sma-lab bench --out benchmarks/results

student: $(STAMP)
	$(BIN)/sma-lab student --src notebooks --out student

site: $(STAMP)
	$(BIN)/sma-lab site --src notebooks --out site

clean-venv:
	rm -rf $(VENV)
