"""Thin Prefect task of the render stage: one task per (object, scene index).

Reads the object's mesh, grasps and pairs → ``da2_tasks.scenes.compose.build_scene`` (placement, two
depth views, the object cloud, every pair's closing-volume counts) → writes the cloud file and
the ``scenes`` and ``scene_pairs`` shards (key ``scene_id``), each atomically.

Warehouse layout added by this stage: ``clouds/<scene_id>.npz`` (uncompressed ``np.savez``:
``points`` (n, 3) float32 world frame [m], ``view`` (n,) uint8), referenced by
``scenes.points_path`` relative to the warehouse.

Cache key (``flows.keys.render_key``, docs/spec.md §9): the object id + the hash of the
sampling, pairs and scenes config sections (the stages this one depends on) with
``scenes_per_object`` left out — scene k does not depend on how many scenes there are, so
raising K renders only the new ones — + the scene index + the KERNEL_VERSION of every kernel the
scene's content goes through (never the warehouse's path).
"""

from __future__ import annotations

import io
import threading
from pathlib import Path
from typing import Any, cast

import numpy as np
from prefect import task

from da2_tasks.config import RunConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.objects import ingest
from da2_tasks.scenes import cameras, compose, placement, render
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.refs import LabelResult, ObjectRef, SceneResult
from da2_tasks.store.warehouse import Warehouse
from da2_tasks.transforms import invert_rigid
from flows import keys
from schemas.records import GraspSet, PairSet, ScenePairs, SceneRecord

CLOUDS_DIR = "clouds"
SCENE_TABLES = ("scenes", "scene_pairs")  # the shards (key: scene_id) a render task writes

_STANDING: dict[str, np.ndarray | placement.NoStablePose] = {}  # object_id → rotation, per process
_STANDING_LOCK = threading.Lock()


def scene_what(stage: str, obj: ObjectRef, scene_index: int) -> str:
    """The accounts' name of a stage task of one scene (its failure line, ``task_states``):
    ``render chair_00 scene 0 (<scene id>)``."""
    scene_id = placement.scene_id_for(obj.object_id, scene_index)
    return f"{stage} {placement.scene_label(obj.name, scene_index, scene_id)}"


def _run_name(parameters: dict[str, Any]) -> str:
    """The render task run's name in the UI: ``render-chair_00 scene 0``."""
    return f"render-{placement.scene_name(parameters['obj'].obj.name, parameters['scene_index'])}"


def cloud_path(wh: Warehouse, scene_id: str) -> Path:
    return wh.root / CLOUDS_DIR / f"{scene_id}.npz"


def cloud_relative(scene_id: str) -> str:
    return f"{CLOUDS_DIR}/{scene_id}.npz"


def load_cloud(wh: Warehouse, points_path: str) -> tuple[np.ndarray, np.ndarray]:
    """A stored cloud: points (n, 3) float32 world [m], view (n,) uint8."""
    with np.load(wh.root / points_path) as data:
        return data["points"], data["view"]


def _standing_rotation(object_id: str, mesh) -> np.ndarray:
    """The object's standing rotation, computed once per process (meshes are content-addressed)."""
    with _STANDING_LOCK:
        if object_id not in _STANDING:
            try:
                _STANDING[object_id] = placement.standing_rotation(mesh)
            except placement.NoStablePose as error:
                _STANDING[object_id] = error
        value = _STANDING[object_id]
    if isinstance(value, placement.NoStablePose):
        raise value
    return value


