"""Thin Prefect task of the render stage: one task per (object, scene index).

Reads the object's mesh, grasps and pairs → ``da2_tasks.scenes.compose.build_scene`` (placement, two
depth views, the object cloud, every pair's closing-volume counts) → writes the cloud file and
the ``scenes`` and ``scene_pairs`` shards (key ``scene_id``), each atomically.

Warehouse layout added by this stage: ``clouds/<scene_id>.npz`` (uncompressed ``np.savez``:
``points`` (n, 3) float32 world frame [m], ``view`` (n,) uint8), referenced by
``scenes.points_path`` relative to the warehouse.

Cache key (SPEC §9): the object id + the hash of the sampling, pairs and scenes config sections
(the stages this one depends on) with ``scenes_per_object`` left out — scene k does not depend
on how many scenes there are, so raising K renders only the new ones — + the scene index + the
KERNEL_VERSION of every kernel the scene's content goes through (never the warehouse's path).
"""

from __future__ import annotations

import dataclasses
import io
import threading
from pathlib import Path

import numpy as np
from prefect import task

from da2_tasks.config import RunConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.objects import ingest
from da2_tasks.scenes import cameras, canonical, compose, placement, render
from da2_tasks.store.refs import LabelResult, ObjectRef, SceneResult
from da2_tasks.store.warehouse import Warehouse, atomic_write_bytes, fixed_width
from da2_tasks.versions import stage_versions
from flows.keys import gripper_hash, hash_key

CLOUDS_DIR = "clouds"
SCENE_TABLES = ("scenes", "scene_pairs")  # the shards (key: scene_id) a render task writes

_STANDING: dict[str, np.ndarray | placement.NoStablePose] = {}  # object_id → rotation, per process
_STANDING_LOCK = threading.Lock()


def scene_stage_hash(config: RunConfig) -> str:
    """Hash of the config sections a scene depends on, without ``scenes_per_object``."""
    unscaled = dataclasses.replace(
        config, scenes=dataclasses.replace(config.scenes, scenes_per_object=0)
    )
    return unscaled.stage_hash("sampling", "pairs", "scenes")


def render_base_key(obj: ObjectRef, scene_index: int, config: RunConfig) -> str:
    return hash_key(
        "render",
        *stage_versions("render"),
        obj.object_id,
        str(scene_index),
        scene_stage_hash(config),
        gripper_hash(config.sampling.gripper),
    )


def render_cache_key(context, parameters) -> str:
    return render_base_key(parameters["obj"].obj, parameters["scene_index"], parameters["config"])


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


def _nan_pose() -> list[float]:
    return [float("nan")] * 16


