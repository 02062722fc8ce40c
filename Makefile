# `make demo` and `make test` work on a fresh machine: they create (or reuse) .venv and install what is missing.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.vvlaps-installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test test-fast lint bench assets install clean octo-selfcheck

$(BIN)/python:
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "vvlaps needs Python >= 3.11; set PYTHON=python3.11")'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# torch: the on-disk CPU wheel, unless the venv already has a torch (e.g. a CUDA build on a GPU machine).
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -c 'import torch' 2>/dev/null || $(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $@

install: $(STAMP)

# The shipped "weak" compact VLA (the one meant for planning experiments) under VLA, VLAPS and V-VLAPS.
DEMO_ARGS ?= --policy compact:libero_object_weak --suite libero_object --task 7 --init-state 0 --budget 60
demo: $(STAMP)
	mkdir -p demo  # vvlaps writes the files it is given, never the folders above them
	$(BIN)/vvlaps compare $(DEMO_ARGS) --video demo/vvlaps_libero_object_t7_i0.mp4 --out demo/compare.json --trees demo/trees
	$(BIN)/vvlaps view demo/trees/vvlaps --out demo/trees/vvlaps/index.html

# One pytest worker per core, at most 4, a test file per worker (its module fixtures build each env once): on
# 2 cores 13 min instead of 20 (the simulator, the renderer and the tiny VLAs are single-threaded).
test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/python -m pytest -q -n auto --maxprocesses 4 --dist loadfile --durations=15

# The tests that need no LIBERO env and no long setup (the search on tests/fakes/bandit.py, tree, sampler, suites,
# errors): about a minute on 2 cores. `make test` runs these and the `sim` and `slow` ones.
test-fast: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/python -m pytest -q -m "not sim and not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/sim_throughput.py
	$(BIN)/python benchmarks/policy_latency.py
	$(BIN)/python benchmarks/search_throughput.py

# Rebuild the shipped compact-VLA bundles from scratch (hours on 2 cores; see scripts/build_assets.sh).
assets: $(STAMP)
	PATH=$(CURDIR)/$(BIN):$$PATH ./scripts/build_assets.sh

# The Octo adapter against the real Octo code, in the venv where Octo is installed as docs/octo.md says
# (VENV=path/to/that/venv if it is not .venv). Not part of `make test`: CI has no Octo.
OCTO_SELFCHECK_ARGS ?=
octo-selfcheck:
	$(BIN)/python scripts/octo_selfcheck.py $(OCTO_SELFCHECK_ARGS)

clean:
	rm -rf $(VENV) demo benchmarks/results
