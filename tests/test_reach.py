"""Dual-arm reachability kernels: kinematics, IK, capsule distances, the per-pair decision."""

from __future__ import annotations

import json

import numpy as np
import pytest

from da2_tasks.config import ReachConfig
from da2_tasks.reach import kernel
from da2_tasks.reach.arms import load_setup, parse_setup, setup_hash, setup_path
from da2_tasks.reach.capsules import point_box_distance, segment_distance
from schemas.records import ASSIGNMENTS

TABLE = (1.2, 1.2, 0.05)
CONFIG = ReachConfig()


def top_down(x: float, y: float, z: float, closing=(0.0, 1.0, 0.0)) -> np.ndarray:
    """A TCP pose approaching straight down (+z of the TCP = world −z)."""
    pose = np.eye(4)
    approach = np.array([0.0, 0.0, -1.0])
    closing = np.asarray(closing, dtype=float)
    pose[:3, 0], pose[:3, 2] = closing, approach
    pose[:3, 1] = np.cross(approach, closing)
    pose[:3, 3] = (x, y, z)
    return pose


def reach(setup, poses: list[np.ndarray], cloud=None) -> kernel.SceneReach:
    """One pair (grasp 0, grasp 1) of world TCP poses (T_world_object = identity)."""
    return kernel.scene_reach(
        setup, np.eye(4), np.stack(poses), np.array([0]), np.array([1]), cloud, TABLE, CONFIG
    )


