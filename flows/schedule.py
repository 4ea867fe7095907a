"""Scheduled re-generation: the dataset flow served on a cron schedule.

Tasks are keyed by content, so a scheduled run costs only what changed since the last one
(new or edited meshes, a new config). ``da2 serve --cron "0 3 * * *" --meshes DIR`` keeps a
process that registers the deployment with the Prefect API and runs the flow on schedule;
each run is visible in the UI. The serving process points Prefect's result storage at the
warehouse's cache (flow runs it starts inherit its environment), as ``run_dataset`` does.
A scheduled run takes the warehouse lock itself (``dataset_flow``), so it waits for a
``da2 dataset`` running on the same warehouse, and the other way round.
"""

from __future__ import annotations

import os
from pathlib import Path

from da2_tasks.config import RunConfig
from da2_tasks.store.warehouse import Warehouse
from flows.pipeline import dataset_flow


def dataset_deployment(
    warehouse: Path,
    config: RunConfig,
    meshes: Path | None,
    preset: str,
    cron: str,
    name: str = "da2-dataset",
    tasks: str = "stage",
):
    """A Prefect deployment of the dataset flow with fixed parameters and a cron schedule.

    tasks : the task grain of each scheduled run ("stage" or "object", ``dataset_flow``)
    """
    wh = Warehouse(Path(warehouse).resolve()).init()
    os.environ["PREFECT_LOCAL_STORAGE_PATH"] = str(wh.cache_dir)
    return dataset_flow.to_deployment(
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
