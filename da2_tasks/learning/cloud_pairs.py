"""The ``cloud_pairs`` table (issue 20 items 2–3; docs/learning.md, "cloud_pairs"): what selection
proposes on a scene, labelled with what success means.

For one rendered scene: both cameras' full clouds (object and table, re-rendered from the
``scenes`` row as ``closed_loop.camera_views`` does) go through selection; every candidate pair
it proposes is mapped through the true pose and labelled exactly on the mesh
(``closed_loop.label_candidates``: collisions with mesh, table and the other gripper, the true
contacts, force closure, the three measures, Q and its class). Then, per pair with force
closure, the payload (``physics.payload``: the screen's certified bounds decide ``payload_ok``
where they can, the exact conic solver elsewhere) and, for a seeded sample of the
collision-free force-closure pairs, the lift with ``da2 lift``'s simulator (``physics.lift``):

- ``SelectConfig.cloud_pair_lifts`` pairs per scene, a share
  ``cloud_pair_lift_random_share`` of them drawn uniformly (stratum 'random': an unbiased lift
  rate of the candidate set), the rest the pairs of lowest certified peak-force bound among
  those not drawn (stratum 'payload': the pairs that may need the least force; about 0.7 of
  such pairs lift against 0.19 of random ones, so a model trained on success sees positives).
- ``success`` = collision-free ∧ force closure ∧ lifted: known False for every pair that
  collides or has no closure, known for every simulated pair, unknown (null) elsewhere.

Beside the rows, the scene's fused cloud as a model needs it to crop (``cloud_file``): the
arrays of a ``features.SceneCrops`` over the candidate grasps (so the training stage's loader
gathers crops of these pairs exactly as of scene pairs) plus each voxel's normal and camera,
the grasp poses and the frames. No torch, no warehouse: the flow (``flows.cloud_pairs``) reads
the scene and writes the shard and the file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from da2_tasks.config import PhysicsConfig, RunConfig
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.learning import candidates, closed_loop
from schemas.records import LIFT_STRATA, CloudPairs

KERNEL_VERSION = "cloud-pairs-1"  # bump when a row, the lift sample or the cloud file changes


@dataclass(frozen=True)
class SceneCloudPairs:
    """One scene's ``cloud_pairs`` rows, its cloud file's arrays and what the run counted.

    counts : candidates, true pairs (collision-free ∧ force closure), simulated lifts, lifted,
        exact payload solves
    """

    record: CloudPairs
    cloud: dict[str, np.ndarray]
    counts: dict[str, int]


def lift_sample(
    true_rows: np.ndarray,
    peak_bound: np.ndarray,
    n: int,
    random_share: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Which collision-free force-closure pairs to lift, and why.

    true_rows : (t,) rows of the true pairs; peak_bound : (t,) their certified lower bound on
        the peak contact force per kg [N/kg] (inf: certified infeasible)
    n : pairs to simulate (all t when fewer); random_share : the share drawn uniformly
    Returns rows (k,) ascending and their stratum (k,) int8 (rows of ``LIFT_STRATA``).
    """
    true_rows = np.asarray(true_rows, dtype=np.int64)
    k = min(int(n), len(true_rows))
    n_random = min(round(k * random_share), k)
    drawn = rng.choice(len(true_rows), size=n_random, replace=False)
    rest = np.setdiff1d(np.arange(len(true_rows)), drawn)
    tie = rng.random(len(rest))  # seeded tie-break among equal bounds
    by_bound = rest[np.lexsort((tie, np.asarray(peak_bound)[rest]))][: k - n_random]
    rows = np.concatenate([true_rows[drawn], true_rows[by_bound]])
    stratum = np.concatenate(
        [np.zeros(len(drawn), np.int8), np.ones(len(by_bound), np.int8)]
    )  # LIFT_STRATA: random, payload
    order = np.argsort(rows)
    return rows[order], stratum[order]


