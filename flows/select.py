"""Selection on rendered scenes: export a scene's camera cloud, and the closed-loop check.

``export_scene_cloud`` re-renders a stored scene's camera-1 depth (object + table) from the
warehouse (the ``scenes`` row's poses and intrinsics, the normalised mesh) and back-projects it
into that camera's frame: what a depth camera would give. The stored ``clouds/<scene_id>.npz``
hold only object points in the world frame.

``closed_loop`` (a Prefect flow, one task per scene) runs selection on each test scene's
exported cloud alone — the model (when a checkpoint is given), analytic-from-cloud and a random
feasible pair — maps the chosen pairs through the true pose into the object frame, tests them
on the mesh with the grasp stage's exact checks and writes one ``selection_checks`` shard per
scene (key ``scene_id``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from prefect import flow, task

from da2_tasks.config import RunConfig, SelectConfig
from da2_tasks.scenes.cameras import Intrinsics
from da2_tasks.store.warehouse import Warehouse

METHODS = ("model", "analytic", "random")


class SceneUnavailable(ValueError):
    """A scene that cannot be exported (unknown, skipped); the message is one line."""


@dataclass(frozen=True)
class SceneRow:
    scene_id: str
    object_id: str
    pose_world_object: np.ndarray
    pose_world_camera1: np.ndarray
    intrinsics: Intrinsics
    depth_noise_m: float


def read_scene(wh: Warehouse, scene_id: str) -> SceneRow:
    """The ``scenes`` row of a rendered scene. Raises SceneUnavailable."""
    con = wh.connect()
    rows = con.execute(
        "select object_id, status, reason, T_world_object, T_world_camera1, intrinsics, "
        "depth_noise_m from scenes where scene_id = ?",
        [scene_id],
    ).fetchall()
    if not rows:
        raise SceneUnavailable(f"no scene {scene_id!r} in {wh.root}")
    object_id, status, reason, world_object, world_camera, intrinsics, noise = rows[0]
    if status != "ok":
        raise SceneUnavailable(f"scene {scene_id} was skipped: {reason}")
    fx, fy, cx, cy, width, height = intrinsics
    return SceneRow(
        scene_id=scene_id,
        object_id=object_id,
        pose_world_object=np.array(world_object, dtype=np.float64).reshape(4, 4),
        pose_world_camera1=np.array(world_camera, dtype=np.float64).reshape(4, 4),
        intrinsics=Intrinsics(fx, fy, cx, cy, int(width), int(height)),
        depth_noise_m=float(noise),
    )


def export_rng(scene_id: str, config: SelectConfig) -> np.random.Generator:
    """The export's depth-noise generator: (export_seed, scene id) — the same cloud every time."""
    digest = int(hashlib.sha256(scene_id.encode()).hexdigest()[:16], 16)
    return np.random.default_rng(np.random.SeedSequence([config.export_seed, digest]))


def export_scene_cloud(
    wh: Warehouse, scene_id: str, config: RunConfig
) -> tuple[np.ndarray, SceneRow]:
    """Camera 1's full cloud of a stored scene, camera frame (n, 3) float32 [m], and its row."""
    import dataclasses

    from da2_tasks.learning.closed_loop import camera_cloud
    from da2_tasks.objects import ingest
    from da2_tasks.scenes import render

    row = read_scene(wh, scene_id)
    mesh = ingest.load_normalised(wh.mesh_path(row.object_id))
    scene_config = dataclasses.replace(config.scenes, depth_noise_m=row.depth_noise_m)
    renderer = render.get_renderer(scene_config.platform)
    points = camera_cloud(
        renderer,
        mesh,
        row.object_id,
        row.pose_world_object,
        row.pose_world_camera1,
        row.intrinsics,
        scene_config,
        export_rng(scene_id, config.select),
    )
    return points, row


def score_reference(wh: Warehouse) -> tuple[float, float, float]:
    """(msv_max, threshold_medium, threshold_good) of the warehouse's ``pair_scores``: the σ_m
    normaliser and class thresholds of its reference (training) objects."""
    con = wh.connect()
    msv_max = con.execute(
        "select max(msv) from pairs semi join score_reference_objects using (object_id)"
    ).fetchone()[0]
    thresholds = con.execute(
        "select any_value(threshold_medium), any_value(threshold_good) from pair_scores"
    ).fetchone()
    if msv_max is None or thresholds[0] is None:
        raise SceneUnavailable(f"no scored pairs in {wh.root}: run `da2 dataset` first")
    return float(msv_max), float(thresholds[0]), float(thresholds[1])


def test_scenes(wh: Warehouse, split: str) -> tuple[list[str], str]:
    """Scene ids of the split's objects, and a note: all scenes when no ``splits`` table exists."""
    import duckdb

    con = wh.connect()
    try:
        rows = con.execute(
            "select s.scene_id from scenes s join splits p using (object_id) "
            "where s.status = 'ok' and p.split = ? order by s.scene_id",
            [split],
        ).fetchall()
        return [r[0] for r in rows], f"split {split!r}"
    except duckdb.Error:
        rows = con.execute(
            "select scene_id from scenes where status = 'ok' order by scene_id"
        ).fetchall()
        return [r[0] for r in rows], "all scenes (no splits table in this warehouse)"


@task(name="closed-loop-scene", task_run_name="closed-loop-{scene_id}")
def closed_loop_scene(
    warehouse: str,
    scene_id: str,
    config: RunConfig,
    checkpoint: str | None,
    reference: tuple[float, float, float],
) -> dict:
    """Selection on one scene's camera-1 cloud, checked on its mesh; writes its shard."""
    from da2_tasks.learning.select import closed_loop_rows

    wh = Warehouse(Path(warehouse))
    points, row = export_scene_cloud(wh, scene_id, config)
    rows = closed_loop_rows(wh, row, points, config, checkpoint, reference)
    wh.write("selection_checks", scene_id, rows)
    return {"scene_id": scene_id, "n_rows": len(rows["scene_id"])}


@flow(name="closed-loop", log_prints=True)
def closed_loop(
    warehouse: str, config: RunConfig, checkpoint: str | None = None, split: str = "test"
) -> dict:
    """Every scene of the split: selection on its camera-1 cloud alone, checked on the mesh."""
    wh = Warehouse(Path(warehouse))
    scene_ids, note = test_scenes(wh, split)
    reference = score_reference(wh)
    if checkpoint is not None:
        from da2_tasks.learning.checkpoint import load_checkpoint

        _, meta = load_checkpoint(checkpoint)
        reference = (meta.msv_max, meta.threshold_medium, meta.threshold_good)
    for scene_id in scene_ids:  # one task per scene, run in order (rendering is one GL thread)
        closed_loop_scene(warehouse, scene_id, config, checkpoint, reference)
    return {"scenes": scene_ids, "note": note, "reference": reference}
