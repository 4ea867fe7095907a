"""Exact labels of the pairs selection proposes on a cloud (docs/spec.md §8, "training data for
the picker"; issue 20 item 3).

Selection finds its candidates on a camera cloud; here each is judged on the true mesh, through
the scene's true pose, with the grasp stage's exact checks, so a model can be trained on (and a
picker judged by) what selection actually proposes:

- per grasp (``label_grasps``, each grasp of the candidate set once): the gripper with its
  approach sweep against the mesh (``grasps.collision.MeshCollider``: rays, containment, FCL)
  and against the table box (``scenes.placement.table_collisions``); the contacts the closing
  fingers make (``finger_contacts``: each finger's inner face runs along the closing axis to
  the first mesh hit, embree), and whether they pass the friction-cone test (antipodal);
- per pair (``label_pairs``, vectorised over the pairs): gripper–gripper overlap
  (``grasps.collision.grippers_collide``), ω, λ_min, σ_m, cos θ_G of the four true contacts
  (``grasps.measures``, object frame with the centre of mass at the origin as in ``pairs``),
  force closure (ω < omega_max ∧ λ_min ≥ ε), the score Q (docs/spec.md §5 weights, σ_m over the
  given normaliser), its class (0 bad, 1 medium, 2 good; −1 without contacts) and, optionally,
  whether the force-optimised payload holds ``physics.payload_kg`` (``physics.payload``).

``part_collisions`` says which gripper part hits the mesh (pads, linkages, palm) at the grasp
pose and whether only the approach sweep does: the failure breakdown of the closed loop.
No torch, no warehouse.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from da2_tasks.config import PairConfig, PhysicsConfig, ScoreConfig
from da2_tasks.grasps import measures
from da2_tasks.grasps.collision import MeshCollider, first_hits, grippers_collide
from da2_tasks.grasps.gripper import Gripper
from da2_tasks.scenes.placement import poses_in_world, table_collisions
from schemas import records

KERNEL_VERSION = "candidates-1"  # bump when a label's definition changes


@dataclass(frozen=True)
class ScoreReference:
    """What turns measures into a score and a class: the training split's σ_m normaliser [m]
    and the class thresholds of Q (``pair_scores``, or a checkpoint's)."""

    msv_max: float
    threshold_medium: float
    threshold_good: float


@dataclass(frozen=True)
class GraspLabels:
    """Exact per-grasp truth (arrays of shape (g,) unless noted), object frame.

    mesh_collision, table_collision : the gripper (incl. approach sweep) hits the mesh / table
    contact1, contact2 : (g, 3) where the +x / −x finger touches the mesh [m] (NaN: no hit)
    normal1, normal2 : (g, 3) outward mesh normals there (NaN: no hit)
    contacts_found : both fingers hit before passing each other
    antipodal : contacts found and both pass the friction-cone test (docs/spec.md §4)
    """

    mesh_collision: np.ndarray
    table_collision: np.ndarray
    contact1: np.ndarray
    contact2: np.ndarray
    normal1: np.ndarray
    normal2: np.ndarray
    contacts_found: np.ndarray
    antipodal: np.ndarray

    def take(self, rows: np.ndarray) -> GraspLabels:
        """The labels of some grasps (rows)."""
        return GraspLabels(
            **{f.name: getattr(self, f.name)[rows] for f in dataclasses.fields(self)}
        )


def finger_contacts(
    engine, mesh, poses: np.ndarray, max_width: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where each gripper's fingers touch the mesh when they close along the closing axis.

    poses : (n, 4, 4) T_object_tcp. Rays start at the fingers' inner faces (x = ±w/2, y = z = 0)
    and run towards each other; the first hit of each is its contact (within w).
    Returns contact1, contact2 (n, 3) [m], normal1, normal2 (n, 3) outward, found (n,) bool
    (both fingers hit, and the +x finger's contact is not beyond the −x finger's).
    """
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


def label_grasps(
    collider: MeshCollider,
    gripper: Gripper,
    poses: np.ndarray,
    pose_world_object: np.ndarray,
    table_size_m: tuple[float, float, float],
    approach_distance_m: float,
    cone_tan: float,
) -> GraspLabels:
    """Exact per-grasp truth of grasps given in the object frame.

    collider : the mesh's ``MeshCollider`` (built with ``approach_distance_m``; its ``mesh`` and
        ``engine`` give the contacts); poses : (g, 4, 4) T_object_tcp
    pose_world_object : (4, 4) — where the object stands on the table (the table's top is z = 0)
    cone_tan : γ of the friction-cone test (docs/spec.md §4)
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    mesh_hit = collider.collides(poses)
    table_hit = table_collisions(
        gripper, poses_in_world(pose_world_object, poses), approach_distance_m, table_size_m
    )
    c1, c2, n1, n2, found = finger_contacts(
        collider.engine, collider.mesh, poses, gripper.max_width_m
    )
    cos_max = 1.0 / math.sqrt(1.0 + cone_tan**2)
    chord = np.nan_to_num(c1 - c2)  # contact 2 → contact 1
    unit = chord / np.maximum(np.linalg.norm(chord, axis=1), 1e-12)[:, None]
    cone = (np.einsum("ij,ij->i", np.nan_to_num(n1), unit) >= cos_max) & (
        np.einsum("ij,ij->i", np.nan_to_num(n2), -unit) >= cos_max
    )  # each contact's outward normal faces away from the other contact
    return GraspLabels(
        mesh_collision=mesh_hit,
        table_collision=table_hit,
        contact1=c1,
        contact2=c2,
        normal1=n1,
        normal2=n2,
        contacts_found=found,
        antipodal=found & cone,
    )


def label_pairs(
    grasps: GraspLabels,
    poses: np.ndarray,
    index_a: np.ndarray,
    index_b: np.ndarray,
    gripper: Gripper,
    approach_distance_m: float,
    reference: ScoreReference,
    pairs: PairConfig = PairConfig(),
    score: ScoreConfig = ScoreConfig(),
    physics: PhysicsConfig | None = None,
) -> dict[str, np.ndarray]:
    """Exact truth of pairs of labelled grasps.

    grasps : ``label_grasps`` of the g grasps; poses : (g, 4, 4) T_object_tcp
    index_a, index_b : (m,) int — the pairs, rows of ``grasps``
    physics : also decide payload_ok at ``physics.payload_kg`` (screen, then the exact conic
        solver; None: skip, the column is all False)
    Returns a dict of (m,) arrays: mesh_collision_a/_b, table_collision, gripper_collision,
    collision_free, contacts_found, antipodal, force_closure, omega, lambda_min, msv,
    cos_theta_g, score (NaN where no contacts), label (int8; −1 where no contacts),
    payload_ok, true_pair (collision-free ∧ force closure) and good (true_pair ∧ label 2).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    a = np.asarray(index_a, dtype=np.int64)
    b = np.asarray(index_b, dtype=np.int64)
    m = len(a)
    out: dict[str, np.ndarray] = {
        "mesh_collision_a": grasps.mesh_collision[a],
        "mesh_collision_b": grasps.mesh_collision[b],
        "table_collision": grasps.table_collision[a] | grasps.table_collision[b],
        "gripper_collision": grippers_collide(gripper, poses[a], poses[b], approach_distance_m),
    }
    out["collision_free"] = ~(
        out["mesh_collision_a"]
        | out["mesh_collision_b"]
        | out["table_collision"]
        | out["gripper_collision"]
    )
    found = grasps.contacts_found[a] & grasps.contacts_found[b]
    out["contacts_found"] = found
    out["antipodal"] = grasps.antipodal[a] & grasps.antipodal[b]
    for name in ("omega", "lambda_min", "msv", "cos_theta_g", "score"):
        out[name] = np.full(m, np.nan)
    out["force_closure"] = np.zeros(m, dtype=bool)
    out["label"] = np.full(m, -1, dtype=np.int8)
    out["payload_ok"] = np.zeros(m, dtype=bool)
    rows = np.flatnonzero(found)
    if len(rows):
        ok = grasps.contacts_found
        safe = lambda x: np.where(ok[:, None], x, 0.0)  # noqa: E731 — NaN-free per-grasp input
        c1, c2, n1, n2 = (
            safe(grasps.contact1),
            safe(grasps.contact2),
            safe(grasps.normal1),
            safe(grasps.normal2),
        )
        wrench = measures.grasp_wrench(c1, c2, n1, n2)  # (g, 6)
        gram = measures.grasp_gram(c1, c2)  # (g, 6, 6)
        ra, rb = a[rows], b[rows]
        omega = measures.omega(wrench[ra], wrench[rb])
        lam, cos = measures.pair_eigen_measures(gram, ra, rb, pairs.eigen_tol)
        msv = measures.msv(lam)
        q = score.alpha * (1.0 - omega) + score.beta * msv / reference.msv_max + score.gamma_w * cos
        out["omega"][rows], out["lambda_min"][rows] = omega, lam
        out["msv"][rows], out["cos_theta_g"][rows], out["score"][rows] = msv, cos, q
        out["force_closure"][rows] = (omega < pairs.omega_max) & (lam >= pairs.lambda_eps_m2)
        out["label"][rows] = np.where(
            q >= reference.threshold_good, 2, np.where(q >= reference.threshold_medium, 1, 0)
        )
        if physics is not None:
            from da2_tasks.physics import payload

            closed = rows[out["force_closure"][rows]]
            if len(closed):
                points, normals = records.pair_contacts(c1, c2, n1, n2, a[closed], b[closed])
                ok_payload, _ = payload.decide_payload_ok(
                    points, normals, physics, physics.payload_kg
                )
                out["payload_ok"][closed] = ok_payload
    out["true_pair"] = out["collision_free"] & out["force_closure"]
    out["good"] = out["true_pair"] & (out["label"] == 2)
    return out


def pair_contacts(
    grasps: GraspLabels, index_a: np.ndarray, index_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The four true contacts and normals of pairs, order a.p1, a.p2, b.p1, b.p2: (m, 4, 3) each."""
    return records.pair_contacts(
        grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2, index_a, index_b
    )


PART_GROUPS = {"pad": "finger_pad", "linkage": "linkage", "palm": "palm"}  # name prefixes


def part_collisions(
    mesh, gripper: Gripper, poses: np.ndarray, approach_distance_m: float
) -> dict[str, np.ndarray]:
    """Which gripper parts hit the mesh, for a few poses (the closed loop's failure breakdown).

    poses : (n, 4, 4) T_object_tcp. Returns (n,) bool arrays: ``pad_pos`` (the +x pad, on the
    seed contact's side), ``pad_neg`` (the −x pad, the far side), ``linkage`` and ``palm`` at the
    grasp pose itself (no sweep), and ``sweep_only`` (the swept gripper hits, the unswept one
    does not: only the approach path collides). Builds one collider per part: use on the few
    colliding picks, not on every candidate.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    names = gripper.part_names

    def sub_gripper(rows: list[int]) -> Gripper:
        return dataclasses.replace(
            gripper,
            part_names=tuple(names[r] for r in rows),
            box_min=gripper.box_min[rows],
            box_max=gripper.box_max[rows],
        )

    groups = {
        "pad_pos": [i for i, n in enumerate(names) if n == "finger_pad_pos"],
        "pad_neg": [i for i, n in enumerate(names) if n == "finger_pad_neg"],
        "linkage": [i for i, n in enumerate(names) if n.startswith("linkage")],
        "palm": [i for i, n in enumerate(names) if n.startswith("palm")],
    }
    out = {}
    for part, rows in groups.items():  # four parts, each one collider
        out[part] = (
            MeshCollider(mesh, sub_gripper(rows), 0.0).collides(poses)
            if rows and len(poses)
            else np.zeros(len(poses), dtype=bool)
        )
    at_pose = np.zeros(len(poses), dtype=bool)
    for part in groups:
        at_pose |= out[part]
    swept = (
        MeshCollider(mesh, gripper, approach_distance_m).collides(poses) if len(poses) else at_pose
    )
    out["sweep_only"] = swept & ~at_pose
    return out
