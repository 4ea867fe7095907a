"""One way to run a flow against a warehouse, and the accounts every stage flow keeps.

Every command that runs a flow over a warehouse — ``da2 dataset`` (``run_dataset``), ``physics``,
``lift``, ``reach``, ``train``, ``evaluate``, ``closed-loop`` and the scheduled runs — goes
through ``run_in_warehouse``:

- **storage**: Prefect's result storage (the cache records) is ``<warehouse>/cache``, given to
  the flow as its ``result_storage``; Prefect passes the flow's result store to process-pool and
  Dask workers with the rest of the flow run's context, so every task of the run reads and
  writes its records there. Deleting the warehouse deletes its cache; two warehouses never share
  records.
- **the Prefect API**: ``PREFECT_API_URL`` when set, else a temporary server started for the run
  and tied to this process by the parent-death signal (``flows.server``): a ``kill -9`` of the
  command leaves no server behind.
- **the task runner**: the one given (processes, Dask), else a pool of
  ``config.DEFAULT_WORKERS`` threads — never Prefect's own default, whose thread pool is
  unbounded: every task of a closed loop or a cloud-pairs run was in flight at once, each
  holding its scene (cloud-pairs on the learn preset peaked at 16.6 GB).
- **nothing leaks**: the API's environment variables (which workers inherit) and settings are
  set for the duration of the run only; ``os.environ`` and Prefect's settings are as they were
  when it returns, whatever happened.

Inside a flow, ``Run`` keeps the accounts (``RunSummary``, the one summary type of every stage
flow): ``submit`` runs a task again (``refresh_cache``) unless every output it would write is on
disk, written by exactly its key (the shard *fingerprint*, ``flows.keys.outputs_intact``) and
not found damaged by the run's check of the manifest at its start (``check_files``: sizes,
footers and the hash of the files changed since the manifest was written; every file's hash
with ``repair``, what ``da2 verify`` suggests) — so a cache hit is never stale — and
``finished`` accounts each task as it finishes: its state (executed, cached, failed), one line
per failure; a task that failed because the disk is full stops the run (``stop_if_disk_full``).
Memory: a future is dropped once accounted (``completed``), and so are Prefect's own per-task
records in the flow process (``release``).

What a run says: ``progress`` prints a line on the console and logs it in the run's log; a
task's own line (``progress(line, stage=...)``) of a cache hit goes to the log only, and each
stage's hits are one console line when its tasks are accounted (``sample: 28 cached``). A run
started with ``echo=False`` (the γ-sweep's hidden dataset runs) prints none: its lines are in
its log. Every flow run is named and tagged by ``run_in_warehouse`` (``flows.labels``): the
command, the γ of a sweep run, the warehouse folder's name and the preset — ``dataset
warehouse (tiny)``, ``stats gamma-sweep γ=0.2 warehouse (tiny)`` — instead of Prefect's random
names.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import errno
import os
import queue
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prefect.context import FlowRunContext

from da2_tasks.config import DEFAULT_WORKERS
from da2_tasks.store.files import remove_abandoned_temp_files
from da2_tasks.store.refs import Artefact
from da2_tasks.store.warehouse import Warehouse, check_manifest
from flows.keys import outputs_intact, outputs_lost
from flows.labels import run_name

Say = Callable[[str], None]


@dataclass
class RunSummary:
    """What one flow run did: its task accounts and the figures of the stage that ran.

    Every stage flow returns one (as ``as_dict()``); each fills the figures it counts and leaves
    the others 0. ``outputs`` holds what a stage returns that is not a count (the trained model's
    row, the evaluated model's id, the closed loop's scenes); ``as_dict`` lays it beside the
    counts.
    """

    run_id: str = "local"
    stage: str = "dataset"
    n_found: int = 0  # source meshes found (before --limit)
    n_objects: int = (
        0  # objects rows this run wrote or kept (ok + rejected); objects a stage ran on
    )
    n_ok: int = 0
    n_rejected: int = 0  # rejected rows, duplicates and unreadable paths included
    n_duplicates: int = 0  # ... of which duplicates of another file
    n_tasks: int = 0
    n_executed: int = 0
    n_cached: int = 0
    n_failed: int = 0
    n_repaired: int = 0  # tasks run again because their outputs were damaged or missing
    n_grasps: int = 0
    n_pairs: int = 0
    n_scenes: int = 0  # scenes rendered (status 'ok'); scenes a stage ran on
    n_scenes_skipped: int = 0  # scenes of objects without a usable stable pose
    n_visible: int = 0  # (scene, pair) rows visible in both closing volumes
    n_usable: int = 0  # ... and free of the table
    n_feasible: int = 0  # pairs some contact forces hold (pair_physics.feasible)
    n_payload_ok: int = 0  # pairs whose force-optimised payload reaches physics.payload_kg
    n_reachable: int = 0  # (scene, pair) rows the arm setup can execute
    n_lifts: int = 0  # simulated lifts (pair_lifts rows)
    n_success: int = 0  # ... that held the object
    n_predictions: int = 0  # predictions rows of the evaluated model
    n_train: int = 0  # objects of the training split (the dataset run's ``splits``)
    n_val: int = 0  # ... of the validation split
    n_test: int = 0  # ... of the test split
    limit: int | None = None
    preset: str | None = None  # the configuration preset of the run (the dataset flow's)
    wall_s: float = 0.0  # the flow run's wall time [s], start to summary (the dataset flow's)
    failures: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    task_states: list[tuple[str, str]] = field(default_factory=list)  # (task run name, state)
    outputs: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Every field but ``outputs``, and ``outputs``' entries beside them."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        outputs = values.pop("outputs")
        return {**values, **outputs}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSummary:
        """The summary of ``as_dict()`` (keys that are not fields go back into ``outputs``)."""
        names = {f.name for f in dataclasses.fields(cls)} - {"outputs"}
        known = {k: v for k, v in data.items() if k in names}
        return cls(**known, outputs={k: v for k, v in data.items() if k not in names})

    def line(self) -> str:
        """The dataset run's one-line summary (``da2 dataset`` prints it)."""
        found = (
            f" (of {self.n_found} source meshes; limit {self.limit})"
            if self.limit is not None and self.n_found > self.limit
            else ""
        )
        duplicates = f" ({self.n_duplicates} duplicates)" if self.n_duplicates else ""
        return (
            f"{self.n_objects} objects{found}: {self.n_ok} ok, {self.n_rejected} rejected"
            f"{duplicates}; {self.n_grasps} grasps, {self.n_pairs} pairs; "
            f"{self.n_scenes} scenes ({self.n_scenes_skipped} skipped), "
            f"{self.n_visible} visible / {self.n_usable} usable scene pairs; "
            f"{self.n_payload_ok} pairs hold the payload, "
            f"{self.n_reachable} scene pairs reachable; {self.tasks_line()}"
        )

    def tasks_line(self) -> str:
        """``N tasks (E executed[, R repaired], C cached, F failed)``."""
        repaired = f", {self.n_repaired} repaired" if self.n_repaired else ""
        return (
            f"{self.n_tasks} tasks ({self.n_executed} executed{repaired}, "
            f"{self.n_cached} cached, {self.n_failed} failed)"
        )


