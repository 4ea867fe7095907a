"""The analytic-from-cloud reference of the evaluation (docs/spec.md §8): the §5 quality Q of
each evaluated pair computed from its scene's voxel cloud alone, as selection computes it
(``cloud.analytic_pair_scores``), with the run's score weights and gripper.

``analytic_scene_q`` scores one scene's evaluated pairs; ``analytic_predictions`` lays the scores
out as ``predictions`` rows (model id ``analytic-cloud``, Q in ``p_good``, ranked by it). numpy
only, no torch.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from da2_tasks.config import ScoreConfig, SelectConfig
from da2_tasks.learning.features import SceneCrops
from da2_tasks.learning.samples import EVAL_SPLITS, Samples
from schemas.records import Predictions

ANALYTIC_MODEL_ID = "analytic-cloud"
NO_Q = -1.0  # the Q of a pair the cloud gives no measure for (ranked last)


def analytic_scene_q(
    crops: SceneCrops,
    camera_world: np.ndarray,
    pose_world_object: np.ndarray,
    grasp_poses: np.ndarray,
    pair_rows: np.ndarray,
    msv_max: float,
    max_width_m: float,
    select: SelectConfig,
    score: ScoreConfig,
) -> np.ndarray:
    """(k,) analytic Q of pairs of one scene, ``NO_Q`` where the cloud gives none.

    crops : the scene's crops (voxel cloud in the canonical frame, the pairs' grasps)
    camera_world : (3,) camera 1's position, world frame [m] (the normals face it)
    pose_world_object : (4, 4) the object's placement; grasp_poses : (g, 4, 4) T_object_tcp by
        grasp id (``GraspSet.poses_by_id``)
    pair_rows : (k,) rows of the pairs in ``crops``
    msv_max : σ_m normaliser [m]; max_width_m : the gripper's opening [m]
    select : contact radius, ω and λ bounds, PCA neighbours (as selection); score : Q's weights
    """
    from da2_tasks.learning import cloud

    canonical = crops.pose_canonical_world
    viewpoint = canonical[:3, :3] @ camera_world + canonical[:3, 3]
    points = crops.points.astype(np.float64)
    normals = cloud.pca_normals(points, select.normal_neighbours, viewpoint)
    tcp = canonical @ pose_world_object @ grasp_poses[crops.grasp_ids]
    q = cloud.analytic_pair_scores(
        points,
        normals,
        tcp,
        crops.row_a[pair_rows],
        crops.row_b[pair_rows],
        msv_max,
        max_width_m,
        score,
        select.contact_radius_m,
        select.omega_max,
        select.lambda_eps_m2,
    )["score"]
    return np.where(np.isfinite(q), q, NO_Q)


def analytic_predictions(samples: Samples, q_by_scene: Mapping[str, np.ndarray]) -> Predictions:
    """The reference's predictions rows: every evaluated sample of each scored scene.

    q_by_scene : scene_id → (k,) Q of that scene's evaluated samples, in sample order
        (``evaluated_rows``)
    """
    rows, q = [], []
    for scene_id, scene_q in q_by_scene.items():
        rows.append(evaluated_rows(samples, samples.scene_ids.index(scene_id)))
        q.append(np.asarray(scene_q, dtype=np.float64))
    index = np.concatenate(rows).astype(np.int64) if rows else np.zeros(0, np.int64)
    values = np.concatenate(q) if q else np.zeros(0)
    probabilities = np.zeros((len(index), 3))
    probabilities[:, 2] = values
    return Predictions(
        scene_id=[samples.scene_ids[s] for s in samples.scene[index]],
        object_id=samples.object_id[index].tolist(),
        pair_id=samples.pair_id[index].astype(np.int32),
        split=samples.split[index].tolist(),
        probabilities=probabilities,
        tie_break=np.zeros(len(index)),
    )


def evaluated_rows(samples: Samples, scene: int) -> np.ndarray:
    """Rows of ``samples`` of scene number ``scene`` on the evaluation splits."""
    return np.flatnonzero((samples.scene == scene) & np.isin(samples.split, EVAL_SPLITS))