@task(
    name="render-scene",
    cache_key_fn=keys.render_cache_key,
    persist_result=True,
    task_run_name=cast(Any, _run_name),  # called with ``parameters=`` (Prefect's protocol)
)
def render_scene(
    obj: LabelResult, scene_index: int, warehouse: str, config: RunConfig
) -> SceneResult:
    """Render scene ``scene_index`` of one object; writes its cloud, ``scenes`` and ``scene_pairs``.

    obj : the label task's result (its ``obj`` is the ObjectRef)
    Returns a SceneResult (scene_id, status, reason, n_points, n_pairs, n_visible, n_usable,
    shards). An object without a usable stable pose gives status 'skipped' (recorded in
    ``scenes``); a machine without GL raises ``render.RenderUnavailable``.
    """
    wh = Warehouse(Path(warehouse))
    ref = obj.obj
    object_id = ref.object_id
    scene_id = placement.scene_id_for(object_id, scene_index)
    fingerprint = keys.render_key(ref, scene_index, config)
    scene_config = config.scenes
    mesh = ingest.load_normalised(wh.mesh_path(object_id))
    grasp_poses = GraspSet.from_table(wh.read("grasps", object_id)).poses_by_id()
    pairs = PairSet.from_table(wh.read("pairs", object_id))
    pair_id = pairs.pair_id
    assert pair_id is not None
    settings: dict[str, Any] = {
        "intrinsics_preset": scene_config.intrinsics,
        "voxel_size_m": scene_config.voxel_size_m,
        "depth_noise_m": scene_config.depth_noise_m,
        "seed": config.seed,
    }

    try:
        rotation = _standing_rotation(object_id, mesh)
    except placement.NoStablePose as error:
        row = SceneRecord.skipped(
            scene_id,
            object_id,
            scene_index,
            str(error),
            np.asarray(cameras.intrinsics_preset(scene_config.intrinsics).as_list()),
            **settings,
        )
        skipped_shards = (
            wh.artefact(wh.write("scenes", scene_id, row.to_table(), fingerprint)),
            wh.artefact(
                wh.write(
                    "scene_pairs",
                    scene_id,
                    ScenePairs.empty().to_table(scene_id, object_id),
                    fingerprint,
                )
            ),
        )
        return SceneResult(
            ref, scene_id, scene_index, "skipped", str(error), 0, 0, 0, 0, skipped_shards
        )

    renderer = render.get_renderer(scene_config.platform)
    grippers = [load_gripper(spec) for spec in config.sampling.grippers]  # arm A's first
    result = compose.build_scene(
        renderer,
        mesh,
        object_id,
        rotation,
        grasp_poses,
        pairs.grasp_a,
        pairs.grasp_b,
        scene_config,
        grippers[0],
        config.sampling.approach_distance_m,
        placement.scene_rng(config.seed, ref.source_sha256, scene_index),
        gripper_b=grippers[1] if len(grippers) > 1 else None,
    )
    plan = result.plan
    buffer = io.BytesIO()
    np.savez(buffer, points=result.points, view=result.view)
    path = cloud_path(wh, scene_id)
    atomic_write_bytes(buffer.getvalue(), path)
    scene_pairs = ScenePairs(
        pair_id=pair_id,
        n_points_a=result.n_points_a,
        n_points_b=result.n_points_b,
        visible=result.visible,
        table_collision=result.table_collision,
    )
    usable = scene_pairs.usable
    row = SceneRecord(
        scene_id=scene_id,
        object_id=object_id,
        scene_index=scene_index,
        status="ok",
        reason=None,
        T_world_object=plan.pose_world_object,
        T_object_world=invert_rigid(plan.pose_world_object),
        T_world_camera1=plan.cameras.poses[0],
        T_world_camera2=plan.cameras.poses[1],
        intrinsics=np.asarray(plan.intrinsics.as_list()),
        look_at=plan.cameras.target,
        yaw_rad=plan.yaw,
        camera_radius_m=plan.cameras.radius,
        camera_elevation_rad=plan.cameras.elevation,
        camera_azimuth_rad=plan.cameras.azimuth,
        points_path=wh.relative(path),
        n_points=len(result.points),
        n_points_camera1=int(result.n_points_view[0]),
        n_points_camera2=int(result.n_points_view[1]),
        n_pairs=len(pair_id),
        n_visible=int(result.visible.sum()),
        n_table_collision=int(result.table_collision.sum()),
        n_usable=int(usable.sum()),
        **settings,
    )
    shards = (
        wh.artefact(path),
        wh.artefact(wh.write("scenes", scene_id, row.to_table(), fingerprint)),
        wh.artefact(
            wh.write(
                "scene_pairs", scene_id, scene_pairs.to_table(scene_id, object_id), fingerprint
            )
        ),
    )
    return SceneResult(
        ref,
        scene_id,
        scene_index,
        "ok",
        None,
        n_points=len(result.points),
        n_pairs=len(pair_id),
        n_visible=int(result.visible.sum()),
        n_usable=int(usable.sum()),
        shards=shards,
    )
