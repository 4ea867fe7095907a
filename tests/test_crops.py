"""Closing-volume counts and crops: equal to a brute-force count; crops lie in the volumes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.scenes import crops

GRIPPER = load_gripper()


def _random_poses(rng, n: int, spread: float = 0.2) -> np.ndarray:
    quaternions = rng.normal(size=(n, 4))
    quaternions /= np.linalg.norm(quaternions, axis=1, keepdims=True)
    poses = np.stack([trimesh.transformations.quaternion_matrix(q) for q in quaternions])
    poses[:, :3, 3] = rng.uniform(-spread, spread, (n, 3))
    return poses


def _brute_members(points: np.ndarray, pose: np.ndarray, gripper=GRIPPER) -> np.ndarray:
    local = (points.astype(np.float64) - pose[:3, 3]) @ pose[:3, :3]  # Rᵀ (p − t)
    inside = np.all((local >= gripper.closing_min) & (local <= gripper.closing_max), axis=1)
    return np.flatnonzero(inside)


@pytest.fixture
def cloud(rng):
    """A dense, surface-like cloud: points on three planes and a sphere, float32 as stored."""
    n = 30000
    points = rng.uniform(-0.25, 0.25, (n, 3))
    points[: n // 4, 0] = 0.05
    points[n // 4 : n // 2, 2] = -0.02
    sphere = rng.normal(size=(n // 4, 3))
    points[n // 2 : 3 * n // 4] = 0.1 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
    return points.astype(np.float32)


def test_counts_equal_a_brute_force_count(cloud, rng):
    poses = _random_poses(rng, 400)
    counts = crops.closing_volume_counts(cloud, poses, GRIPPER)
    brute = np.array([len(_brute_members(cloud, pose)) for pose in poses])
    np.testing.assert_array_equal(counts, brute)
    assert brute.max() > 100 and (brute == 0).any()  # a meaningful mix


def test_points_just_inside_the_faces_count_and_just_outside_do_not(rng):
    pose = _random_poses(rng, 1)[0]
    lo, hi = GRIPPER.closing_min, GRIPPER.closing_max
    centre = (lo + hi) / 2
    probes = []
    for axis in range(3):
        for bound, sign in ((lo, 1.0), (hi, -1.0)):
            for depth in (1e-9, -1e-9):  # inside (towards the centre), then outside
                local = centre.copy()
                local[axis] = bound[axis] + sign * depth
                probes.append(local)
    world = np.array(probes) @ pose[:3, :3].T + pose[:3, 3]
    _box, point = crops.CloudIndex(world).members(pose[None], lo, hi)
    assert sorted(point.tolist()) == list(range(0, 12, 2))  # the six inside probes only


def test_members_match_brute_force_per_box(cloud, rng):
    poses = _random_poses(rng, 50)
    index = crops.CloudIndex(cloud)
    box, point = index.members(poses, GRIPPER.closing_min, GRIPPER.closing_max)
    assert np.all(np.diff(box) >= 0)  # sorted by box
    for k, pose in enumerate(poses):
        np.testing.assert_array_equal(point[box == k], _brute_members(cloud, pose))


def test_pair_counts_gather_per_grasp_counts(cloud, rng):
    poses = _random_poses(rng, 40)
    a, b = np.triu_indices(40, k=1)
    n_a, n_b = crops.pair_counts(cloud, poses, a, b, GRIPPER)
    per_grasp = crops.closing_volume_counts(cloud, poses, GRIPPER)
    np.testing.assert_array_equal(n_a, per_grasp[a])
    np.testing.assert_array_equal(n_b, per_grasp[b])


def test_mixed_pair_counts_use_each_arms_closing_volume(cloud, rng):
    """Mixed pairs: grasp_a's points in the 2F-85's volume, grasp_b's in the 2F-140's."""
    poses = _random_poses(rng, 40)
    a, b = np.repeat(np.arange(20), 20), np.tile(np.arange(20, 40), 20)
    wide = load_gripper("robotiq_2f140")
    n_a, n_b = crops.pair_counts(cloud, poses, a, b, GRIPPER, wide)
    brute_a = np.array([len(_brute_members(cloud, pose)) for pose in poses[:20]])
    brute_b = np.array([len(_brute_members(cloud, pose, wide)) for pose in poses[20:]])
    np.testing.assert_array_equal(n_a, brute_a[a])
    np.testing.assert_array_equal(n_b, brute_b[b - 20])
    _same_a, same_b = crops.pair_counts(cloud, poses, a, b, GRIPPER)
    assert (n_b > same_b).mean() > 0.5  # the wider volume holds more: B's own volume is used


def test_crops_hold_only_points_of_each_volume(cloud, rng):
    poses = _random_poses(rng, 200)
    counts = crops.closing_volume_counts(cloud, poses, GRIPPER)
    visible = np.flatnonzero(counts >= 20)
    poses_a, poses_b = poses[visible[:10]], poses[visible[10:20]]
    batch = crops.crop_pairs(cloud, poses_a, poses_b, GRIPPER, 1024, np.random.default_rng(0))
    assert batch.shape == (10, 1024, 3) and batch.dtype == np.float32
    for k in range(10):
        for half, pose in ((batch[k, :512], poses_a[k]), (batch[k, 512:], poses_b[k])):
            members = cloud[_brute_members(cloud, pose)]
            # every cropped point is one of the volume's points
            assert {tuple(p) for p in half} <= {tuple(p) for p in members}
            unique = len({tuple(p) for p in half})
            assert unique == min(512, len(members))  # replacement only when fewer than 512


def test_crop_pair_is_seeded_and_refuses_an_empty_volume(cloud, rng):
    poses = _random_poses(rng, 200)
    counts = crops.closing_volume_counts(cloud, poses, GRIPPER)
    a, b = poses[np.flatnonzero(counts >= 20)[:2]]
    first = crops.crop_pair(cloud, a, b, GRIPPER, 1024, np.random.default_rng(3))
    again = crops.crop_pair(cloud, a, b, GRIPPER, 1024, np.random.default_rng(3))
    np.testing.assert_array_equal(first, again)
    empty = poses[np.flatnonzero(counts == 0)[0]]
    with pytest.raises(ValueError, match="no point"):
        crops.crop_pair(cloud, a, empty, GRIPPER, 1024, np.random.default_rng(3))
    with pytest.raises(ValueError, match="even"):
        crops.crop_pair(cloud, a, b, GRIPPER, 1023, np.random.default_rng(3))


def test_empty_inputs():
    assert crops.closing_volume_counts(
        np.zeros((0, 3)), np.tile(np.eye(4), (3, 1, 1)), GRIPPER
    ).tolist() == [0, 0, 0]
    assert (
        crops.closing_volume_counts(np.zeros((5, 3)), np.zeros((0, 4, 4)), GRIPPER).tolist() == []
    )
