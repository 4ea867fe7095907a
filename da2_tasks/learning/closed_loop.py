"""The closed-loop check in simulation (docs/spec.md §8, the paper's Table II without a robot).

A rendered scene's camera-1 cloud (``camera_cloud``: what a depth camera gives — table included,
camera frame) goes through selection alone; the chosen pair is mapped through the true pose,
``T_object_tcp = T_object_world · T_world_camera1 · T_cam_tcp``, and tested on the mesh with the
exact checks of the grasp stage (``check_pairs``):

- collision_free: neither gripper (incl. its approach sweep) touches the mesh
  (``grasps.sampling.MeshCollider``) nor the table box (``scenes.placement.table_collisions``),
  and the two grippers do not overlap (``grasps.collision.grippers_collide``);
- contacts: each finger closes from its inner face (x = ±max_width/2 in the TCP frame) along the
  closing axis towards the other finger; its contact is the first mesh hit (embree ray), its
  normal that face's outward normal; ``contacts_found`` when both fingers of both grippers hit
  before passing each other;
- force_closure: ω < omega_max and λ_min(GGᵀ) ≥ ε of those four contacts (docs/spec.md §5, object
  frame, origin at the centre of mass as in ``pairs``); ``antipodal``: each gripper's contacts
  also pass the friction-cone test of docs/spec.md §4;
- the true score Q (docs/spec.md §5 weights, σ_m over the given normaliser) and its label with the
given
  thresholds (0 bad, 1 medium, 2 good).

No torch, no warehouse: the flow (``flows.select``) reads the rows and writes the table.
"""

from __future__ import annotations

import math

import numpy as np

from da2_tasks.config import PairConfig, SceneConfig, ScoreConfig
from da2_tasks.grasps import measures
from da2_tasks.grasps.collision import grippers_collide
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.scenes import render
from da2_tasks.scenes.placement import poses_in_world, table_collisions

KERNEL_VERSION = "closed-loop-1"  # bump when the exported cloud or the checks change


