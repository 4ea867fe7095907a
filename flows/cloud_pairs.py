"""The ``cloud_pairs`` stage (``da2 cloud-pairs``): one cached task per scene → its shard and its
cloud file (docs/learning.md, "cloud_pairs").

Each task re-renders the scene's two cameras with the table (``flows.select.judged_scene``), runs
selection on their fused clouds, labels every candidate pair on the mesh through the true pose,
solves the payloads and lifts a seeded sample (``da2_tasks.learning.cloud_pairs``), and writes
``cloud_pairs/<scene_id>`` (the rows) and ``cloud_pairs/<scene_id>-<key>.npz`` (the fused cloud
and the crops of its candidate grasps). Its key (``flows.keys.cloud_pairs_key``) holds the
scene's shard fingerprint, the judged config, the gripper and the score reference: an unchanged
re-run executes nothing.

A scene selection cannot use (no second camera, no support plane, no candidate pair) writes an
empty shard and an empty cloud file, and the run reports it in one line: one bad scene never
stops the others.
"""

from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any, cast

import numpy as np
from prefect import flow, get_run_logger, task

from da2_tasks.config import RunConfig
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.warehouse import Warehouse
from flows import keys
from flows.select import (
    SceneUnavailable,
    judged_scene,
    scene_names,
    scene_run_name,
    score_reference,
    test_scenes,
)
from flows.stage import run_in_warehouse, start_run

TABLE = "cloud_pairs"
CLOUDS_DIR = "cloud_pairs"  # the cloud files, beside nothing else
SPLITS = ("train", "val", "test")  # every split: train and val to learn, test to judge


def cloud_relative(scene_id: str, key: str) -> str:
    """A scene's cloud file, relative to the warehouse (its name holds the task's key)."""
    return f"{CLOUDS_DIR}/{scene_id}-{key[:16]}.npz"


@task(
    name="cloud-pairs-scene",
    cache_key_fn=keys.cloud_pairs_cache_key,
    persist_result=True,
    task_run_name=cast(Any, scene_run_name("cloud-pairs")),  # called with ``parameters=``
)
def cloud_pairs_scene(
    warehouse: str,
    scene_id: str,
    config: RunConfig,
    reference: tuple[float, float, float],
    name: str = "",
) -> dict:
    """Selection's candidates on one scene's fused cloud, labelled and partly lifted; writes the
    scene's shard and cloud file (``name``: the scene's human name, for the UI; not in the
    key). Returns {scene_id, status, reason, counts, cpu_s}."""
    from da2_tasks.grasps.gripper import load_gripper
    from da2_tasks.learning.candidates import ScoreReference
    from da2_tasks.learning.cloud import CloudError
    from da2_tasks.learning.cloud_pairs import scene_cloud_pairs
    from schemas.records import CloudPairs

    started = time.thread_time()  # this task's thread (rendering runs on the GL thread)
    wh = Warehouse(Path(warehouse))
    key = keys.cloud_pairs_key(scene_id, warehouse, config, reference)
    path = cloud_relative(scene_id, key)
    gripper = load_gripper(config.sampling.gripper)
    status, reason, counts = "ok", None, {}
    try:
        scene = judged_scene(wh, scene_id, config, gripper)
        object_id = scene.row.object_id
        result = scene_cloud_pairs(
            scene.views,
            scene.truth,
            gripper,
            config,
            ScoreReference(*reference),
            scene.row.pose_world_camera1,
            path,
        )
        record, arrays, counts = result.record, result.cloud, result.counts
    except (CloudError, SceneUnavailable) as error:  # one line; the scene's outputs are empty
        status, reason = type(error).__name__, str(error).splitlines()[0]
        object_id = _object_of(wh, scene_id)
        record, arrays = CloudPairs.empty(path, *reference), {"reason": np.array(reason)}
    buffer = io.BytesIO()
    files: dict[str, Any] = arrays
    np.savez_compressed(buffer, **files)
    atomic_write_bytes(buffer.getvalue(), wh.root / path)
    wh.write(TABLE, scene_id, record.to_table(scene_id, object_id), key)
    return {
        "scene_id": scene_id,
        "status": status,
        "reason": reason,
        "counts": counts,
        "cpu_s": time.thread_time() - started,
    }


def _object_of(wh: Warehouse, scene_id: str) -> str:
    with wh.connect() as con:
        found = con.execute("select object_id from scenes where scene_id = ?", [scene_id])
        rows = found.fetchall()
    return str(rows[0][0]) if rows else ""


@flow(name="cloud-pairs", log_prints=True)
def cloud_pairs_flow(
    warehouse: str,
    config: RunConfig,
    splits: tuple[str, ...] = SPLITS,
    limit: int | None = None,
    repair: bool = False,
) -> dict:
    """Every scene of the splits (or every scene without a ``splits`` table): one task each
    (``repair``: every recorded file hashed first, ``flows.stage.Run.check_files``)."""
    run = start_run(warehouse, "cloud-pairs", get_run_logger(), repair)
    scene_ids: list[str] = []
    for split in splits:
        found, _ = test_scenes(run.wh, split)
        scene_ids += found
    scene_ids = sorted(set(scene_ids))[:limit]
    reference = score_reference(run.wh)
    run.summary.n_scenes = len(scene_ids)
    names = scene_names(run.wh, scene_ids)
    futures = {}
    for scene_id in scene_ids:
        key = keys.cloud_pairs_key(scene_id, run.wh.root, config, reference)
        shards, files = [(TABLE, scene_id)], [cloud_relative(scene_id, key)]
        future = run.submit(
            cloud_pairs_scene, key, shards, files, scene_id=scene_id, config=config,
            reference=reference, name=names[scene_id],
        )  # fmt: skip
        futures[future] = scene_id
    skipped, cpu_s, counts = [], 0.0, {"n_candidates": 0, "n_lifts": 0, "n_lifted": 0}
    for done, scene_id, result in run.finished(futures, lambda s: f"cloud-pairs {names[s]} ({s})"):
        cpu_s += result["cpu_s"]
        for name in counts:
            counts[name] += int(result["counts"].get(name, 0))
        line = f"  {done} {names[scene_id]}: " + (
            f"{result['counts']['n_candidates']} candidates, {result['counts']['n_true']} true, "
            f"{result['counts']['n_lifted']}/{result['counts']['n_lifts']} lifted"
            if result["status"] == "ok"
            else f"skipped ({result['reason']})"
        )
        if result["status"] != "ok":
            skipped.append(f"{names[scene_id]} ({scene_id}): {result['reason']}")
        run.progress(line, "cloud-pairs")
    run.summary.n_lifts, run.summary.n_success = counts["n_lifts"], counts["n_lifted"]
    run.summary.n_pairs = counts["n_candidates"]
    run.summary.outputs = {
        "scenes": scene_ids,
        "skipped": skipped,
        "reference": reference,
        "task_cpu_s": cpu_s,
    }
    return run.summary.as_dict()


def run_cloud_pairs(
    warehouse: Path,
    config: RunConfig,
    splits: tuple[str, ...] = SPLITS,
    limit: int | None = None,
    task_runner=None,
    repair: bool = False,
) -> dict:
    """``cloud_pairs_flow`` over a warehouse (``flows.stage.run_in_warehouse``)."""
    return run_in_warehouse(
        cloud_pairs_flow,
        warehouse,
        task_runner,
        config=config,
        splits=tuple(splits),
        limit=limit,
        repair=repair,
    )
