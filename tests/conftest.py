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


@pytest.fixture(scope="session")
def tiny_warehouse(tmp_path_factory, prefect_harness) -> Path:
    """A warehouse built once per session by the real dataset flow (tiny preset: 6 objects,
    150 grasps, ≤ 300 pairs and 1 scene each, RealSense intrinsics).

    Shared by every test that only reads a warehouse: never change it in place — copy it
    (``shutil.copytree``) first.
    """
    from da2_tasks.config import load_config
    from flows.pipeline import run_dataset

    root = tmp_path_factory.mktemp("tiny") / "warehouse"
    summary = run_dataset(root, load_config("tiny"))
    assert summary["n_failed"] == 0, summary["failures"]
    return root
