"""Thin Prefect task of the reach stage: one task per rendered scene.

Reads the scene's placement and cloud, the object's grasps and pairs →
``da2_tasks.reach.kernel.scene_reach`` (IK per grasp and arm, arm–arm checks per pair) → writes
the ``scene_reach`` shard (key ``scene_id``) atomically.

Cache key (docs/spec.md §9): the scene id + the fingerprint of its ``scenes`` shard (the render
task's
key, which holds every upstream input and config section) + the hash of the ``reach`` config
section + the table size + the arm setup file's hash + the reach kernel's KERNEL_VERSION + the
warehouse.
Re-rendering a scene, editing the setup file or the reach config re-runs it; nothing else does.

The dataset flow calls ``submit_reach(render_result, warehouse, run_config)`` after each
render; ``da2 reach`` runs ``reach_flow`` over the scenes already in a warehouse.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from prefect import flow, get_run_logger, task
from prefect.settings import PREFECT_LOCAL_STORAGE_PATH, temporary_settings

from da2_tasks.config import RunConfig
from da2_tasks.reach import kernel
from da2_tasks.reach.arms import load_setup, setup_hash
from da2_tasks.store.warehouse import Warehouse, fixed_width
from da2_tasks.versions import stage_versions
from flows.keys import guarded_key, hash_key


def reach_base_key(parameters) -> str:
    scene_id, config = parameters["scene"]["scene_id"], parameters["config"]
    wh = Warehouse(Path(parameters["warehouse"]))
    return hash_key(
        "reach",
        *stage_versions("reach"),
        scene_id,
        wh.shard_fingerprint("scenes", scene_id) or "absent",
        config.stage_hash("reach"),
        json.dumps(list(config.scenes.table_size_m)),  # the table box the arms must clear
        setup_hash(config.reach.setup),
    )


def reach_cache_key(context, parameters) -> str:
    scene_id = parameters["scene"]["scene_id"]
    return guarded_key(
        reach_base_key(parameters), parameters["warehouse"], [("scene_reach", scene_id)]
    )


def _grasp_poses(wh: Warehouse, object_id: str) -> np.ndarray:
    grasps = wh.read("grasps", object_id)
    if not grasps.num_rows:
        return np.zeros((0, 4, 4))
    ids = grasps.column("grasp_id").to_numpy()
    poses = np.zeros((int(ids.max()) + 1, 4, 4))
    poses[ids] = fixed_width(grasps, "pose", 16).reshape(-1, 4, 4)
    return poses


@task(
    name="reach-scene",
    cache_key_fn=reach_cache_key,
    persist_result=True,
    task_run_name="reach-{scene[scene_id]}",
)
def reach_scene(scene: dict, warehouse: str, config: RunConfig) -> dict:
    """Label every pair of one scene reachable or not by the configured arm setup.

    scene : the render task's result (needs ``scene_id``) or a ``scenes`` row as a dict
    Returns a summary (scene_id, status, n_pairs, n_reachable, shards).
    """
    wh = Warehouse(Path(warehouse))
    scene_id = scene["scene_id"]
    fingerprint = reach_base_key({"scene": scene, "warehouse": warehouse, "config": config})
    row = wh.read("scenes", scene_id).to_pylist()[0]
    object_id = row["object_id"]
    setup = load_setup(config.reach.setup)
    pairs = wh.read("pairs", object_id)
    pair_id = pairs.column("pair_id").to_numpy().astype(np.int32)
    if row["status"] != "ok" or not len(pair_id):
        rows = kernel.table_rows(scene_id, object_id, pair_id, setup.name, None)
        shard = wh.write("scene_reach", scene_id, rows, fingerprint)
        return {
            "scene_id": scene_id,
            "status": row["status"],
            "n_pairs": 0,
            "n_reachable": 0,
            "shards": [wh.relative(shard)],
        }
    with np.load(wh.root / row["points_path"]) as data:
        cloud = data["points"]
    result = kernel.scene_reach(
        setup,
        np.asarray(row["T_world_object"], dtype=np.float64).reshape(4, 4),
        _grasp_poses(wh, object_id),
        pairs.column("grasp_a").to_numpy().astype(np.int64),
        pairs.column("grasp_b").to_numpy().astype(np.int64),
        cloud,
        config.scenes.table_size_m,
        config.reach,
    )
    rows = kernel.table_rows(scene_id, object_id, pair_id, setup.name, result.pairs)
    shard = wh.write("scene_reach", scene_id, rows, fingerprint)
    return {
        "scene_id": scene_id,
        "status": "ok",
        "n_pairs": len(pair_id),
        "n_reachable": int(result.pairs.reachable.sum()),
        "shards": [wh.relative(shard)],
    }


def submit_reach(render_result, warehouse: str, run_config: RunConfig):
    """Submit the reach task of one rendered scene (a render result dict or its future).

    The dataset flow calls this for every render result; returns the task's future.
    """
    return reach_scene.submit(render_result, warehouse, run_config)


@flow(name="reach")
def reach_flow(warehouse: str, config: dict) -> dict:
    """Run the reach task over every scene of a warehouse (cached per scene)."""
    from da2_tasks.config import load_config_dict

    logger = get_run_logger()
    run_config = load_config_dict(config)
    wh = Warehouse(Path(warehouse)).init()
    scene_ids = [
        r[0]
        for r in wh.connect().execute("select scene_id from scenes order by scene_id").fetchall()
    ]
    futures = [submit_reach({"scene_id": s}, warehouse, run_config) for s in scene_ids]
    summary = {
        "n_scenes": len(scene_ids),
        "n_pairs": 0,
        "n_reachable": 0,
        "n_executed": 0,
        "failures": [],
    }
    for scene_id, future in zip(scene_ids, futures, strict=True):
        future.wait()
        state = future.state
        if state.is_failed() or state.is_crashed():
            message = f"reach {scene_id}: {state.message or state.name}"
            summary["failures"].append(message)
            logger.error("%s", message)
            continue
        if state.name != "Cached":
            summary["n_executed"] += 1
        result = future.result()
        summary["n_pairs"] += result["n_pairs"]
        summary["n_reachable"] += result["n_reachable"]
    return summary


def run_reach(warehouse: Path, config: RunConfig, task_runner=None) -> dict:
    """``reach_flow`` with Prefect's result storage in the warehouse's cache (as run_dataset)."""
    import os

    wh = Warehouse(Path(warehouse).resolve())
    os.environ["PREFECT_LOCAL_STORAGE_PATH"] = str(wh.cache_dir)
    flow_fn = (
        reach_flow if task_runner is None else reach_flow.with_options(task_runner=task_runner)
    )
    with temporary_settings(updates={PREFECT_LOCAL_STORAGE_PATH: str(wh.cache_dir)}):
        return flow_fn(warehouse=str(wh.root), config=config.to_dict())
