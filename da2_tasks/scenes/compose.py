"""One scene end to end: place → render both views → object cloud → every pair's counts.

The composition of ``placement`` (pure numpy), ``render`` (OpenGL) and ``crops`` (closing
volumes); it takes a renderer object (``render.DepthRenderer``) made once per process. Its
output is versioned by ``placement.KERNEL_VERSION`` (with ``render`` and ``crops``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from da2_tasks.config import SceneConfig
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.scenes import crops, render
from da2_tasks.scenes.placement import ScenePlan, plan_scene, poses_in_world, table_collisions

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class SceneResult:
    """A rendered scene and its pairs.

    points : (n, 3) float32 — object points from both views, world frame [m]
    view : (n,) uint8 — 0 camera 1, 1 camera 2
    n_points_view : (2,) int64 — points per view (before any voxel downsampling)
    n_points_a, n_points_b : (m,) int32 — stored points in each gripper's closing volume
    visible : (m,) bool — both counts ≥ min_points (docs/spec.md §7)
    table_collision : (m,) bool — either gripper or its approach intersects the table
    """

    plan: ScenePlan
    points: np.ndarray
    view: np.ndarray
    n_points_view: np.ndarray
    n_points_a: np.ndarray
    n_points_b: np.ndarray
    visible: np.ndarray
    table_collision: np.ndarray


def build_scene(
    renderer: render.DepthRenderer,
    mesh: trimesh.Trimesh,
    mesh_key: str,
    rotation: np.ndarray,
    grasp_poses: np.ndarray,
    grasp_a: np.ndarray,
    grasp_b: np.ndarray,
    config: SceneConfig,
    gripper: Gripper,
    approach_distance_m: float,
    rng: np.random.Generator,
    gripper_b: Gripper | None = None,
) -> SceneResult:
    """Place, render both views, build the object cloud, count every pair's points.

    renderer : da2_tasks.render.DepthRenderer (reused across scenes)
    mesh : trimesh.Trimesh, object frame; mesh_key : its identity (the object id), so the
    renderer uploads it once for all of the object's scenes
    rotation : (3, 3) the standing rotation (``standing_rotation``)
    grasp_poses : (g, 4, 4) T_object_tcp; grasp_a, grasp_b : (m,) indices into grasp_poses
    gripper : the grippers' model, arm A's only when ``gripper_b`` (arm B's, mixed pairs) is
    given: each grasp's closing volume and boxes are its own gripper's
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    plan = plan_scene(vertices, rotation, config, rng)
    points, view, n_points_view = render.render_cloud(
        renderer,
        mesh,
        mesh_key,
        plan.pose_world_object,
        plan.cameras.poses,
        plan.intrinsics,
        config,
        rng,
    )
    poses_world = poses_in_world(plan.pose_world_object, np.asarray(grasp_poses, dtype=np.float64))
    n_points_a, n_points_b = crops.pair_counts(
        points, poses_world, grasp_a, grasp_b, gripper, gripper_b
    )

    def hits_table(used: np.ndarray, each: Gripper) -> np.ndarray:
        """(g,) bool: does each grasp of ``used`` (once each) with ``each`` hit the table?"""
        used = np.unique(used)
        hits = np.zeros(len(poses_world), dtype=bool)
        hits[used] = table_collisions(
            each, poses_world[used], approach_distance_m, config.table_size_m
        )
        return hits

    if gripper_b is None:
        hits_a = hits_b = hits_table(np.concatenate([grasp_a, grasp_b]), gripper)
    else:
        hits_a, hits_b = hits_table(grasp_a, gripper), hits_table(grasp_b, gripper_b)
    return SceneResult(
        plan=plan,
        points=points,
        view=view,
        n_points_view=n_points_view,
        n_points_a=n_points_a.astype(np.int32),
        n_points_b=n_points_b.astype(np.int32),
        visible=(n_points_a >= config.min_points) & (n_points_b >= config.min_points),
        table_collision=hits_a[grasp_a] | hits_b[grasp_b],
    )
