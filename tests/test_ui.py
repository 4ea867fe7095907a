"""The Prefect UI as users see it: a real server, the tiny preset run against it, the flow-run
page loaded in headless Chromium; the run's name and its summary artifact are on the page, and
the server leaves no process behind."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flows.artifacts import ARTIFACT_KEY
from tests.prefect_server import post_json, prefect_server

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
VIRTUAL_TIME_MS = 20_000  # Chromium's virtual time budget for the JS app to fetch and render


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
    with prefect_server(tmp_path) as (api, run_env, _family):
        port = api.split(":")[2].split("/")[0]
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

        runs = post_json(f"{api}/flow_runs/filter", {"limit": 5, "sort": "START_TIME_DESC"})
        assert runs, "the server recorded no flow run"
        run = runs[0]
        artifacts = post_json(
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
    # prefect_server checked on exit that no server process survived
