"""Process environment for Prefect, set before Prefect is imported.

``flows/__init__.py`` calls ``configure_prefect_env`` when the package is first imported, so every
``flows`` module (each imports Prefect) sees it, whatever the import order. Prefect keeps its
state (the ephemeral server's database, logs, settings) in ``.prefect/`` of the working
directory unless ``PREFECT_HOME`` says otherwise (the Makefile points it into the checkout),
with analytics off. A ``PREFECT_API_URL`` already set (a running ``prefect server start``) is
honoured, so runs appear in that UI. Only defaults are set: the caller's environment wins.
"""

from __future__ import annotations

import os
from pathlib import Path

PREFECT_DEFAULTS: dict[str, str] = {
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    # INFO reaches the API (the UI shows each run's log, tracebacks included); the console
    # shows none of it: the CLI prints its own progress lines, one line per failed task and one
    # per fault (flows/cli/faults.py) — a failed task's traceback on the console was a wall.
    "PREFECT_LOGGING_LEVEL": "INFO",
    "PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL": "CRITICAL",
    # The ephemeral server (a subprocess stopped at exit) logs a CancelledError traceback per
    # task-run event still queued when it stops; the run itself is complete. A dedicated
    # server (`make ui`) keeps running, so nothing is lost there.
    "PREFECT_SERVER_LOGGING_LEVEL": "CRITICAL",
    # Tasks keep their results only where we say (the warehouse's cache folder).
    "PREFECT_RESULTS_PERSIST_BY_DEFAULT": "false",
    # The UI's promotional pop-up covers the runs page.
    "PREFECT_SERVER_UI_SHOW_PROMOTIONAL_CONTENT": "false",
    "PYOPENGL_PLATFORM": "egl",
    # The server records task-run states from events one database transaction per event by
    # default: ~27 ms of server CPU per task while tasks run (bench/bench_flow_scale.py), a
    # fifth of the 2 cores at DA² scale. Batches of up to 100, flushed every second, cut it to
    # ~10 ms; the UI sees a task's state at most a second later, and stopping the server
    # flushes what is pending (checked: every task run recorded).
    "PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_BATCH_SIZE": "100",
    "PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_READ_BATCH_SIZE": "100",
    "PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_FLUSH_INTERVAL": "1",
}


def configure_prefect_env() -> None:
    """Set Prefect's defaults in ``os.environ`` (existing values are kept)."""
    os.environ.setdefault("PREFECT_HOME", str(Path.cwd() / ".prefect"))
    for name, value in PREFECT_DEFAULTS.items():
        os.environ.setdefault(name, value)