@task(
    name="render-scene",
    cache_key_fn=render_cache_key,
    persist_result=True,
    task_run_name="render-{obj.obj.name}-{scene_index}",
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
    fingerprint = render_base_key(ref, scene_index, config)
    scene_config = config.scenes
    mesh = ingest.load_normalised(wh.mesh_path(object_id))
    grasps = wh.read("grasps", object_id)
    pairs = wh.read("pairs", object_id)
    grasp_poses = np.zeros((0, 4, 4))
    if grasps.num_rows:
        poses = fixed_width(grasps, "pose", 16).reshape(-1, 4, 4)
        grasp_ids = grasps.column("grasp_id").to_numpy()
        grasp_poses = np.zeros((int(grasp_ids.max()) + 1, 4, 4))
        grasp_poses[grasp_ids] = poses
    pair_id = pairs.column("pair_id").to_numpy().astype(np.int32)
    grasp_a = pairs.column("grasp_a").to_numpy().astype(np.int64)
    grasp_b = pairs.column("grasp_b").to_numpy().astype(np.int64)
    base = {
        "scene_id": [scene_id],
        "object_id": [object_id],
        "scene_index": [scene_index],
        "intrinsics_preset": [scene_config.intrinsics],
        "voxel_size_m": [scene_config.voxel_size_m],
        "depth_noise_m": [scene_config.depth_noise_m],
        "seed": [config.seed],
    }

    try:
        rotation = _standing_rotation(object_id, mesh)
    except placement.NoStablePose as error:
        nan2 = [float("nan")] * 2
        row = {
            **base,
            "status": ["skipped"],
            "reason": [str(error)],
            "T_world_object": [_nan_pose()],
            "T_object_world": [_nan_pose()],
            "T_world_camera1": [_nan_pose()],
            "T_world_camera2": [_nan_pose()],
            "intrinsics": [cameras.intrinsics_preset(scene_config.intrinsics).as_list()],
            "look_at": [[float("nan")] * 3],
            "yaw_rad": [float("nan")],
            "camera_radius_m": [nan2],
            "camera_elevation_rad": [nan2],
            "camera_azimuth_rad": [nan2],
            "points_path": [None],
            "n_points": [0],
            "n_points_camera1": [0],
            "n_points_camera2": [0],
            "n_pairs": [0],
            "n_visible": [0],
            "n_table_collision": [0],
            "n_usable": [0],
        }
        skipped_shards = (
            wh.artefact(wh.write("scenes", scene_id, row, fingerprint)),
            wh.artefact(
                wh.write("scene_pairs", scene_id, _pair_rows(scene_id, object_id), fingerprint)
            ),
        )
        return SceneResult(
            ref, scene_id, scene_index, "skipped", str(error), 0, 0, 0, 0, skipped_shards
        )

    renderer = render.get_renderer(scene_config.platform)
    result = compose.build_scene(
        renderer,
        mesh,
        object_id,
        rotation,
        grasp_poses,
        grasp_a,
        grasp_b,
        scene_config,
        load_gripper(config.sampling.gripper),
        config.sampling.approach_distance_m,
        placement.scene_rng(config.seed, ref.source_sha256, scene_index),
    )
    plan = result.plan
    buffer = io.BytesIO()
    np.savez(buffer, points=result.points, view=result.view)
    path = cloud_path(wh, scene_id)
    atomic_write_bytes(buffer.getvalue(), path)
    usable = result.visible & ~result.table_collision
    row = {
        **base,
        "status": ["ok"],
        "reason": [None],
        "T_world_object": [plan.pose_world_object.reshape(16)],
        "T_object_world": [canonical.invert_rigid(plan.pose_world_object).reshape(16)],
        "T_world_camera1": [plan.cameras.poses[0].reshape(16)],
        "T_world_camera2": [plan.cameras.poses[1].reshape(16)],
        "intrinsics": [plan.intrinsics.as_list()],
        "look_at": [plan.cameras.target],
        "yaw_rad": [plan.yaw],
        "camera_radius_m": [plan.cameras.radius],
        "camera_elevation_rad": [plan.cameras.elevation],
        "camera_azimuth_rad": [plan.cameras.azimuth],
        "points_path": [wh.relative(path)],
        "n_points": [len(result.points)],
        "n_points_camera1": [int(result.n_points_view[0])],
        "n_points_camera2": [int(result.n_points_view[1])],
        "n_pairs": [len(pair_id)],
        "n_visible": [int(result.visible.sum())],
        "n_table_collision": [int(result.table_collision.sum())],
        "n_usable": [int(usable.sum())],
    }
    shards = (
        wh.artefact(path),
        wh.artefact(wh.write("scenes", scene_id, row, fingerprint)),
        wh.artefact(
            wh.write(
                "scene_pairs",
                scene_id,
                fingerprint=fingerprint,
                rows=_pair_rows(
                    scene_id,
                    object_id,
                    pair_id,
                    result.n_points_a,
                    result.n_points_b,
                    result.visible,
                    result.table_collision,
                ),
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


def _pair_rows(
    scene_id,
    object_id,
    pair_id=None,
    n_points_a=None,
    n_points_b=None,
    visible=None,
    table_collision=None,
) -> dict:
    if pair_id is None:  # a skipped scene: no pair rows
        pair_id = np.zeros(0, dtype=np.int32)
        n_points_a = n_points_b = np.zeros(0, dtype=np.int32)
        visible = table_collision = np.zeros(0, dtype=bool)
    m = len(pair_id)
    return {
        "scene_id": [scene_id] * m,
        "object_id": [object_id] * m,
        "pair_id": pair_id,
        "n_points_a": n_points_a,
        "n_points_b": n_points_b,
        "visible": visible,
        "table_collision": table_collision,
        "usable": visible & ~table_collision,
    }