class StageFailed(RuntimeError):
    """A task a flow cannot go on without failed (the message names it and why: one line)."""


@dataclass
class Run:
    """The accounts of one flow run over a warehouse (see the module docstring).

    damaged : relative paths the run's check of the manifest found damaged (``check_files``;
        a task writing one runs again, even when the shard still carries its fingerprint: a
        byte changed in place keeps the footer)
    manifest : the manifest's entries (a recorded file that is gone counts as a repair)
    """

    wh: Warehouse
    summary: RunSummary
    logger: Any
    damaged: set[str] = field(default_factory=set)
    manifest: Mapping[str, Artefact] = field(default_factory=dict)
    last_state: str | None = None  # the state of the task accounted last (``record``)
    cached: dict[str, int] = field(default_factory=dict)  # stage → cache hits not yet said

    def check_files(self, repair: bool = False) -> dict[str, str]:
        """Check the files the manifest records (``check_manifest``: present, its size, a
        readable footer, and the hash of those changed since the manifest was written; with
        ``repair`` the hash of every one — damage that kept a file's size and time) and keep
        what it found as ``damaged``, so their tasks run again; {path: problem}."""
        self.manifest = self.wh.read_manifest()
        problems = check_manifest(self.wh, full=repair)
        self.damaged = set(problems)
        return problems

    def progress(self, line: str, stage: str | None = None) -> None:
        """A progress line in the run's log (the UI's) and on the console (the CLI's).

        stage : the line is that of the task of ``stage`` accounted last; when it was a cache
            hit, the console gets nothing now, and the stage's hits one line once its tasks are
            accounted (``say_cached``)
        """
        self.logger.info("%s", line.strip())
        if stage is not None and self.last_state == "Cached":
            self.cached[stage] = self.cached.get(stage, 0) + 1
        else:
            echo(line)

    def say_cached(self) -> None:
        """One line per stage whose cache hits are not yet said (``sample: 28 cached``), in the
        order the stages met their first hit."""
        for stage, hits in self.cached.items():
            line = f"{stage}: {hits} cached"
            self.logger.info("%s", line)
            echo(line)
        self.cached.clear()

    def fail(self, message: str) -> None:
        self.summary.n_failed += 1
        self.summary.failures.append(message)
        self.logger.error("%s", message)

    def fresh(self, task: Any, key: str, shards: list[tuple[str, str]], files: list[str]) -> Any:
        """``task``, or ``task`` with ``refresh_cache`` when the outputs it would write are not
        on disk as its key ``key`` wrote them (then a cache record under the key is not
        reused: the task runs and overwrites it)."""
        if outputs_intact(self.wh, key, shards, files, self.damaged):
            return task
        if outputs_lost(self.wh, shards, files, self.damaged, self.manifest):
            self.summary.n_repaired += 1  # damaged or lost, not just another config's
        return task.with_options(refresh_cache=True)

    def submit(
        self,
        task: Any,
        key: str,
        shards: list[tuple[str, str]],
        files: list[str],
        *args: Any,
        **kwargs: Any,
    ) -> Any:
        """Submit ``task(*args, warehouse=<root>, **kwargs)``, fresh (``fresh``)."""
        task = self.fresh(task, key, shards, files)
        return task.submit(*args, warehouse=str(self.wh.root), **kwargs)

    def finished(self, futures: dict, what: Callable[[Any], str]) -> Iterator[tuple[str, Any, Any]]:
        """("done/total", key, result) of each task of ``futures`` (future → key) that
        succeeded, as each finishes; ``what(key)`` names a task in the run's accounts (a failed
        one is accounted there and skipped)."""
        total = len(futures)
        for done, (future, key) in enumerate(completed(futures), 1):
            result = self.account(future, what(key))
            if result is not None:
                yield f"{done:>3}/{total}", key, result
        self.say_cached()  # the stage's cache hits: one line

    def account(self, future: Any, what: str) -> Any:
        """Record a finished task's state; return its result, or None if it failed."""
        future.wait()  # as_completed can yield before the future's state is final
        state = future.state
        if state.is_failed() or state.is_crashed():
            self.record(what, state.name, state.message or state.name)
            return None
        result = future.result()
        drop_cancel_event(future)
        self.record(what, state.name, None, result)
        return result

    def record(self, what: str, state: str, failure: str | None, result: Any = None) -> None:
        """Account one task run (or, with ``--tasks object``, one stage): its state, or a
        failure (``failure`` says why)."""
        self.summary.n_tasks += 1
        self.summary.task_states.append((what, state))
        self.last_state = state
        if failure is not None:
            stop_if_disk_full(failure)
            self.fail(f"{what}: {first_line(failure)}")
        elif state == "Cached":
            self.summary.n_cached += 1
        else:
            self.summary.n_executed += 1

    def needed(self, futures: dict, what: Callable[[Any], str]) -> dict[Any, Any]:
        """{key: result} of every task of ``futures``, which the flow cannot go on without:
        raises ``StageFailed`` (the first failure) when one failed."""
        results = {}
        for future, key in completed(futures):
            result = self.account(future, what(key))
            if result is None:  # accounted as failed
                future.result()  # raises the task's own exception (a crash has none)
                raise StageFailed(self.summary.failures[-1])
            results[key] = result
        return results

    def call(
        self,
        task: Any,
        what: str,
        key: str,
        shards: list[tuple[str, str]],
        files: list[str],
        *args: Any,
        **kwargs: Any,
    ) -> Any:
        """Run ``task(*args, **kwargs)``, fresh (``fresh``), in this thread (the flow cannot go
        on without it), accounted as ``what``; a failure raises the task's own exception
        (``StageFailed`` for a crash)."""
        task = self.fresh(task, key, shards, files)
        state = task(*args, return_state=True, **kwargs)
        if state.is_failed() or state.is_crashed():
            self.record(what, state.name, state.message or state.name)
            state.result()  # raises the task's exception
            raise StageFailed(self.summary.failures[-1])
        self.record(what, state.name, None)
        return state.result()

    def count(self, table: str, keys: list[str], **figures: str) -> None:
        """Set summary figures from the shards of ``table`` (shard keys ``keys``) as they are on
        disk — what the run's tables hold, whichever tasks ran — in one DuckDB scan.

        figures : summary field → SQL aggregate over the rows, e.g. ``n_pairs="count(*)"``
        """
        import duckdb

        paths = [str(self.wh.shard_path(table, key)) for key in keys]
        if not paths:
            return
        columns = ", ".join(f"{sql} as {name}" for name, sql in figures.items())
        with duckdb.connect() as con:
            row = con.execute(f"select {columns} from read_parquet(?)", [paths]).fetchone()
        assert row is not None
        for name, value in zip(figures, row, strict=True):
            setattr(self.summary, name, int(value or 0))

    def release(self, *results: Any) -> None:
        """Forget Prefect's per-result records of ``results`` in this process: the state copy
        ``FlowRunContext.run_results`` holds for each result and its fields (for dependency
        tracking) — call once a result has been passed to its last downstream task."""
        context = FlowRunContext.get()
        records = getattr(context, "run_results", None)
        if records is None:
            return
        for result in results:
            if result is None:
                continue
            parts: Any = ()
            if dataclasses.is_dataclass(result):
                parts = [getattr(result, f.name) for f in dataclasses.fields(result)]
            elif isinstance(result, dict):
                parts = list(result.values())
            for part in (result, *parts):
                records.pop(id(part), None)


DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


def disk_full_error(message: str) -> OSError | None:
    """The OSError a failed task's message names when it failed because the disk is full (a
    state's message: "... OSError: [Errno 28] No space left on device"), else None."""
    for code in DISK_FULL:
        if f"[Errno {code}]" in message:
            return OSError(code, os.strerror(code))
    return None


def stop_if_disk_full(failure: str) -> None:
    """Raise the OSError of a task (or stage) that failed because the disk is full: a machine
    problem, not an object's, which every later task would meet too — the run stops (the CLI
    prints one line; what was written is whole, the next run resumes)."""
    error = disk_full_error(failure)
    if error is not None:
        raise error


def first_line(text: str) -> str:
    lines = str(text).strip().splitlines()
    return lines[0] if lines else str(text)


def completed(futures: dict) -> Iterator[tuple[Any, Any]]:
    """(future, value) of ``futures`` (future → value) as each finishes, removing each from the
    dict as it is yielded: once accounted, a future (its state, its result record) is freed.
    Prefect's ``as_completed`` keeps every future it was given until the loop ends."""
    done: queue.SimpleQueue = queue.SimpleQueue()
    for future in list(futures):
        future.add_done_callback(done.put)
    for _ in range(len(futures)):
        future = done.get()
        yield future, futures.pop(future)


