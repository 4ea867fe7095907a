"""``--runner process`` (flows/runners.py) and the temporary server's CA file (flows/server.py):
the two per-task costs of Prefect's process pool cut, without changing what workers get."""

from __future__ import annotations

import re
import ssl
from pathlib import Path

from prefect import flow, task
from prefect.context import SettingsContext, serialize_context
from prefect.settings import PREFECT_API_REQUEST_TIMEOUT, temporary_settings


@task
def _worker_settings(index: int) -> tuple[int, float]:
    from prefect.settings import PREFECT_API_REQUEST_TIMEOUT

    return index, PREFECT_API_REQUEST_TIMEOUT.value()


def test_process_runner_gives_workers_the_settings_of_each_submit(prefect_harness):
    """Settings serialised once per settings object: tasks submitted under other settings
    (``temporary_settings`` replaces the object) get those, never a stale copy; results in
    order; Prefect's own serialisation back in place after every submit."""
    from flows.runners import ProcessRunner

    original = SettingsContext.serialize

    @flow(task_runner=ProcessRunner(max_workers=2))
    def settings_seen() -> list[tuple[int, float]]:
        first = [_worker_settings.submit(i) for i in range(3)]
        with temporary_settings(updates={PREFECT_API_REQUEST_TIMEOUT: 123.0}):
            second = [_worker_settings.submit(i) for i in range(3, 5)]
        assert SettingsContext.serialize is original
        return [f.result() for f in first + second]

    default = PREFECT_API_REQUEST_TIMEOUT.value()
    assert default != 123.0
    seen = settings_seen()
    assert seen == [(0, default), (1, default), (2, default), (3, 123.0), (4, 123.0)]
    assert SettingsContext.serialize is original


def test_the_memo_serialises_exactly_as_prefect_does(prefect_harness):
    from flows.runners import ProcessRunner

    runner = ProcessRunner(max_workers=1)
    expected = serialize_context()["settings_context"]
    with runner._settings_serialised_once():
        once = serialize_context()["settings_context"]
        again = serialize_context()["settings_context"]
        with temporary_settings(updates={PREFECT_API_REQUEST_TIMEOUT: 77.0}):
            changed = serialize_context()["settings_context"]
    assert once == expected and again is once  # recorded, and equal to Prefect's own
    assert changed != once and changed == _unmemoised_under(77.0)


def _unmemoised_under(timeout: float) -> dict:
    with temporary_settings(updates={PREFECT_API_REQUEST_TIMEOUT: timeout}):
        return serialize_context()["settings_context"]


def test_the_plain_http_ca_file_holds_one_loadable_certificate(tmp_path, monkeypatch):
    """The temporary server's clients load a one-certificate CA file instead of a bundle of
    ~150 (each client made per task in a process worker loaded the bundle: ~23 ms)."""
    from flows.server import _plain_http_ca_file

    monkeypatch.setenv("PREFECT_HOME", str(tmp_path / "home"))
    path = _plain_http_ca_file()
    assert path is not None and path.startswith(str(tmp_path / "home"))
    text = Path(path).read_text(encoding="ascii")
    assert len(re.findall("-----BEGIN CERTIFICATE-----", text)) == 1
    context = ssl.create_default_context(cafile=path)
    assert len(context.get_ca_certs()) == 1
    assert _plain_http_ca_file() == path  # written once, then reused


def test_a_server_of_your_own_keeps_your_certificate_settings():
    """With PREFECT_API_URL set (your server, perhaps HTTPS) nothing but the URL is passed on."""
    from prefect.settings import PREFECT_API_SSL_CERT_FILE, PREFECT_API_URL

    from flows.server import prefect_api

    yours = "https://prefect.example.org/api"
    before = PREFECT_API_SSL_CERT_FILE.value()
    with temporary_settings(updates={PREFECT_API_URL: yours}), prefect_api() as env:
        assert env == {"PREFECT_API_URL": yours}
        assert PREFECT_API_SSL_CERT_FILE.value() == before


def test_da2_dataset_chooses_processes_and_a_task_per_object_from_the_measured_size():
    """``da2 dataset`` without --runner/--tasks: threads and a task per stage below
    PROCESSES_FROM_OBJECTS objects, processes and a task per object from there on; what was
    given is kept, and the other flag follows it."""
    from flows.runners import AUTO, PROCESSES_FROM_OBJECTS, choose_execution

    few, many = PROCESSES_FROM_OBJECTS - 1, PROCESSES_FROM_OBJECTS

    def choice(n: int, runner: str = AUTO, tasks: str = AUTO):
        return choose_execution(n, runner, tasks, 2)

    assert (choice(few).runner, choice(few).tasks) == ("thread", "stage")
    assert (choice(many).runner, choice(many).tasks) == ("process", "object")
    assert (choice(1).runner, choice(6327).runner) == ("thread", "process")
    assert choice(many, runner="thread").tasks == "stage"
    assert choice(few, runner="process").tasks == "object"
    assert choice(many, runner="dask").tasks == "object"
    assert choice(many, tasks="stage").runner == "thread"
    assert (choice(few, tasks="object").runner, choice(many, tasks="object").runner) == (
        "thread",
        "process",
    )
    asked = choice(many, "thread", "object")
    assert (asked.runner, asked.tasks) == ("thread", "object") and "as asked" in asked.line()
    line = choice(many).line()
    assert line.startswith(f"{many} objects, --runner process --tasks object --workers 2 (")
    assert "chosen" in line


def test_the_run_size_is_the_sources_a_run_ingests(tmp_path):
    from da2_tasks.config import load_config
    from da2_tasks.objects.procedural import CATEGORIES
    from flows.runners import count_sources

    assert count_sources(None, load_config("default")) == 2 * len(CATEGORIES)
    assert count_sources(None, load_config("tiny")) == 6  # its --limit
    (tmp_path / "a.obj").write_text("v 0 0 0\n")
    (tmp_path / "b.stl").write_text("solid\n")
    (tmp_path / "notes.txt").write_text("not a mesh\n")
    assert count_sources(tmp_path, load_config("default")) == 2
    assert count_sources(tmp_path, load_config("default", limit=1)) == 1
