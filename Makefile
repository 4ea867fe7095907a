# Two commands on a fresh machine: `make dataset` and `make test`. Each creates or refreshes
# .venv from the committed pins (requirements.lock), then runs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat requirements.lock pyproject.toml | sha256sum | cut -c1-12)

export PREFECT_HOME := $(CURDIR)/.prefect
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export PREFECT_SERVER_UI_SHOW_PROMOTIONAL_CONTENT := false
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup dataset test test-fast stats bench ui clean-warehouse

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

# Pack changed shards into the compacted files the views read (every run does it at its end).
.PHONY: compact
compact: setup
	$(BIN)/da2 compact