def drop_cancel_event(future: Any) -> None:
    """The thread runner keeps a cancel event per task run for the flow's life; drop it once
    the task is done (a no-op for other runners)."""
    context = FlowRunContext.get()
    events = getattr(getattr(context, "task_runner", None), "_cancel_events", None)
    if isinstance(events, dict):
        events.pop(getattr(future, "task_run_id", None), None)


_ECHO: contextvars.ContextVar[bool] = contextvars.ContextVar("da2_echo", default=True)
_TAGS: contextvars.ContextVar[tuple[str, ...]] = contextvars.ContextVar("da2_tags", default=())


def tag_flow_run() -> None:
    """Tag the running flow run with what ``run_in_warehouse`` named (``flows.labels``), once,
    at its start (``start_run``, the dataset flow's ``_start``). The flow run only: tags in
    Prefect's tags context would be inherited by every task run, and a tagged task run takes
    (and renews) a concurrency-slot lease from the API for each of its tags — an API round trip
    per task, and threads that hung a run's end in the tests."""
    run_tags = _TAGS.get()
    context = FlowRunContext.get()
    if not run_tags or context is None or context.flow_run is None:
        return
    from prefect.client.orchestration import get_client

    tagged = sorted({*(context.flow_run.tags or []), *run_tags})
    with get_client(sync_client=True) as client:
        client.update_flow_run(context.flow_run.id, tags=tagged)


