"""Exact labels of selection's candidate pairs (learning/candidates.py) on a board whose truth is
known: contacts on its faces, force closure, score and class, payload, collisions with the mesh,
the table and the other gripper, and which gripper part hits."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from da2_tasks.config import PairConfig, PhysicsConfig, ScoreConfig
from da2_tasks.grasps import measures
from da2_tasks.grasps.collision import MeshCollider
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import candidates
from da2_tasks.learning.closed_loop import check_pairs

APPROACH = 0.05
TABLE = (1.2, 1.2, 0.05)
REFERENCE = candidates.ScoreReference(msv_max=0.08, threshold_medium=0.5, threshold_good=0.6)


@pytest.fixture(scope="module")
def board():
    """A 0.6 × 0.04 × 0.4 m board standing on the table (object origin at its centre) and a
    10 cm lid 0.16 m above the middle of its top (a gripper's pre-grasp sweep can hit what its
    pose does not)."""
    slab = trimesh.creation.box(extents=(0.6, 0.04, 0.4))
    lid = trimesh.creation.box(extents=(0.1, 0.2, 0.02))
    lid.apply_translation((0.0, 0.0, 0.2 + 0.16 + 0.01))
    return trimesh.util.concatenate([slab, lid])


def _pose(centre, closing, approach) -> np.ndarray:
    """T_object_tcp from a centre, a closing axis (+x) and an approach (+z)."""
    x = np.asarray(closing, dtype=float)
    z = np.asarray(approach, dtype=float)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, np.cross(z, x), z, centre
    return pose


def _poses() -> np.ndarray:
    down, across = (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)  # approach from above, squeeze the 4 cm
    return np.stack(
        [
            _pose((-0.2, 0.0, 0.19), across, down),  # 0: on the top edge, left
            _pose((0.2, 0.0, 0.19), across, down),  # 1: on the top edge, right
            _pose((0.0, 0.0, 0.0), across, down),  # 2: inside the board
            _pose((0.0, 0.0, 0.08), across, down),  # 3: pads beside the board, palm in it
            _pose((-0.1, 0.0, -0.19), across, (0.0, 0.0, 1.0)),  # 4: from below: the table
            _pose((-0.17, 0.0, 0.19), across, down),  # 5: 3 cm from grasp 0: grippers overlap
        ]
    )


def _label(board, poses, physics=None):
    gripper = load_gripper()
    collider = MeshCollider(board, gripper, APPROACH)
    world_object = np.eye(4)
    world_object[2, 3] = 0.2  # the board's bottom on the table top
    grasps = candidates.label_grasps(collider, gripper, poses, world_object, TABLE, APPROACH, 0.4)
    return gripper, grasps, world_object


def test_grasp_labels_contacts_on_the_faces_and_collisions(board):
    poses = _poses()
    _, grasps, _ = _label(board, poses)
    np.testing.assert_array_equal(grasps.mesh_collision, [False, False, True, True, False, False])
    np.testing.assert_array_equal(grasps.table_collision, [False, False, False, False, True, False])
    free = [0, 1, 5]
    assert grasps.contacts_found[free].all() and grasps.antipodal[free].all()
    _, distance, _ = trimesh.proximity.closest_point(board, grasps.contact1[free])
    np.testing.assert_allclose(distance, 0.0, atol=1e-6)
    np.testing.assert_allclose(grasps.contact1[free, 1], 0.02, atol=1e-6)  # the +y face
    np.testing.assert_allclose(grasps.contact2[free, 1], -0.02, atol=1e-6)
    np.testing.assert_allclose(grasps.normal1[free], [[0, 1, 0]] * 3, atol=1e-9)
    np.testing.assert_allclose(grasps.normal2[free], [[0, -1, 0]] * 3, atol=1e-9)


def test_pair_labels_match_the_measures_and_are_swap_invariant(board):
    poses = _poses()
    gripper, grasps, _ = _label(board, poses)
    a, b = np.array([0, 0, 0, 0]), np.array([1, 2, 4, 5])
    labels = candidates.label_pairs(grasps, poses, a, b, gripper, APPROACH, REFERENCE)
    np.testing.assert_array_equal(labels["collision_free"], [True, False, False, False])
    np.testing.assert_array_equal(labels["gripper_collision"], [False, False, False, True])
    np.testing.assert_array_equal(labels["table_collision"], [False, False, True, False])
    assert labels["true_pair"][0] and labels["force_closure"][0]
    contacts = np.stack(
        [grasps.contact1[0], grasps.contact2[0], grasps.contact1[1], grasps.contact2[1]]
    )[None]
    normals = np.stack(
        [grasps.normal1[0], grasps.normal2[0], grasps.normal1[1], grasps.normal2[1]]
    )[None]
    expected = measures.pair_measures(contacts, normals, PairConfig().eigen_tol)
    for name in ("omega", "lambda_min", "msv", "cos_theta_g"):
        np.testing.assert_allclose(labels[name][0], expected[name][0], rtol=1e-9, atol=1e-12)
    score = ScoreConfig()
    q = (
        score.alpha * (1 - expected["omega"][0])
        + score.beta * expected["msv"][0] / REFERENCE.msv_max
        + score.gamma_w * expected["cos_theta_g"][0]
    )
    assert labels["score"][0] == pytest.approx(q)
    label = 2 if q >= REFERENCE.threshold_good else 1 if q >= REFERENCE.threshold_medium else 0
    assert labels["label"][0] == label
    swapped = candidates.label_pairs(grasps, poses, b, a, gripper, APPROACH, REFERENCE)
    for name in ("collision_free", "force_closure", "label", "true_pair", "good"):
        np.testing.assert_array_equal(swapped[name], labels[name])
    for name in ("omega", "msv", "cos_theta_g", "score"):
        np.testing.assert_allclose(swapped[name], labels[name], rtol=1e-9, equal_nan=True)
    # check_pairs (the closed loop's per-pick checks) is the same labelling
    checked = check_pairs(
        MeshCollider(board, gripper, APPROACH),
        gripper,
        poses[a],
        poses[b],
        _label(board, poses)[2],
        TABLE,
        APPROACH,
        REFERENCE.msv_max,
        REFERENCE.threshold_medium,
        REFERENCE.threshold_good,
    )
    for name in ("collision_free", "force_closure", "label"):
        np.testing.assert_array_equal(checked[name], labels[name])


def test_payload_of_the_squeezed_board(board):
    """Two grippers squeezing a board hold below 2 · 2μ F_grip / g (README's calibration)."""
    poses = _poses()
    gripper, grasps, _ = _label(board, poses)
    limit = 2 * 2 * 0.4 * 60.0 / 9.81  # ≈ 9.8 kg
    for payload_kg, expected in ((0.8 * limit, True), (1.2 * limit, False)):
        physics = PhysicsConfig(payload_kg=payload_kg)
        labels = candidates.label_pairs(
            grasps, poses, [0], [1], gripper, APPROACH, REFERENCE, physics=physics
        )
        assert labels["payload_ok"][0] == expected


def test_part_collisions_name_the_part(board):
    gripper = load_gripper()
    across, down = (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)
    under_lid = _pose((0.0, 0.0, 0.19), across, down)
    off_centre = _pose((0.2, 0.03, 0.19), across, down)  # 3 cm along +x: the −x pad on the board
    poses = np.concatenate([_poses()[[2, 3, 0]], under_lid[None], off_centre[None]])
    hit = candidates.part_collisions(board, gripper, poses, APPROACH)
    # 2 (TCP inside the board) and 3: the palm sits in the board, the pads beside it
    np.testing.assert_array_equal(hit["palm"], [True, True, False, False, False])
    np.testing.assert_array_equal(hit["pad_neg"], [False, False, False, False, True])
    for part in ("pad_pos", "linkage"):
        np.testing.assert_array_equal(hit[part], [False] * 5)
    # under the lid the pose is free (its palm ends 3 cm below), its 5 cm sweep is not
    np.testing.assert_array_equal(hit["sweep_only"], [False, False, False, True, False])
    assert MeshCollider(board, gripper, APPROACH).collides(under_lid[None])[0]


def test_analytic_payload_from_a_dense_cloud_equals_the_exact_one(board):
    """With the true surface as the cloud, the cloud's contacts are the true ones, so the
    payload from the cloud alone (centre of mass at the origin) equals the exact payload."""
    from da2_tasks.learning.cloud import analytic_pair_payload
    from da2_tasks.physics import payload

    slab = trimesh.creation.box(extents=(0.6, 0.04, 0.4))
    points, faces = trimesh.sample.sample_surface(slab, 150_000, seed=0)
    poses = _poses()
    _, grasps, _ = _label(board, poses)
    physics = PhysicsConfig()
    kg = analytic_pair_payload(
        points, slab.face_normals[faces], poses, [0, 0], [1, 5], np.array([True, False]), physics, 5
    )
    assert np.isnan(kg[1])  # not eligible: not solved
    contacts, normals = candidates.pair_contacts(grasps, np.array([0]), np.array([1]))
    exact = payload.solve_payload(contacts, normals, physics).max_payload_kg[0]
    assert kg[0] == pytest.approx(exact, rel=1e-4)


def test_analytic_payload_about_a_centre_is_the_payload_of_the_moved_cloud():
    """``centre`` is where gravity acts: the payload about it equals the payload of the cloud
    and grasps moved so that it is the origin; beyond the pair it is less (the pair holds a
    torque as well as the weight)."""
    from da2_tasks.learning.cloud import analytic_pair_payload

    slab = trimesh.creation.box(extents=(0.6, 0.04, 0.4))
    points, faces = trimesh.sample.sample_surface(slab, 60_000, seed=1)
    normals = slab.face_normals[faces]
    down, across = (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)
    poses = np.stack(
        [_pose((-0.2, 0.0, 0.19), across, down), _pose((0.1, 0.0, 0.19), across, down)]
    )
    pair = ([0], [1], np.array([True]), PhysicsConfig(), 1)
    centre = np.array([0.25, 0.0, -0.05])  # beyond the pair (x = -0.2, 0.1)
    moved = poses.copy()
    moved[:, :3, 3] -= centre
    kg = analytic_pair_payload(points, normals, poses, *pair, centre=centre)
    kg_moved = analytic_pair_payload(points - centre, normals, moved, *pair)
    assert np.isfinite(kg[0]) and kg[0] == pytest.approx(kg_moved[0], rel=1e-9)
    assert kg[0] < analytic_pair_payload(points, normals, poses, *pair)[0]


def test_an_empty_candidate_set_gives_empty_labels(board):
    poses = np.zeros((0, 4, 4))
    gripper, grasps, _ = _label(board, poses)
    labels = candidates.label_pairs(
        grasps, poses, [], [], gripper, APPROACH, REFERENCE, physics=PhysicsConfig()
    )
    assert labels and all(len(values) == 0 for values in labels.values())
