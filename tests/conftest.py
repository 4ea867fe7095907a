"""Shared fixtures: a seeded rng, small meshes, a temporary warehouse, a real Prefect harness."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import flows  # noqa: F401  (configures Prefect's environment before Prefect is imported)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def prefect_harness(tmp_path_factory):
    """A real, temporary Prefect server and database for the whole session."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=60):
        yield


@pytest.fixture
def warehouse(tmp_path) -> Path:
    return tmp_path / "warehouse"


def write_mesh(path: Path, mesh) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(str(path))
    return path


@pytest.fixture
def isolated_prefect_env(tmp_path):
    """Environment for `da2` subprocesses: their own Prefect home (own ephemeral server)."""
    env = dict(os.environ)
    env["PREFECT_HOME"] = str(tmp_path / "prefect-home")
    env.pop("PREFECT_API_URL", None)
    return env
