"""The Prefect API a run reports to: the one at ``PREFECT_API_URL``, or a temporary server.

Prefect's own temporary server is stopped by an ``atexit`` hook, which never runs when its
owner is killed (``kill -9``): each killed ``da2`` left a ~230 MB server behind, and each Dask
worker started its own. Here the temporary server is started by the run itself, with
``PR_SET_PDEATHSIG`` (Linux: the kernel sends SIGKILL to the server when the thread that
started it dies, however it dies), and its URL is put in the environment of the run, so
process-pool and Dask workers report to the same API instead of starting their own.

At the start of a run, flow runs of the same warehouse still marked 'Running' (their process
was killed: the run holds the warehouse lock, so no live run can be writing) are set to
'Crashed', so the UI shows what happened.

The temporary server speaks plain HTTP on 127.0.0.1, so its clients never check a certificate;
yet every Prefect API client loads a CA bundle when it is made (``PREFECT_API_SSL_CERT_FILE``,
else certifi's ~150 certificates: ~23 ms), and a process-pool worker makes new clients for every
task run — ~0.1 s of CPU per task, 0.9 s per object at the default preset (bench/RESULTS.md,
"The flow at scale"). For the temporary server only, the setting names a one-certificate file
(the first of certifi's; ~0.5 ms to load). A server of your own (``PREFECT_API_URL``, perhaps
HTTPS) keeps your certificate settings.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import signal
import sys
from collections.abc import Callable, Iterator

from prefect.server.api.server import SubprocessASGIServer
from prefect.settings import PREFECT_API_SSL_CERT_FILE, PREFECT_API_URL, temporary_settings

PR_SET_PDEATHSIG = 1  # linux/prctl.h
SERVER_START_TIMEOUT_S = 60  # a cold start (database migrations) takes ~5-15 s


def _die_with_parent() -> None:  # pragma: no cover - runs in the child, before exec
    """preexec_fn of the server: SIGKILL when the parent thread exits (Linux only)."""
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


class _OwnedServer(SubprocessASGIServer):
    """Prefect's temporary server process, tied to the life of the process that started it."""

    def _run_uvicorn_command(self):
        """Prefect's own command line (``SubprocessASGIServer``), started with the death
        signal set (Prefect's Popen takes no ``preexec_fn``)."""
        import os
        import subprocess

        import prefect
        from prefect.settings import get_current_settings

        env = {
            **os.environ,
            "PREFECT_UI_ENABLED": "0",
            "PREFECT__SERVER_EPHEMERAL": "1",
            "PREFECT__SERVER_FINAL": "1",
            **get_current_settings().to_environment_variables(exclude_unset=True),
        }
        args = [sys.executable, "-m", "uvicorn", "--app-dir", str(prefect.__module_path__.parent)]
        args += ["--factory", "prefect.server.api.server:create_app", "--host", "127.0.0.1"]
        args += ["--port", str(self.port), "--log-level", "error", "--lifespan", "on"]
        linux = sys.platform.startswith("linux")
        return subprocess.Popen(args, env=env, preexec_fn=_die_with_parent if linux else None)


@contextlib.contextmanager
def prefect_api(on_start: Callable[[str], None] | None = None) -> Iterator[dict[str, str]]:
    """The API to report to; yields the environment variables workers need to report there.

    on_start : told (one line) when a temporary server is being started
    """
    if PREFECT_API_URL.value():  # a running server, or a test harness's (a setting)
        yield {"PREFECT_API_URL": PREFECT_API_URL.value()}
        return
    if on_start is not None:
        on_start(
            "starting a temporary Prefect server for this run (a few seconds; set "
            "PREFECT_API_URL to report to a running one, e.g. `make ui`)"
        )
    # One per process (Prefect's singleton per port); stopped at exit by Prefect's atexit hook,
    # after the run's log and event workers have drained — or by the death signal.
    server = _OwnedServer(port=None)
    server.start(timeout=SERVER_START_TIMEOUT_S)
    updates = {PREFECT_API_URL: server.api_url}
    ca_file = _plain_http_ca_file()
    if ca_file is not None:  # whatever SSL_CERT_FILE says: no TLS to this server
        updates[PREFECT_API_SSL_CERT_FILE] = ca_file
    with temporary_settings(updates=updates):
        yield {setting.name: str(value) for setting, value in updates.items()}


def _plain_http_ca_file() -> str | None:
    """A CA file of one certificate for the clients of the temporary plain-HTTP server (the
    module docstring says why), written once into ``PREFECT_HOME``; None if it cannot be."""
    import os
    import re
    from pathlib import Path

    import certifi

    home = Path(os.environ.get("PREFECT_HOME", Path.cwd() / ".prefect"))
    target = home / "plain-http-api-ca.pem"
    try:
        if not target.is_file():
            bundle = Path(certifi.where()).read_text(encoding="ascii")
            first = re.search(
                r"-----BEGIN CERTIFICATE-----.+?-----END CERTIFICATE-----\n", bundle, re.S
            )
            if first is None:
                return None
            home.mkdir(parents=True, exist_ok=True)
            temporary = target.with_suffix(f".{os.getpid()}.tmp")
            temporary.write_text(first.group(0), encoding="ascii")
            temporary.replace(target)
    except OSError:
        return None
    return str(target)


def mark_crashed_runs(warehouse: str) -> list[str]:
    """Set 'Crashed' on dataset flow runs of ``warehouse`` still 'Running' (killed runs).

    Call only while holding the warehouse lock. Returns the ids marked.
    """
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        FlowFilter,
        FlowFilterName,
        FlowRunFilter,
        FlowRunFilterState,
        FlowRunFilterStateType,
    )
    from prefect.client.schemas.objects import StateType
    from prefect.states import Crashed

    marked = []
    with get_client(sync_client=True) as client:
        runs = client.read_flow_runs(
            flow_filter=FlowFilter(name=FlowFilterName(any_=["dataset"])),
            flow_run_filter=FlowRunFilter(
                state=FlowRunFilterState(type=FlowRunFilterStateType(any_=[StateType.RUNNING]))
            ),
        )
        for run in runs:
            if (run.parameters or {}).get("warehouse") != warehouse:
                continue
            client.set_flow_run_state(
                run.id,
                Crashed(message="its process was killed mid-run (found by the next run)"),
                force=True,
            )
            marked.append(str(run.id))
    return marked
