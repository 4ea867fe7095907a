"""Shared fixtures: a seeded rng, small meshes, a temporary warehouse, a real Prefect harness."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flows  # noqa: F401  (configures Prefect's environment before Prefect is imported)

# ------------------------------------------------------------------ GL tests (`render` marker)

# Fixtures whose tests render (the shared renderer, or a warehouse built by the real flow,
# which renders its scenes): their tests are `render` tests without a marker of their own.
RENDER_FIXTURES = {"renderer", "tiny_warehouse"}
GL_PROBE_TIMEOUT_S = 120  # a cold EGL start with Mesa takes a few seconds; a hang is a failure

_GL_PROBE = "from da2_tasks.scenes.render import check_gl\ncheck_gl()\n"


def _gl_unavailable() -> str | None:
    """Why offscreen GL fails on this machine (one line), or None when it works.

    Run in a subprocess: a failed EGL/OSMesa start cannot be retried in the same process, and
    the probe must not leave a GL context in the test process.
    """
    try:
        done = subprocess.run(
            [sys.executable, "-c", _GL_PROBE],
            capture_output=True,
            text=True,
            timeout=GL_PROBE_TIMEOUT_S,
            env={**os.environ, "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "egl")},
        )
    except subprocess.TimeoutExpired:
        return f"creating an offscreen GL context took over {GL_PROBE_TIMEOUT_S} s"
    if done.returncode == 0:
        return None
    lines = [line for line in done.stderr.strip().splitlines() if line.strip()]
    return lines[-1] if lines else f"GL probe exited with {done.returncode}"


def pytest_collection_modifyitems(config, items):
    """Skip the `render` tests, with the reason, where no EGL/OSMesa context can be created."""
    for item in items:
        if RENDER_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.render)
    render_items = [item for item in items if item.get_closest_marker("render")]
    if not render_items:
        return
    reason = _gl_unavailable()  # probed once per session, only when a render test is selected
    if reason is None:
        return
    skip = pytest.mark.skip(reason=f"no offscreen OpenGL (EGL/OSMesa) on this machine: {reason}")
    for item in render_items:
        item.add_marker(skip)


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
    # A fresh PREFECT_HOME starts its own ephemeral API server; on a loaded machine (shared
    # cores) that can take longer than Prefect's 20 s default.
    env.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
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


# Every committed query must be run by some test: ``run_query`` logs each name it runs to the
# file named by DA2_QUERY_LOG (subprocesses inherit it); after a whole-suite run, a committed
# query that no test ran fails the session.


def pytest_configure(config):
    import tempfile

    from da2_tasks.store.queries import QUERY_LOG_ENV

    log = Path(tempfile.mkdtemp(prefix="da2-queries-")) / "queries.log"
    log.touch()
    os.environ[QUERY_LOG_ENV] = str(log)
    config.stash[_QUERY_LOG] = log


_QUERY_LOG = pytest.StashKey[Path]()


def pytest_sessionfinish(session, exitstatus):
    from da2_tasks.store.queries import query_names

    config = session.config
    whole_suite = (
        not config.option.keyword
        and not config.option.markexpr
        and all(
            Path(arg).resolve() == (Path(config.rootpath) / "tests").resolve()
            for arg in config.args
        )
    )
    if exitstatus != 0 or not whole_suite or _QUERY_LOG not in config.stash:
        return
    ran = set(config.stash[_QUERY_LOG].read_text().split())
    missing = sorted(set(query_names()) - ran)
    if missing:
        reporter = config.pluginmanager.get_plugin("terminalreporter")
        message = f"committed queries that no test ran: {', '.join(missing)}"
        if reporter is not None:
            reporter.write_line(message, red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