def echo(line: str) -> None:
    """Print a run's line on the console, unless the run was started with ``echo=False``."""
    if _ECHO.get():
        print(line, flush=True)


def start_run(warehouse: str, stage: str, logger: Any, repair: bool = False) -> Run:
    """The accounts of a stage flow's run over ``warehouse`` (inside the flow run), its files
    checked first (``Run.check_files``; ``repair``: every file hashed)."""
    from prefect.runtime import flow_run

    tag_flow_run()
    summary = RunSummary(run_id=str(flow_run.id or "local"), stage=stage)
    run = Run(wh=Warehouse(Path(warehouse)), summary=summary, logger=logger)
    run.check_files(repair)
    return run


def storage_of_this_run() -> Path | None:
    """The folder of the running flow's result storage (None: not a local folder)."""
    context = FlowRunContext.get()
    storage = getattr(getattr(context, "result_store", None), "result_storage", None)
    basepath = getattr(storage, "basepath", None)
    return Path(basepath).resolve() if basepath else None


@contextlib.contextmanager
def environment(updates: Mapping[str, str]) -> Iterator[None]:
    """``os.environ`` with ``updates`` for the duration (process and Dask workers inherit it),
    then exactly as it was: a library call must not change its caller's environment — neither
    with these variables nor with what a run's libraries set meanwhile (a Dask LocalCluster
    sets ``OMP_NUM_THREADS=1`` and others in its parent for its workers)."""
    saved = dict(os.environ)
    os.environ.update(updates)
    try:
        yield
    finally:
        for name in set(os.environ) - set(saved):
            del os.environ[name]
        for name, value in saved.items():
            if os.environ.get(name) != value:
                os.environ[name] = value


def run_in_warehouse(
    flow: Any,
    root: Path,
    task_runner: Any = None,
    notify: Say | None = None,
    on_api: Callable[[Warehouse], None] | None = None,
    record: bool = True,
    echo: bool = True,
    **parameters: Any,
) -> Any:
    """Run ``flow(warehouse=<root>, **parameters)`` with its result storage in the warehouse's
    cache, reporting to the Prefect API (a temporary server tied to this process when none is
    set), on ``task_runner`` (None: ``config.DEFAULT_WORKERS`` threads). Returns what the flow
    returns.

    notify : told (one line) when a temporary server is being started
    on_api : called with the warehouse once the API is up, before the flow starts (the dataset
        flow marks the runs a killed process left 'Running')
    record : once the flow returns, record what it wrote in the manifest
        (``flows.finish.record_written``), so the next run's check of the manifest
        (``Run.check_files``) takes those files for what they are, not for damage — whoever
        calls the flow (the CLI, Python, a deployment). False for the dataset flow, which
        records its files itself while holding the warehouse lock.
    echo : print the run's progress lines (False: its log only, ``Run.progress``)

    The run is named and tagged after the command, preset and warehouse (``run_name``).
    """
    import time

    from flows.finish import record_written
    from flows.server import prefect_api

    wh = Warehouse(Path(root).resolve()).init()
    remove_abandoned_temp_files(wh.root)  # left by a run killed mid-write
    options: dict[str, Any] = {
        "result_storage": wh.cache_dir,  # a path: Prefect's LocalFileSystem of that folder
        "persist_result": False,  # the flow's own return value: not a cache record
    }
    if task_runner is None:
        from prefect.task_runners import ThreadPoolTaskRunner

        task_runner = ThreadPoolTaskRunner(max_workers=DEFAULT_WORKERS)
    options["task_runner"] = task_runner
    name, run_tags = run_name(flow.name, wh.root, parameters.get("preset"))
    flow_fn = flow.with_options(flow_run_name=lambda: name, **options)  # no str.format
    with prefect_api(on_start=notify) as api_env, environment(api_env):
        if on_api is not None:
            on_api(wh)
        since_ns = time.time_ns()
        token, tagged = _ECHO.set(echo), _TAGS.set(tuple(run_tags))
        try:
            result = flow_fn(warehouse=str(wh.root), **parameters)
        finally:
            _ECHO.reset(token)
            _TAGS.reset(tagged)
    if record:
        record_written(wh, since_ns)
    return result
