"""``da2 dataset --runner process``: Prefect's process pool, with one per-task cost cut; and
which runner and task grain ``da2 dataset`` uses when not told (``choose_execution``).

``--runner process`` is Prefect's ``ProcessPoolTaskRunner``, which serialises the whole
settings context for every task it submits (``SettingsContext.serialize``: a pydantic dump of
several hundred settings, then a walk over it) — ~87 ms of the flow process's CPU per task,
0.7 s per object at the default preset, measured (bench/RESULTS.md, "The flow at scale"). The
settings do not change while a run submits its tasks, so ``ProcessRunner`` serialises each
settings object once: while it submits, ``SettingsContext.serialize`` answers from a record of
the last settings object it serialised (the very same object: Prefect's settings are replaced,
never edited, by ``temporary_settings``). Everything else is Prefect's: the pool, the workers,
the context each worker is given.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefect.context import SettingsContext
from prefect.task_runners import ProcessPoolTaskRunner

from da2_tasks.config import RunConfig

_LOCK = threading.Lock()


class ProcessRunner(ProcessPoolTaskRunner):
    """Prefect's process pool; the settings context serialised once per settings object."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # (profile, settings, include_secrets) → their serialisation; the objects are kept
        # so that an id is never reused for another object while recorded
        self._serialised: dict[tuple[int, int, bool], tuple[Any, Any, dict[str, Any]]] = {}

    def submit(self, task, parameters, wait_for=None, dependencies=None):
        with self._settings_serialised_once():
            return super().submit(task, parameters, wait_for=wait_for, dependencies=dependencies)

    @contextlib.contextmanager
    def _settings_serialised_once(self) -> Iterator[None]:
        original = SettingsContext.serialize
        records = self._serialised

        def serialize(context: SettingsContext, include_secrets: bool = True) -> dict[str, Any]:
            key = (id(context.profile), id(context.settings), include_secrets)
            record = records.get(key)
            if (
                record is None
                or record[0] is not context.profile
                or record[1] is not context.settings
            ):
                record = (context.profile, context.settings, original(context, include_secrets))
                records[key] = record
            return record[2]

        with _LOCK:  # the flow's thread submits; the swap is never nested or raced
            SettingsContext.serialize = serialize  # type: ignore[method-assign,assignment]
            try:
                yield
            finally:
                SettingsContext.serialize = original  # type: ignore[method-assign]


# ---------------------------------------------------------------------------------------------
# The default execution of ``da2 dataset``: runner and task grain by the run's size
# ---------------------------------------------------------------------------------------------

AUTO = "auto"
RUNNERS = ("thread", "process", "dask")
# Objects from which da2 dataset runs processes, one task per object, instead of threads, one
# task per stage (bench/RESULTS.md, "The flow at scale: the default command, 2026-12-24"): two
# process-pool workers each import the kernels' modules and make a GL context (~5-9 CPU s for
# both, paid once per run), while threads share one interpreter lock that the kernels hold for
# much of their time. On the 2-core VM threads were faster up to 14 objects (8 of 9 runs) and
# processes add less wall time per object on a quiet machine; from 28 objects on the shared VM
# could not tell them apart, so the threshold is a judgment between 14 and 28.
PROCESSES_FROM_OBJECTS = 20


@dataclass(frozen=True)
class Execution:
    """How a run executes its tasks, and why.

    runner : "thread", "process" or "dask"; tasks : "stage" or "object" (``dataset_flow``)
    reason : why (what was asked, what was chosen by ``choose_execution`` and on what grounds)
    """

    runner: str
    tasks: str
    workers: int
    n_objects: int
    reason: str

    def line(self) -> str:
        """The run's first line: how many objects, how they run, and why."""
        flags = f"--runner {self.runner} --tasks {self.tasks} --workers {self.workers}"
        return f"{self.n_objects} objects, {flags} ({self.reason})"


def choose_execution(n_objects: int, runner: str, tasks: str, workers: int) -> Execution:
    """The runner and task grain of a run of ``n_objects`` objects; ``AUTO`` fields chosen.

    Both auto: processes and a task per object from ``PROCESSES_FROM_OBJECTS`` objects on,
    else threads and a task per stage. A runner given: threads take a task per stage (there
    the grain barely matters and the UI shows every stage's task run), processes and Dask a
    task per object (each task a process submit pays for). A grain given: a task per object
    runs on processes from ``PROCESSES_FROM_OBJECTS`` objects on, a task per stage on threads
    (a process submit per stage costs more than it saves).
    """
    large = n_objects >= PROCESSES_FROM_OBJECTS
    if runner == AUTO and tasks == AUTO:
        runner, tasks = ("process", "object") if large else ("thread", "stage")
        reason = (
            f"chosen for {PROCESSES_FROM_OBJECTS} objects or more: the kernels run side by "
            "side in processes, one Prefect task per object whose log and artifact list its "
            "stages"
            if large
            else f"chosen below {PROCESSES_FROM_OBJECTS} objects: no worker processes to "
            "start, a Prefect task per stage"
        )
    elif runner == AUTO:
        runner = "process" if tasks == "object" and large else "thread"
        reason = f"--runner {runner} chosen for --tasks {tasks} at this size"
    elif tasks == AUTO:
        tasks = "stage" if runner == "thread" else "object"
        reason = f"--tasks {tasks} chosen for --runner {runner}"
    else:
        reason = "as asked"
    return Execution(runner, tasks, workers, n_objects, reason)


def count_sources(meshes: Path | None, config: RunConfig) -> int:
    """How many source meshes a run ingests (``--limit`` applied): the embedded set's size, or
    the mesh files ``discover`` finds in ``meshes`` (a listing; nothing is read or hashed)."""
    if meshes is None:
        from da2_tasks.objects.procedural import CATEGORIES

        found = len(CATEGORIES) * config.builtin_per_category
    else:
        from da2_tasks.objects import ingest

        found = len(ingest.discover_sources(Path(meshes), config.ingest.default_up))
    return found if config.limit is None else min(found, config.limit)