def exact_payloads(
    points: np.ndarray, normals: np.ndarray, physics: PhysicsConfig, screen, also: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``payload_ok`` at ``physics.payload_kg`` of pairs with force closure, and the exact max
    payload where it was solved: where the screen's bounds do not decide, and for ``also``.

    points, normals : (c, 4, 3) the pairs' true contacts; screen : their
        ``payload.screen_payload_ok``; also : (c,) bool — solve these exactly too (the
        simulated pairs)
    Returns payload_ok (c,) bool, max_payload_kg (c,) float64 (NaN: not solved).
    """
    from da2_tasks.physics import payload

    ok = screen.payload_ok.copy()
    max_kg = np.full(len(points), np.nan)
    exact = np.flatnonzero(~screen.decided | np.asarray(also, dtype=bool))
    if len(exact):
        solved = payload.solve_payload(points[exact], normals[exact], physics)
        max_kg[exact] = solved.max_payload_kg
        undecided = ~screen.decided[exact]
        ok[exact[undecided]] = solved.payload_ok(physics.payload_kg)[undecided]
    return ok, max_kg


def cloud_file(
    judged: closed_loop.LabelledCandidates, gripper: Gripper, pose_world_reference: np.ndarray
) -> dict[str, np.ndarray]:
    """The arrays of a scene's cloud file: ``features.SceneCrops``' fields over the candidate
    grasps (``SceneCrops.from_arrays`` reads them; ``pair_id``, ``row_a``, ``row_b`` are the
    candidate pairs) and, beside them, what else selection saw.

    pose_world_reference : (4, 4) T_world_camera1 (selection's frame in the world)
    Extra arrays: normals (m, 3) float32 (each voxel's towards its own camera), view (m,) int8
    (that camera), cameras (c, 3) camera centres, grasp_poses (g, 4, 4) T_canonical_tcp,
    far_unseen (g,) bool, T_camera_canonical (4, 4) (selection's estimate), T_object_canonical
    (4, 4) (the truth: for analysis, never a model input), table_z (the estimated plane) [m].
    """
    from da2_tasks.learning.features import crop_index
    from da2_tasks.transforms import invert_rigid

    found = judged.found
    prepared = found.cloud
    points = np.asarray(prepared.points, dtype=np.float32)
    grasp_poses = found.grasps.poses
    offsets, indices = crop_index(points, grasp_poses, gripper)
    counts = np.diff(offsets).astype(np.int32)
    a = found.index_a.astype(np.int32)
    b = found.index_b.astype(np.int32)
    pose_world_canonical = pose_world_reference @ prepared.pose_camera_canonical
    return {
        "points": points,
        "pose_canonical_world": invert_rigid(pose_world_canonical),
        "grasp_ids": np.arange(len(grasp_poses), dtype=np.int32),
        "offsets": offsets,
        "indices": indices,
        "pair_id": np.arange(len(a), dtype=np.int32),
        "row_a": a,
        "row_b": b,
        "n_points_a": counts[a],
        "n_points_b": counts[b],
        "normals": prepared.normals.full().astype(np.float32),
        "view": np.asarray(prepared.view, dtype=np.int8),
        "cameras": np.asarray(prepared.cameras, dtype=np.float64),
        "grasp_poses": grasp_poses,
        "far_unseen": np.asarray(found.grasps.occluded, dtype=bool),
        "T_camera_canonical": prepared.pose_camera_canonical,
        "T_object_canonical": judged.pose_object_canonical,
        "table_z": np.float64(prepared.table_z),
    }


def scene_cloud_pairs(
    views,
    truth: closed_loop.SceneTruth,
    gripper: Gripper,
    config: RunConfig,
    reference: candidates.ScoreReference,
    pose_world_reference: np.ndarray,
    cloud_path: str,
) -> SceneCloudPairs:
    """Selection's candidates on one scene's clouds, labelled on the mesh, payloads, a seeded
    sample lifted (module docstring).

    views, truth : as ``closed_loop.judge_scene`` (the cameras' ``cloud.CameraView``s, the mesh
        and the true poses); pose_world_reference : (4, 4) T_world_camera1
    cloud_path : where the flow writes the cloud file (relative), stored in every row
    Raises ``cloud.CloudError`` (a bad cloud) or ``cloud.NoFeasiblePair`` (no candidate).
    """
    judged = closed_loop.label_candidates(views, truth, gripper, config, reference)
    found, labels, grasp_labels = judged.found, judged.labels, judged.grasp_labels
    m = len(found.index_a)
    closed = np.flatnonzero(labels["force_closure"])
    true_rows = np.flatnonzero(labels["true_pair"])
    points, normals = candidates.pair_contacts(
        grasp_labels, found.index_a[closed], found.index_b[closed]
    )
    from da2_tasks.physics import payload

    physics, select = payload.gripper_limited(config.physics, gripper.force_limit_n), config.select

    screen = payload.screen_payload_ok(points, normals, physics, physics.payload_kg)
    bound = np.full(m, np.inf)
    bound[closed] = screen.lower  # certified lower bound on the peak force per kg [N/kg]
    rng = np.random.default_rng([select.seed, closed_loop.CLOUD_PAIRS_STREAM])
    sampled, stratum = lift_sample(
        true_rows,
        bound[true_rows],
        select.cloud_pair_lifts,
        select.cloud_pair_lift_random_share,
        rng,
    )
    payload_ok = np.zeros(m, dtype=bool)
    max_kg = np.full(m, np.nan)
    payload_ok[closed], max_kg[closed] = exact_payloads(
        points, normals, physics, screen, np.isin(closed, sampled)
    )
    lifts = closed_loop.lift_rows(
        truth.mesh, grasp_labels, found, judged.poses, sampled, physics, gripper
    )
    lift_stratum = np.full(m, -1, dtype=np.int8)
    lift_stratum[sampled] = stratum
    lifted = np.zeros(m, dtype=bool)
    rise, slip = np.full(m, np.nan), np.full(m, np.nan)
    pads = np.full(m, -1, dtype=np.int8)
    for row, (held, rise_m, slip_m, touching) in lifts.items():  # the k ≤ 60 simulated pairs
        lifted[row], rise[row], pads[row] = held, rise_m, touching
        slip[row] = np.nan if slip_m is None else slip_m
    grasps = found.grasps
    a, b = found.index_a, found.index_b
    width = np.linalg.norm(grasps.contact1 - grasps.contact2, axis=1)
    record = CloudPairs(
        pair_id=np.arange(m, dtype=np.int32),
        grasp_a=a.astype(np.int32),
        grasp_b=b.astype(np.int32),
        pose_a=grasps.poses[a],
        pose_b=grasps.poses[b],
        width_a=width[a],
        width_b=width[b],
        far_unseen_a=grasps.occluded[a],
        far_unseen_b=grasps.occluded[b],
        n_closing_a=grasps.n_closing[a].astype(np.int32),
        n_closing_b=grasps.n_closing[b].astype(np.int32),
        analytic_score=np.asarray(found.analytic["score"], dtype=np.float64),
        analytic_force_closure=np.asarray(found.analytic["force_closure"], dtype=bool),
        mirrored=np.asarray(found.analytic["mirrored"], dtype=bool),
        **{name: labels[name] for name in EXACT_FLAGS},
        **{name: labels[name] for name in ("omega", "lambda_min", "msv", "cos_theta_g")},
        score=labels["score"],
        label=labels["label"].astype(np.int8),
        payload_ok=payload_ok,
        max_payload_kg=max_kg,
        lift_stratum=lift_stratum,
        lifted=lifted,
        lift_rise_m=rise,
        lift_slip_m=slip,
        pads_touching=pads,
        cloud_path=cloud_path,
        msv_max=reference.msv_max,
        threshold_medium=reference.threshold_medium,
        threshold_good=reference.threshold_good,
    )
    counts = {
        "n_candidates": m,
        "n_true": len(true_rows),
        "n_lifts": len(sampled),
        "n_lifted": int(lifted.sum()),
        "n_exact_payloads": int(np.isfinite(max_kg).sum()),
        **{f"n_lifts_{name}": int((stratum == k).sum()) for k, name in enumerate(LIFT_STRATA)},
    }
    return SceneCloudPairs(record, cloud_file(judged, gripper, pose_world_reference), counts)


EXACT_FLAGS = (
    "mesh_collision_a",
    "mesh_collision_b",
    "table_collision",
    "gripper_collision",
    "collision_free",
    "contacts_found",
    "antipodal",
    "force_closure",
)
