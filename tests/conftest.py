"""Shared fixtures (a seeded rng, a temporary warehouse, a real Prefect harness, the session's
tiny warehouse), the markers a test gets from the fixtures it uses, and the committed-query gate.

Helpers that tests share are in ``tests/helpers.py``: a test module never imports another.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flows  # noqa: F401  (configures Prefect's environment before Prefect is imported)

# ------------------------------------------------------------------ markers from fixtures

# A test's markers follow from its whole fixture closure (``item.fixturenames``), so a module
# fixture built on one of these fixtures passes its marker on, and a new test needs nothing.
# `slow`: the fixture runs the real flows — a Prefect server for the session, the dataset flow
# with rendering and training on the tiny preset — so its tests cost seconds to minutes.
SLOW_FIXTURES = {"prefect_harness", "tiny_warehouse"}
# `render`: the shared renderer, or a warehouse built by the real flow, which renders its scenes.
RENDER_FIXTURES = {"renderer", "tiny_warehouse"}
# pytest-timeout's limit for a `slow` test (the ini's `timeout` is every other test's): the
# first user of ``tiny_warehouse`` also builds it, minutes on two shared cores.
SLOW_TIMEOUT_S = 1800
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
    """Mark the tests of ``SLOW_FIXTURES`` `slow` (with the longer timeout) and those of
    ``RENDER_FIXTURES`` `render`; skip the `render` tests, with the reason, where no EGL/OSMesa
    context can be created."""
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        if SLOW_FIXTURES & fixtures:
            item.add_marker(pytest.mark.slow)
        if RENDER_FIXTURES & fixtures:
            item.add_marker(pytest.mark.render)
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))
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


# ------------------------------------------------------------------ the committed-query gate

# Every committed query must be run by some test. The suite wraps the query API's two entry
# points for the whole session (``run_query``, and ``stored_result`` when it finds an answer),
# in the test process: after a whole-suite run, a committed query that no test ran fails the
# session. A query a test runs only in a `da2` subprocess does not count; run it in-process too.
_QUERIES_RUN: set[str] = set()


def _gate_the_query_api() -> None:
    from da2_tasks.store import queries

    run_query, stored_result = queries.run_query, queries.stored_result

    def logged_run_query(con, name, **params):
        table = run_query(con, name, **params)
        _QUERIES_RUN.add(name)
        return table

    def logged_stored_result(root, name, **params):
        path = stored_result(root, name, **params)
        if path is not None:
            _QUERIES_RUN.add(name)
        return path

    wrappers = {id(run_query): logged_run_query, id(stored_result): logged_stored_result}
    # Modules imported later take the wrappers from ``queries``; those already imported hold the
    # originals under their own names (``from ... import run_query``): rebind them too.
    for module in list(sys.modules.values()):
        for attr, value in list(getattr(module, "__dict__", {}).items()):
            if callable(value) and id(value) in wrappers:
                setattr(module, attr, wrappers[id(value)])


def pytest_configure(config):
    _gate_the_query_api()


# Under pytest-xdist (``make test`` runs ``-n``) each worker is a process of its own: a worker
# hands the queries its tests ran to the controller, which gates the union of them.
@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    _QUERIES_RUN.update(getattr(node, "workeroutput", {}).get("queries_run", ()))


def pytest_sessionfinish(session, exitstatus):
    from da2_tasks.store.queries import query_names

    config = session.config
    if hasattr(config, "workeroutput"):  # an xdist worker: the controller gates
        config.workeroutput["queries_run"] = sorted(_QUERIES_RUN)
        return
    whole_suite = (
        not config.option.keyword
        and not config.option.markexpr
        and all(
            Path(arg).resolve() == (Path(config.rootpath) / "tests").resolve()
            for arg in config.args
        )
    )
    if exitstatus != 0 or not whole_suite or config.option.collectonly:
        return
    missing = sorted(set(query_names()) - _QUERIES_RUN)
    if missing:
        reporter = config.pluginmanager.get_plugin("terminalreporter")
        message = f"committed queries that no test ran: {', '.join(missing)}"
        if reporter is not None:
            reporter.write_line(message, red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
