"""A real ``prefect server start`` on a free loopback port, in its own process group, for the
tests that need one API shared by several processes (the UI test, the Dask cluster test)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import psutil

SERVER_START_S = 180  # a cold start (database migrations) on 2 busy cores


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get_json(url: str):
    with urllib.request.urlopen(url, timeout=10) as response:
        return json.loads(response.read() or b"null")


def post_json(url: str, body: dict):
    request = urllib.request.Request(
        url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


@contextlib.contextmanager
def prefect_server(tmp_path: Path):
    """Yield (api_url, env, processes); on exit stop the server's whole process group and
    assert none of its processes survived."""
    port = free_port()
    api = f"http://127.0.0.1:{port}/api"
    env = dict(os.environ)
    env.update(
        PREFECT_HOME=str(tmp_path / "prefect-home"),
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        PREFECT_SERVER_UI_SHOW_PROMOTIONAL_CONTENT="false",
        PREFECT_UI_API_URL=api,
    )
    env.pop("PREFECT_API_URL", None)
    log = tmp_path / "server.log"
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "prefect",
            "server",
            "start",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        env=env,
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: stopped as one below
    )
    family: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            try:
                get_json(f"{api}/health")
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    text = log.read_text(errors="replace")[-2000:]
                    raise RuntimeError(
                        f"prefect server did not start on port {port}:\n{text}"
                    ) from None
                time.sleep(1)
        root = psutil.Process(server.pid)
        family = [root, *root.children(recursive=True)]
        yield api, dict(env, PREFECT_API_URL=api), family
    finally:
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait(timeout=10)
    _gone, alive = psutil.wait_procs(family, timeout=15)
    assert not alive, f"server processes survived: {[p.pid for p in alive]}"
