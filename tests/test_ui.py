"""The Prefect UI as users see it: a real server, the tiny preset run against it, the flow-run
page loaded in headless Chromium; the run's name and its summary artifact are on the page, and
the server leaves no process behind."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import psutil
import pytest

from flows.artifacts import ARTIFACT_KEY

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SERVER_START_S = 120  # a cold `prefect server start` (migrations, UI build copy) on 2 busy cores
VIRTUAL_TIME_MS = 20_000  # Chromium's virtual time budget for the JS app to fetch and render


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str):
    with urllib.request.urlopen(url, timeout=10) as response:
        return json.loads(response.read() or b"null")


def _post(url: str, body: dict):
    request = urllib.request.Request(
        url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


def _dump_dom(url: str, profile: Path) -> str:
    proc = subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={profile}",
            f"--virtual-time-budget={VIRTUAL_TIME_MS}",
            "--dump-dom",
            url,
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    return proc.stdout


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_flow_run_page_shows_run_and_artifact(tmp_path):
    port = _free_port()
    api = f"http://127.0.0.1:{port}/api"
    env = dict(os.environ)
    env.update(
        PREFECT_HOME=str(tmp_path / "prefect-home"),
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        PREFECT_SERVER_UI_SHOW_PROMOTIONAL_CONTENT="false",
        PREFECT_UI_API_URL=api,
    )
    env.pop("PREFECT_API_URL", None)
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
        stdout=(tmp_path / "server.log").open("wb"),
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: stopped as one below
    )
    family: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            try:
                _get(f"{api}/health")
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    log = (tmp_path / "server.log").read_text(errors="replace")[-2000:]
                    pytest.fail(f"prefect server did not start on port {port}:\n{log}")
                time.sleep(1)
        root = psutil.Process(server.pid)
        family = [root, *root.children(recursive=True)]

        run_env = dict(env, PREFECT_API_URL=api)
        warehouse = tmp_path / "wh"
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "flows.cli",
                "dataset",
                "--preset",
                "tiny",
                "--limit",
                "2",
                "--warehouse",
                str(warehouse),
            ],
            env=run_env,
            capture_output=True,
            text=True,
            timeout=600,
            cwd=Path(__file__).resolve().parents[1],
        )
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]

        runs = _post(f"{api}/flow_runs/filter", {"limit": 5, "sort": "START_TIME_DESC"})
        assert runs, "the server recorded no flow run"
        run = runs[0]
        artifacts = _post(
            f"{api}/artifacts/filter",
            {"artifacts": {"flow_run_id": {"any_": [run["id"]]}, "key": {"any_": [ARTIFACT_KEY]}}},
        )
        assert artifacts, f"flow run {run['name']} has no {ARTIFACT_KEY!r} artifact"
        assert "grasp pairs" in artifacts[0]["data"]

        page = _dump_dom(f"http://127.0.0.1:{port}/runs/flow-run/{run['id']}", tmp_path / "c1")
        assert run["name"] in page, f"run name {run['name']!r} not on the flow-run page"
        # The artifact's own page: its key, its rendered markdown, and the run it belongs to.
        detail = _dump_dom(
            f"http://127.0.0.1:{port}/artifacts/artifact/{artifacts[0]['id']}", tmp_path / "c2"
        )
        assert ARTIFACT_KEY in detail, "artifact key not on the artifact page"
        assert "grasp pairs" in detail, "the artifact's rendered markdown is not on its page"
        assert run["name"] in detail, "the artifact page does not name its flow run"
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