def camera_cloud(
    renderer,
    mesh,
    mesh_key: str,
    pose_world_object: np.ndarray,
    pose_world_camera: np.ndarray,
    intrinsics,
    config: SceneConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """One camera's full cloud — object and table — in that camera's frame (OpenCV) [m].

    Renders the depth of the object and the table box (``DepthRenderer.render`` with the
    table), keeps every pixel with depth, adds the scene's depth noise (N(0, σ) clipped) and
    back-projects. Returns (n, 3) float32.
    """
    views = renderer.render(
        mesh_key,
        mesh,
        pose_world_object,
        np.asarray(pose_world_camera, dtype=np.float64)[None],
        intrinsics,
        config.znear_m,
        config.zfar_m,
        config.table_size_m,
    )
    depth = views.depth[0]
    valid = depth > 0.0
    noise = render.depth_noise(
        int(valid.sum()), config.depth_noise_m, config.depth_noise_clip_m, rng
    )
    return render.backproject(depth, valid, intrinsics, noise).astype(np.float32)


def finger_contacts(
    engine, mesh, poses: np.ndarray, max_width: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where each gripper's fingers touch the mesh when they close along the closing axis.

    poses : (n, 4, 4) T_object_tcp. Rays start at the fingers' inner faces (x = ±w/2, y = z = 0)
    and run towards each other; the first hit of each is its contact (within w).
    Returns contact1, contact2 (n, 3) [m], normal1, normal2 (n, 3) outward, found (n,) bool
    (both fingers hit, and the +x finger's contact is not beyond the −x finger's).
    """
    from da2_tasks.grasps.sampling import first_hits

    n = len(poses)
    half = max_width / 2.0
    axis = poses[:, :3, 0]
    centre = poses[:, :3, 3]
    origins = np.concatenate([centre + half * axis, centre - half * axis])  # (2n, 3)
    directions = np.concatenate([-axis, axis])
    faces, locations = first_hits(engine, origins, directions)
    distance = np.linalg.norm(locations - origins, axis=1)
    hit = (faces >= 0) & (distance <= max_width)
    normals = np.where(
        hit[:, None], np.asarray(mesh.face_normals)[np.maximum(faces, 0)], np.nan
    )  # (2n, 3)
    contacts = np.where(hit[:, None], locations, np.nan)
    found = hit[:n] & hit[n:]
    order = np.einsum("ni,ni->n", np.nan_to_num(contacts[:n] - contacts[n:]), axis) >= 0.0
    return contacts[:n], contacts[n:], normals[:n], normals[n:], found & order


def check_pairs(
    collider,
    gripper: Gripper,
    poses_a: np.ndarray,
    poses_b: np.ndarray,
    pose_world_object: np.ndarray,
    table_size_m: tuple[float, float, float],
    approach_distance_m: float,
    msv_max: float,
    threshold_medium: float,
    threshold_good: float,
    pairs: PairConfig = PairConfig(),
    score: ScoreConfig = ScoreConfig(),
    cone_tan: float = 0.4,
) -> dict[str, np.ndarray]:
    """The grasp stage's exact checks of n pairs given in the object frame.

    collider : ``grasps.sampling.MeshCollider`` of the mesh (its ``mesh`` and ``engine`` give
        the contacts); poses_a, poses_b : (n, 4, 4) T_object_tcp
    Returns a dict of (n,) arrays: mesh_collision_a/_b, table_collision, gripper_collision,
    collision_free, contacts_found, antipodal, force_closure, omega, lambda_min, msv,
    cos_theta_g, score, label (int8; −1 where no contacts).
    """
    poses_a = np.asarray(poses_a, dtype=np.float64).reshape(-1, 4, 4)
    poses_b = np.asarray(poses_b, dtype=np.float64).reshape(-1, 4, 4)
    n = len(poses_a)
    both = np.concatenate([poses_a, poses_b])
    mesh_hit = collider.collides(both)
    table_hit = table_collisions(
        gripper, poses_in_world(pose_world_object, both), approach_distance_m, table_size_m
    )
    gripper_hit = grippers_collide(gripper, poses_a, poses_b, approach_distance_m)
    out: dict[str, np.ndarray] = {
        "mesh_collision_a": mesh_hit[:n],
        "mesh_collision_b": mesh_hit[n:],
        "table_collision": table_hit[:n] | table_hit[n:],
        "gripper_collision": gripper_hit,
    }
    out["collision_free"] = ~(
        out["mesh_collision_a"] | out["mesh_collision_b"] | out["table_collision"] | gripper_hit
    )
    c1, c2, n1, n2, found = finger_contacts(
        collider.engine, collider.mesh, both, gripper.max_width_m
    )
    pair_found = found[:n] & found[n:]
    cos_max = 1.0 / math.sqrt(1.0 + cone_tan**2)
    chord = np.nan_to_num(c1 - c2)  # contact 2 → contact 1
    unit = chord / np.maximum(np.linalg.norm(chord, axis=1), 1e-12)[:, None]
    cone = (np.einsum("ij,ij->i", np.nan_to_num(n1), unit) >= cos_max) & (
        np.einsum("ij,ij->i", np.nan_to_num(n2), -unit) >= cos_max
    )  # each contact's outward normal faces away from the other contact
    out["contacts_found"] = pair_found
    out["antipodal"] = pair_found & cone[:n] & cone[n:]
    for name in ("omega", "lambda_min", "msv", "cos_theta_g", "score"):
        out[name] = np.full(n, np.nan)
    out["force_closure"] = np.zeros(n, dtype=bool)
    out["label"] = np.full(n, -1, dtype=np.int8)
    rows = np.flatnonzero(pair_found)
    if len(rows):
        contacts = np.stack([c1[rows], c2[rows], c1[n + rows], c2[n + rows]], axis=1)
        normals = np.stack([n1[rows], n2[rows], n1[n + rows], n2[n + rows]], axis=1)
        measured = measures.pair_measures(contacts, normals, pairs.eigen_tol)
        q = (
            score.alpha * (1.0 - measured["omega"])
            + score.beta * measured["msv"] / msv_max
            + score.gamma_w * measured["cos_theta_g"]
        )
        for name in ("omega", "lambda_min", "msv", "cos_theta_g"):
            out[name][rows] = measured[name]
        out["score"][rows] = q
        out["force_closure"][rows] = (measured["omega"] < pairs.omega_max) & (
            measured["lambda_min"] >= pairs.lambda_eps_m2
        )
        out["label"][rows] = np.where(q >= threshold_good, 2, np.where(q >= threshold_medium, 1, 0))
    return out
