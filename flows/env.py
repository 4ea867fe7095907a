"""Process environment for Prefect, set before Prefect is imported.

Prefect keeps its state (the ephemeral server's database, logs, settings) inside the project,
with analytics off. A ``PREFECT_API_URL`` already set (a running ``prefect server start``) is
honoured, so runs appear in that UI.
"""

from __future__ import annotations

import os
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent


def configure_prefect_env() -> None:
    os.environ.setdefault("PREFECT_HOME", str(PROJECT_ROOT / ".prefect"))
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    # INFO reaches the API (the UI shows each run's log); the console shows warnings only,
    # the CLI prints its own progress lines.
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "INFO")
    os.environ.setdefault("PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL", "WARNING")
    # The ephemeral server (a subprocess stopped at exit) logs a CancelledError traceback per
    # task-run event still queued when it stops; the run itself is complete. A dedicated
    # server (`make ui`) keeps running, so nothing is lost there.
    os.environ.setdefault("PREFECT_SERVER_LOGGING_LEVEL", "CRITICAL")
    # Tasks keep their results only where we say (the warehouse's cache folder).
    os.environ.setdefault("PREFECT_RESULTS_PERSIST_BY_DEFAULT", "false")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


configure_prefect_env()
