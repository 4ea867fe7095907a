# Two commands on a fresh machine: `make dataset` and `make test`. Each creates or refreshes
# .venv from the committed pins (requirements.lock), then runs.
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help
MAKEFLAGS += --warn-undefined-variables --no-builtin-rules

PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat requirements.lock pyproject.toml | sha256sum | cut -c1-12)

export PREFECT_HOME := $(CURDIR)/.prefect
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export PREFECT_SERVER_UI_SHOW_PROMOTIONAL_CONTENT := false
# `make ui`'s server records task-run states in batches, as the CLI's temporary server does
# (flows/env.py says why: ~27 → ~10 ms of server CPU per task)
export PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_BATCH_SIZE := 100
export PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_READ_BATCH_SIZE := 100
export PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_FLUSH_INTERVAL := 1
export PYOPENGL_PLATFORM ?= egl

.PHONY: help setup dataset test test-fast stats bench ui lint docs format typecheck clean-warehouse train evaluate reach-figure

# `make` alone lists the targets: every target with a `## text` comment on its line.
help:
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | sort \
		| awk 'BEGIN {FS = ":.*## "}; {printf "  %-16s %s\n", $$1, $$2}'

$(STAMP): requirements.lock pyproject.toml
	rm -f $(VENV)/.installed-*
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $@

setup: $(STAMP)  ## create or refresh .venv from requirements.lock

# The main job: the embedded procedural set into warehouse/ (cached: a re-run executes no task).
dataset: setup  ## build the default dataset into warehouse/ (cached)
	$(BIN)/da2 dataset

# The suite runs in TEST_WORKERS processes (pytest-xdist): one process keeps one core busy
# (its tests, their da2 subprocesses and Prefect servers); a second worker uses the other.
# `make test TEST_WORKERS=0` runs it in this process alone (pdb, profiling).
TEST_WORKERS ?= 2

test: setup  ## run the whole test suite (TEST_WORKERS processes, default 2)
	$(BIN)/python -m pytest -n $(TEST_WORKERS)

test-fast: setup  ## run the tests not marked slow (TEST_WORKERS processes)
	$(BIN)/python -m pytest -n $(TEST_WORKERS) -m "not slow"

# Statistics report, figures, dataset card and manifest of warehouse/ into warehouse/reports/.
stats: setup  ## statistics report, figures, card and manifest into warehouse/reports/
	$(BIN)/da2 stats

bench: setup  ## benchmarks against their baselines (bench/RESULTS.md)
	$(BIN)/python bench/run_all.py

# The Prefect UI on http://127.0.0.1:4200; in another shell:
#   PREFECT_API_URL=http://127.0.0.1:4200/api make dataset
ui: setup  ## the Prefect UI on http://127.0.0.1:4200
	$(BIN)/prefect server start --host 127.0.0.1

# Everything under warehouse/ is built (nothing there is tracked): removing part of it (say, the
# tables but not manifest.json) would leave a warehouse whose next run reports damage.
clean-warehouse:  ## delete the built warehouse/ folder, all of it
	rm -rf warehouse

# Static checks, all run by .ci/run before the tests: ruff (lint + format), mypy, import layering,
# the generated docs (docs/tables.md) against the schemas they are generated from, and that
# no private name is used across modules in the library (.ci/private_imports.py).
lint: setup  ## ruff check, ruff format --check, mypy, lint-imports, private names, generated docs
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports
	$(BIN)/python .ci/private_imports.py
	$(BIN)/python docs/figures/make_tables.py --check

docs: setup  ## regenerate docs/tables.md from the schemas (make lint fails while it is stale)
	$(BIN)/python docs/figures/make_tables.py

format: setup  ## apply ruff's import sorting and formatting
	$(BIN)/ruff check --select I --fix .
	$(BIN)/ruff format .

typecheck: setup  ## mypy on da2_tasks/ and schemas/ (config in pyproject.toml)
	$(BIN)/mypy


# Dual-PointNetGPD on warehouse/ (tiny preset: CPU, minutes; cached), then its evaluation.
train: setup  ## train Dual-PointNetGPD (tiny preset) on warehouse/
	$(BIN)/da2 train --preset tiny

evaluate: setup  ## evaluate the latest model: predictions, metrics, figures
	$(BIN)/da2 evaluate

# Force-optimised payload of every pair of warehouse/ (table pair_physics; cached per object).
# `make dataset` solves it too, as a stage of the dataset flow.
.PHONY: physics
physics: setup  ## force-optimised payload of every pair (pair_physics)
	$(BIN)/da2 physics

# Simulated dual-gripper lifts (MuJoCo) of a stratified sample of pairs per object (opt-in).
.PHONY: lifts
lifts: setup  ## simulated dual-gripper lifts of a stratified sample (pair_lifts)
	$(BIN)/da2 lift

# The dual-arm layout figure (docs/figures/reach_layout.png) from the setup file.
reach-figure: setup  ## the dual-arm layout figure of docs/reach.md
	$(BIN)/python docs/figures/reach_layout.py

# Pack changed shards into the compacted files the views read (docs/warehouse.md).
.PHONY: compact
compact: setup  ## compact the warehouse's shards into sorted per-table files
	$(BIN)/da2 compact

# Issue 20: the learn preset's warehouse (112 objects × 3 scenes; test split 31 objects from 13
# categories), selection's own candidates labelled and lifted (cloud_pairs), and the figures of
# bench/RESULTS.md's "Learning and closed loop" section from the committed SQL.
LEARN_WAREHOUSE ?= warehouse-learn
.PHONY: learn-dataset cloud-pairs learn-results
learn-dataset: setup  ## the learn preset's dataset into warehouse-learn/ (cached per stage and object)
	$(BIN)/da2 dataset --preset learn --warehouse $(LEARN_WAREHOUSE)

cloud-pairs: learn-dataset  ## selection's candidates of every learn scene, labelled and lifted (cloud_pairs)
	$(BIN)/da2 cloud-pairs --preset learn --warehouse $(LEARN_WAREHOUSE)

learn-results: cloud-pairs  ## train, evaluate, closed loop on warehouse-learn/; bench/results/learn_results.md from the committed SQL
	$(BIN)/da2 train --preset learn --warehouse $(LEARN_WAREHOUSE)
	$(BIN)/da2 evaluate --warehouse $(LEARN_WAREHOUSE)
	$(BIN)/da2 closed-loop --preset learn --warehouse $(LEARN_WAREHOUSE)
	$(BIN)/python bench/learn_results.py --warehouse $(LEARN_WAREHOUSE) --out bench/results/learn_results.md

# Issue 20: the learn warehouse's latest model judged once on objects no setting was chosen on
# (preset fresh: 42 procedural objects of shape seed 1 × 3 scenes, none of the learn preset's);
# the weights travel as a `da2 export model` folder (docs/learning.md, "Fresh objects").
FRESH_WAREHOUSE ?= warehouse-fresh
.PHONY: fresh-closed-loop
fresh-closed-loop: setup  ## the learn warehouse's latest model in closed loop on fresh objects (warehouse-fresh/)
	$(BIN)/da2 dataset --preset fresh --warehouse $(FRESH_WAREHOUSE)
	$(BIN)/da2 export model --warehouse $(LEARN_WAREHOUSE) --overwrite out/learn-model
	$(BIN)/da2 closed-loop --preset fresh --warehouse $(FRESH_WAREHOUSE) --split all --checkpoint out/learn-model
