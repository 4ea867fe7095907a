# Two commands on a fresh machine: `make dataset` and `make test`. Each creates or refreshes
# .venv from the committed pins (requirements.lock), then runs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat requirements.lock pyproject.toml | sha256sum | cut -c1-12)

export PREFECT_HOME := $(CURDIR)/.prefect
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup dataset test test-fast stats bench ui clean-warehouse train evaluate

$(STAMP): requirements.lock pyproject.toml
	rm -f $(VENV)/.installed-*
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $@

setup: $(STAMP)

# The main job: the embedded procedural set into warehouse/ (cached: a re-run executes no task).
dataset: setup
	$(BIN)/da2 dataset

test: setup
	$(BIN)/python -m pytest

test-fast: setup
	$(BIN)/python -m pytest -m "not slow"

# Statistics report, figures, dataset card and manifest of warehouse/ into warehouse/reports/.
stats: setup
	$(BIN)/da2 stats

bench: setup
	$(BIN)/python bench/run_all.py

# The Prefect UI on http://127.0.0.1:4200; in another shell:
#   PREFECT_API_URL=http://127.0.0.1:4200/api make dataset
ui: setup
	$(BIN)/prefect server start --host 127.0.0.1

clean-warehouse:
	rm -rf warehouse/tables warehouse/meshes warehouse/sources warehouse/cache warehouse/clouds warehouse/reports warehouse/sweeps warehouse/exports warehouse/da2.duckdb

# Dual-PointNetGPD on warehouse/ (tiny preset: CPU, minutes; cached), then its evaluation.
train: setup
	$(BIN)/da2 train --preset tiny

evaluate: setup
	$(BIN)/da2 evaluate

# Force-optimised payload of every pair of warehouse/ (table pair_physics; cached per object).
# `make dataset` runs it too once the dataset flow calls flows.physics.submit_payload.
.PHONY: physics
physics: setup
	$(BIN)/da2 physics

# Simulated dual-gripper lifts (MuJoCo) of a stratified sample of pairs per object (opt-in).
.PHONY: lifts
lifts: setup
	$(BIN)/da2 lift
# The dual-arm layout figure of the README (docs/figures/reach_layout.png) from the setup file.
reach-figure: setup
	$(BIN)/python docs/figures/reach_layout.py