def random_rotations(rng, n: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()


def test_dh_forward_kinematics_matches_the_ik_package():
    import ur_analytic_ik

    model = load_setup().model
    q = np.random.default_rng(0).uniform(-2 * np.pi, 2 * np.pi, (200, 6))
    ours = model.flange(q)
    theirs = np.stack([ur_analytic_ik.ur5e.forward_kinematics(*row) for row in q])
    assert np.abs(ours - theirs).max() < 1e-12
    # the official UR5e DH table
    np.testing.assert_allclose(model.dh_d, [0.1625, 0, 0, 0.1333, 0.0997, 0.0996])
    np.testing.assert_allclose(model.dh_a, [0, -0.425, -0.3922, 0, 0, 0])
    assert 0.15 <= model.T_flange_tcp[2, 3] <= 0.17  # the 2F-85 + coupling


def test_the_tcp_is_the_coupling_then_the_grippers_own_offset():
    from da2_tasks.grasps.gripper import load_gripper

    ur5e = load_setup("ur5e_pair")
    # UR5e + 2F-85: bit for bit the 0.1548 m the setup file held before its gripper was data
    # (so its reach tables are unchanged)
    before = np.eye(4)
    before[2, 3] = 0.1548
    assert ur5e.model.gripper == "robotiq_2f85"
    assert np.array_equal(ur5e.model.T_flange_tcp, before)
    # another gripper moves the TCP: coupling ∘ that gripper's mounting face → TCP, and the
    # TCP poses of the forward kinematics follow
    for name in ("franka_hand", "robotiq_2f140"):
        gripper = load_gripper(name)
        setup = load_setup("ur5e_pair", gripper)
        expected = ur5e.model.T_flange_mount @ gripper.T_flange_tcp
        np.testing.assert_array_equal(setup.model.T_flange_tcp, expected)
        assert setup.model.gripper == name
        assert abs(setup.model.T_flange_tcp[2, 3] - (0.0139 + gripper.T_flange_tcp[2, 3])) < 1e-15
        q = np.random.default_rng(1).uniform(-np.pi, np.pi, (20, 6))
        np.testing.assert_allclose(setup.model.tcp(q), ur5e.model.flange(q) @ expected)
        assert not np.allclose(setup.model.tcp(q), ur5e.model.tcp(q))
    assert load_setup("ur5e_pair").model.gripper == "robotiq_2f85"  # the cached default kept


def test_every_ik_solution_reproduces_its_target(rng):
    setup = load_setup()
    model = setup.model
    # targets the arm can reach: TCP poses of random configurations, in the world frame
    q = rng.uniform(-np.pi, np.pi, (60, 6))
    T_world_tcp = setup.T_world_base[0] @ model.tcp(q)
    solutions = kernel.solve_arm(
        model, setup.T_world_base[0], T_world_tcp, kernel.table_box(TABLE), None, CONFIG
    )
    found = np.isfinite(solutions.q).all(axis=-1)
    assert found.sum(axis=1).min() >= 1  # every target has solutions, at most 8
    rows = np.nonzero(found)
    T_base_tcp = np.linalg.inv(setup.T_world_base[0]) @ T_world_tcp
    reached = model.tcp(solutions.q[rows])
    assert np.abs(reached - T_base_tcp[rows[0]]).max() < 1e-6
    # the pre-grasp of each valid solution is the TCP backed off along its −z, on the branch
    valid = np.nonzero(solutions.valid)
    back_off = np.eye(4)
    back_off[2, 3] = -CONFIG.pregrasp_distance_m
    reached_pre = model.tcp(solutions.q_pre[valid])
    assert np.abs(reached_pre - T_base_tcp[valid[0]] @ back_off).max() < 1e-6
    step = np.abs(solutions.q_pre[valid] - solutions.q[valid]).max(axis=-1)
    assert step.max() <= CONFIG.pregrasp_max_joint_step_rad
    # every kept solution lies within the joint limits
    limits = model.joint_limits
    assert np.all((solutions.q[valid] >= limits[:, 0]) & (solutions.q[valid] <= limits[:, 1]))


def test_joint_limits_remove_solutions():
    data = json.loads(setup_path("ur5e_pair").read_text())
    data["model"]["joint_limits_rad"][2] = [0.0, np.pi]  # elbow may only bend one way
    tight = parse_setup(data)
    pose = top_down(0.0, 0.1, 0.3)
    free = reach(load_setup(), [pose, top_down(0.0, -0.2, 0.3)]).left
    limited = reach(tight, [pose, top_down(0.0, -0.2, 0.3)]).left
    assert limited.valid.sum() < free.valid.sum()
    kept = limited.q[limited.valid]
    assert np.all(kept[:, 2] >= 0.0)


def test_a_pair_far_outside_both_arms_is_unreachable():
    result = reach(load_setup(), [top_down(0.0, 3.0, 0.25), top_down(0.0, 3.2, 0.25)])
    assert not result.pairs.reachable[0]
    assert result.pairs.reason == ["no_ik"]
    assert result.left.n_ik.max() == 0 and result.right.n_ik.max() == 0


def test_crossed_arms_are_rejected_and_the_swap_is_taken():
    setup = load_setup()
    # grasp a right of the centre, b left of it: a→left, b→right crosses the arms
    result = reach(setup, [top_down(0.1, 0.0, 0.25), top_down(-0.1, 0.0, 0.25)])
    left, right = result.left, result.right
    slots_left = np.nonzero(left.valid[0])[0]
    slots_right = np.nonzero(right.valid[1])[0]
    assert len(slots_left) and len(slots_right)  # each arm alone reaches its crossed grasp
    sl, sr = np.meshgrid(slots_left, slots_right, indexing="ij")
    crossed = kernel.arm_arm_clearance(
        left.p0[0, sl.ravel()],
        left.p1[0, sl.ravel()],
        right.p0[1, sr.ravel()],
        right.p1[1, sr.ravel()],
        setup.model.capsule_radius,
    )
    assert crossed.max() < CONFIG.arm_margin_m  # every crossed combination collides
    assert result.pairs.reachable[0]
    assert ASSIGNMENTS[result.pairs.assignment[0]] == "ba"
    assert result.pairs.arm_arm_clearance[0] > CONFIG.arm_margin_m


def test_two_grasps_at_one_spot_collide_in_every_assignment():
    result = reach(load_setup(), [top_down(0.0, 0.02, 0.25), top_down(0.0, -0.02, 0.25)])
    assert result.pairs.n_checks[0] > 0
    assert not result.pairs.reachable[0]
    assert result.pairs.reason == ["arm_collision"]
    assert result.pairs.arm_arm_clearance[0] < CONFIG.arm_margin_m


def test_the_object_cloud_blocks_the_links(rng):
    setup = load_setup()
    poses = [top_down(0.15, 0.0, 0.2), top_down(-0.15, 0.0, 0.2)]
    free = reach(setup, poses)
    # a wall of points right where the wrists come down
    wall = np.c_[rng.uniform(0.05, 0.3, 4000), rng.uniform(-0.15, 0.15, 4000), np.full(4000, 0.45)]
    blocked = reach(setup, poses, cloud=np.vstack([wall, wall * [-1, 1, 1]]))
    assert free.pairs.reachable[0]
    assert blocked.left.valid.sum() < free.left.valid.sum()
    assert not blocked.pairs.reachable[0]


def scene_inputs(rng, n_grasps: int = 60, n_pairs: int = 200):
    """Top-down-ish grasps over the table's centre, random pairs."""
    xy = rng.uniform(-0.35, 0.35, (n_grasps, 2))
    z = rng.uniform(0.05, 0.4, n_grasps)
    poses = np.stack([top_down(x, y, h) for (x, y), h in zip(xy, z, strict=True)])
    tilt = random_rotations(rng, n_grasps)
    blend = np.linalg.qr(np.eye(3) + 0.3 * (tilt - np.eye(3)))[0]  # mild perturbations
    blend *= np.sign(np.linalg.det(blend))[:, None, None]
    poses[:, :3, :3] = blend @ poses[:, :3, :3]
    a, b = np.triu_indices(n_grasps, k=1)
    pick = rng.choice(len(a), n_pairs, replace=False)
    return poses, a[pick], b[pick]


def test_labels_are_deterministic_and_follow_the_base_layout(rng):
    setup = load_setup()
    poses, a, b = scene_inputs(rng)
    first = kernel.scene_reach(setup, np.eye(4), poses, a, b, None, TABLE, CONFIG).pairs
    again = kernel.scene_reach(setup, np.eye(4), poses, a, b, None, TABLE, CONFIG).pairs
    for name in ("reachable", "assignment", "n_solutions", "arm_arm_clearance", "q_left"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    assert 0 < first.reachable.sum() < len(a)  # the scene tells pairs apart

    data = json.loads(setup_path("ur5e_pair").read_text())
    data["arms"][0]["base_xyz_m"] = [-0.9, 0.0, 0.0]  # the left base 20 cm farther out
    data["obstacles"][0]["min"][0] -= 0.2
    data["obstacles"][0]["max"][0] -= 0.2
    moved = kernel.scene_reach(parse_setup(data), np.eye(4), poses, a, b, None, TABLE, CONFIG)
    assert not np.array_equal(moved.pairs.reachable, first.reachable)
    assert moved.pairs.reachable.sum() < first.reachable.sum()  # less overlap of workspaces


def test_setup_file_hash_and_unknown_setup():
    assert len(setup_hash("ur5e_pair")) == 16
    with pytest.raises(FileNotFoundError, match="known setups"):
        load_setup("no_such_setup")


def brute_segment_distance(p0, p1, q0, q1, k=151):
    t = np.linspace(0, 1, k)
    a = p0[:, None] + t[:, None] * (p1 - p0)[:, None]
    b = q0[:, None] + t[:, None] * (q1 - q0)[:, None]
    return np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1).min(axis=(1, 2))


def test_segment_distance_agrees_with_brute_force(rng):
    n = 200
    p0, p1, q0, q1 = (rng.normal(scale=0.3, size=(n, 3)) for _ in range(4))
    p1[:40] = p0[:40]  # a point against a segment
    q1[40:80] = q0[40:80]
    p1[80:100], q1[80:100] = p0[80:100], q0[80:100]  # two points
    q1[100:140] = q0[100:140] + (p1[100:140] - p0[100:140])  # parallel segments
    q0[140:160] = p0[140:160] + 0.2 * (p1[140:160] - p0[140:160])  # collinear, overlapping
    q1[140:160] = p0[140:160] + 0.7 * (p1[140:160] - p0[140:160])
    exact = segment_distance(p0, p1, q0, q1)
    brute = brute_segment_distance(p0, p1, q0, q1)
    # sampling only overestimates, by at most half a step on each segment
    step = (np.linalg.norm(p1 - p0, axis=1) + np.linalg.norm(q1 - q0, axis=1)) / 150
    assert np.all(exact <= brute + 1e-12)
    assert np.all(brute - exact <= step / 2 + 1e-12)


def test_capsule_box_clearance_is_a_close_lower_bound(rng):
    model = load_setup().model
    box_min, box_max = kernel.table_box(TABLE)
    n = 300
    p0 = rng.uniform([-0.8, -0.8, -0.2], [0.8, 0.8, 0.5], (n, 1, 3))
    p1 = p0 + rng.normal(scale=0.25, size=(n, 1, 3))
    radius = np.array([0.05])
    horizon = 0.3
    sampled = kernel._box_clearance(
        [(p0, p1)], radius, box_min[None], box_max[None], 0.02, horizon, 1e-9
    )
    t = np.linspace(0, 1, 2001)
    dense = p0[:, 0, None] + t[:, None] * (p1 - p0)[:, 0, None]
    truth = np.minimum(
        point_box_distance(dense, box_min[None], box_max[None]).min(axis=1) - 0.05, horizon
    )
    assert np.all(sampled <= truth + 1e-9)
    assert np.all(truth - sampled <= 0.011)  # half a 2 cm step (+ the dense grid's own error)
    assert model.capsule_environment.sum() >= 7


def test_pruned_arm_arm_clearance_decides_like_the_exact_one(rng):
    setup = load_setup()
    model = setup.model
    q = rng.uniform(-np.pi, np.pi, (2, 3000, 6))
    left = model.capsules(setup.T_world_base[0] @ model.frames(q[0]))
    right = model.capsules(setup.T_world_base[1] @ model.frames(q[1]))
    exact = kernel.arm_arm_clearance(*left, *right, model.capsule_radius)
    pruned = kernel.arm_arm_clearance(*left, *right, model.capsule_radius, exact_below=0.02)
    close = exact < 0.02
    assert 0 < close.sum() < len(exact)  # both kinds occur
    np.testing.assert_allclose(pruned[close], exact[close], atol=1e-12)
    assert np.all(pruned[~close] >= 0.02) and np.all(pruned <= exact + 1e-12)
