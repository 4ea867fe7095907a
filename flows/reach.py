"""Thin Prefect task of the reach stage: one task per rendered scene.

Reads the scene's placement and cloud, the object's grasps and pairs →
``da2_tasks.reach.kernel.scene_reach`` (IK per grasp and arm, arm–arm checks per pair) → writes
the ``scene_reach`` shard (key ``scene_id``) atomically.

Cache key (``flows.keys.reach_key``, docs/spec.md §9): the scene id + the fingerprint of its
``scenes`` shard (the render task's key, which holds every upstream input and config section) +
the hash of the ``reach`` config section + the table size + the arm setup file's hash + each
gripper file's hash + the reach kernel's KERNEL_VERSION. Re-rendering a scene, editing the setup
file, a gripper file or the reach config re-runs it; nothing else does.

The dataset flow calls ``submit_reach(run, scene_id, config)`` after each render; ``da2 reach``
runs ``reach_flow`` over the scenes already in a warehouse.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
from prefect import flow, get_run_logger, task

from da2_tasks.config import RunConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.reach import kernel
from da2_tasks.reach.arms import load_setup
from da2_tasks.store.warehouse import Warehouse
from flows import keys
from flows.select import scene_names
from flows.stage import Run, run_in_warehouse, start_run
from schemas.records import GraspSet, PairSet


def scene_of(scene: dict) -> str:
    """The human name of the reach task's scene (``chair_00 scene 0``; its input's or its
    result's ``name``), else its id."""
    return scene.get("name") or scene["scene_id"]


def _run_name(parameters: dict) -> str:
    """The reach task run's name in the UI: ``reach-chair_00 scene 0``."""
    return f"reach-{scene_of(parameters['scene'])}"


@task(
    name="reach-scene",
    cache_key_fn=keys.reach_cache_key,
    persist_result=True,
    task_run_name=cast(Any, _run_name),  # called with ``parameters=`` (Prefect's protocol)
)
def reach_scene(scene: dict, warehouse: str, config: RunConfig) -> dict:
    """Label every pair of one scene reachable or not by the configured arm setup.

    scene : ``scene_id`` and the scene's human ``name`` (``placement.scene_name``; optional,
        not part of the key), e.g. a ``scenes`` row as a dict
    Returns a summary (scene_id, name, status, n_pairs, n_reachable, shards).
    """
    wh = Warehouse(Path(warehouse))
    scene_id = scene["scene_id"]
    name = scene_of(scene)
    fingerprint = keys.reach_key(scene_id, warehouse, config)
    row = wh.read("scenes", scene_id).to_pylist()[0]
    object_id = row["object_id"]
    grippers = [load_gripper(spec) for spec in config.sampling.grippers]  # arm A's first
    setup = load_setup(config.reach.setup, grippers[0])  # its TCP
    # mixed pairs: the right arm carries arm B's gripper and takes grasp_b (kernel.scene_reach)
    model_b = setup.with_gripper(grippers[1]).model if len(grippers) > 1 else None
    pairs = PairSet.from_table(wh.read("pairs", object_id))
    pair_id = np.asarray(pairs.pair_id, dtype=np.int32)
    if row["status"] != "ok" or not len(pair_id):
        record = kernel.reach_record(pair_id, setup.name, None)
        shard = wh.write("scene_reach", scene_id, record.to_table(scene_id, object_id), fingerprint)
        return {
            "scene_id": scene_id,
            "name": name,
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
        GraspSet.from_table(wh.read("grasps", object_id)).poses_by_id(),  # indexed by grasp id
        pairs.grasp_a,
        pairs.grasp_b,
        cloud,
        config.scenes.table_size_m,
        config.reach,
        model_b,
    )
    record = kernel.reach_record(pair_id, setup.name, result.pairs)
    shard = wh.write("scene_reach", scene_id, record.to_table(scene_id, object_id), fingerprint)
    return {
        "scene_id": scene_id,
        "name": name,
        "status": "ok",
        "n_pairs": len(pair_id),
        "n_reachable": int(result.pairs.reachable.sum()),
        "shards": [wh.relative(shard)],
    }


def submit_reach(run: Run, scene_id: str, config: RunConfig, name: str | None = None):
    """Submit the reach task of one scene (``name``: its human name), fresh (``Run.fresh``):
    the dataset flow's and the stage flow's one way in. Returns the future."""
    key = keys.reach_key(scene_id, run.wh.root, config)
    scene = {"scene_id": scene_id, "name": name or scene_id}
    return run.submit(reach_scene, key, [("scene_reach", scene_id)], [], scene, config=config)


@flow(name="reach")
def reach_flow(warehouse: str, config: dict, repair: bool = False) -> dict:
    """Run the reach task over every scene of a warehouse (cached per scene; ``repair``: every
    recorded file hashed first, ``flows.stage.Run.check_files``)."""
    from da2_tasks.config import load_config_dict

    run_config = load_config_dict(config)
    run = start_run(warehouse, "reach", get_run_logger(), repair)
    names = scene_names(run.wh)  # every scene, in scene-id order
    run.summary.n_scenes = len(names)
    futures = {submit_reach(run, s, run_config, names[s]): s for s in names}
    done = []
    for count, scene_id, out in run.finished(futures, lambda s: f"reach {names[s]} ({s})"):
        run.progress(
            f"  [{count}] {names[scene_id]:<28} {out['n_reachable']:>5} of {out['n_pairs']} "
            f"pairs reachable",
            "reach",
        )
        done.append(scene_id)
    run.count(
        "scene_reach", done, n_pairs="count(*)", n_reachable="count(*) filter (where reachable)"
    )
    return run.summary.as_dict()


def run_reach(warehouse: Path, config: RunConfig, task_runner=None, repair: bool = False) -> dict:
    """``reach_flow`` over a warehouse (``flows.stage.run_in_warehouse``)."""
    return run_in_warehouse(
        reach_flow, warehouse, task_runner, config=config.to_dict(), repair=repair
    )
