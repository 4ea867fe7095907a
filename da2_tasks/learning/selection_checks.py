"""The closed loop's per-scene check (docs/spec.md §8): selection on a camera cloud alone, the
chosen pairs mapped through the true pose into the object frame and tested on the mesh with the
grasp stage's exact checks (``closed_loop.check_pairs``), as one ``selection_checks`` record.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from da2_tasks.config import RunConfig
from da2_tasks.grasps.gripper import Gripper
from schemas.records import SelectionChecks


def closed_loop_checks(
    points: np.ndarray,
    mesh: Any,
    object_id: str,
    pose_world_object: np.ndarray,
    pose_world_camera1: np.ndarray,
    gripper: Gripper,
    config: RunConfig,
    scorer: Any,
    reference: tuple[float, float, float],
) -> SelectionChecks:
    """Each method's top pair on one scene's camera-1 cloud, checked on the object's mesh.

    points : (n, 3) the camera-frame cloud [m]; mesh : the object's normalised mesh
    pose_world_object, pose_world_camera1 : (4, 4) the scene's true poses
    scorer : a ``select.ModelScorer`` (the "model" method) or None (analytic and random only)
    reference : (msv_max, threshold_medium, threshold_good) of the labels the checks give
    A cloud selection cannot use (too few points, no feasible pair) gives every method's row
    with the reason, never an error.
    """
    from da2_tasks.grasps.sampling import collider_for
    from da2_tasks.learning.closed_loop import check_pairs
    from da2_tasks.learning.select import CloudError, NoFeasiblePair, select_pairs
    from da2_tasks.scenes.canonical import invert_rigid

    msv_max, threshold_medium, threshold_good = reference
    methods: tuple[str, ...] = ("analytic", "random")
    if scorer is not None:
        methods = ("model", *methods)
    model_ids = [scorer.model_id if m == "model" else None for m in methods]
    scene: dict[str, Any] = {
        "n_cloud_points": len(points),
        "msv_max": msv_max,
        "threshold_medium": threshold_medium,
        "threshold_good": threshold_good,
    }
    start = time.perf_counter()
    try:
        candidates, selections = select_pairs(
            points, gripper, config.select, msv_max, methods, 1, scorer, config.score
        )
    except CloudError as error:
        status = "no_pair" if isinstance(error, NoFeasiblePair) else "bad_cloud"
        seconds = time.perf_counter() - start
        return SelectionChecks.failed(
            list(methods), model_ids, status, str(error), seconds, **scene
        )
    seconds = time.perf_counter() - start
    pose_object_camera = invert_rigid(pose_world_object) @ pose_world_camera1
    collider = collider_for(object_id, mesh, gripper, config.sampling.approach_distance_m)
    chosen = [selections[m] for m in methods]
    poses_a = np.einsum(
        "ij,njk->nik", pose_object_camera, np.concatenate([s.poses_a for s in chosen])
    )
    poses_b = np.einsum(
        "ij,njk->nik", pose_object_camera, np.concatenate([s.poses_b for s in chosen])
    )
    checks = check_pairs(
        collider,
        gripper,
        poses_a,
        poses_b,
        pose_world_object,
        config.scenes.table_size_m,
        config.sampling.approach_distance_m,
        msv_max,
        threshold_medium,
        threshold_good,
        config.pairs,
        config.score,
        config.sampling.cone_tan,
    )
    k = len(methods)
    counts = candidates.counts
    label = np.asarray(checks["label"], dtype=np.int8)
    return SelectionChecks(
        method=list(methods),
        model_id=model_ids,
        status=["ok"] * k,
        reason=[None] * k,
        n_object_voxels=np.full(k, counts["voxels"], dtype=np.int64),
        n_grasps=np.full(k, counts["grasps"], dtype=np.int64),
        n_candidates=np.full(k, counts["pairs"], dtype=np.int64),
        selected_score=np.array([s.ranking_score[0] for s in chosen], dtype=np.float64),
        analytic_score=np.array([s.scores["analytic_score"][0] for s in chosen], np.float64),
        mirrored=[bool(s.scores["analytic_mirrored"][0]) for s in chosen],
        T_object_tcp_a=poses_a,
        T_object_tcp_b=poses_b,
        mesh_collision=checks["mesh_collision_a"] | checks["mesh_collision_b"],
        table_collision=np.asarray(checks["table_collision"], dtype=bool),
        gripper_collision=np.asarray(checks["gripper_collision"], dtype=bool),
        collision_free=np.asarray(checks["collision_free"], dtype=bool),
        contacts_found=np.asarray(checks["contacts_found"], dtype=bool),
        antipodal=np.asarray(checks["antipodal"], dtype=bool),
        force_closure=np.asarray(checks["force_closure"], dtype=bool),
        omega=checks["omega"],
        lambda_min=checks["lambda_min"],
        msv=checks["msv"],
        cos_theta_g=checks["cos_theta_g"],
        score=checks["score"],
        label=label,
        good=checks["collision_free"] & checks["force_closure"] & (label == 2),
        seconds=np.full(k, seconds),
        **scene,
    )
