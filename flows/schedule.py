"""Scheduled re-generation: the dataset flow served on a cron schedule.

Tasks are keyed by content, so a scheduled run costs only what changed since the last one
(new or edited meshes, a new config). ``da2 serve --cron "0 3 * * *" --meshes DIR`` keeps a
process that registers the deployment with the Prefect API and runs it on schedule; each run is
visible in the UI. The deployment is ``scheduled_dataset``, a flow that runs the dataset flow
through ``run_dataset`` — as ``da2 dataset`` does: it takes the warehouse lock (so it waits for a
``da2 dataset`` running on the same warehouse, and the other way round) and runs the ``dataset``
flow (a subflow) with its result storage in the warehouse's cache. Nothing is set in the serving
process's environment.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow

from da2_tasks.config import RunConfig
from da2_tasks.store.warehouse import Warehouse


@flow(name="scheduled-dataset")
def scheduled_dataset(
    warehouse: str, config: dict, meshes: str | None, preset: str, tasks: str = "stage"
) -> dict:
    """One scheduled run: the ``dataset`` flow over the warehouse (``run_dataset``)."""
    from da2_tasks.config import load_config_dict
    from flows.pipeline import run_dataset

    return run_dataset(
        Path(warehouse),
        load_config_dict(config),
        Path(meshes) if meshes else None,
        preset,
        notify=print,
        tasks=tasks,
    )


def dataset_deployment(
    warehouse: Path,
    config: RunConfig,
    meshes: Path | None,
    preset: str,
    cron: str,
    name: str = "da2-dataset",
    tasks: str = "stage",
):
    """A Prefect deployment of ``scheduled_dataset`` with fixed parameters and a cron schedule.

    tasks : the task grain of each scheduled run ("stage" or "object", ``dataset_flow``)
    """
    wh = Warehouse(Path(warehouse).resolve()).init()
    return scheduled_dataset.to_deployment(
        name=name,
        cron=cron,
        parameters={
            "warehouse": str(wh.root),
            "config": config.to_dict(),
            "meshes": str(Path(meshes).resolve()) if meshes else None,
            "preset": preset,
            "tasks": tasks,
        },
    )


def serve(deployment) -> None:  # pragma: no cover - runs until interrupted
    from prefect import serve as prefect_serve

    prefect_serve(deployment)
