"""Canonical frame (docs/spec.md §7): the formula, and the RANSAC estimate on rendered scenes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from da2_tasks.config import SceneConfig
from da2_tasks.objects.procedural import build_chair, build_crate, build_stool4
from da2_tasks.scenes import canonical, placement, render

CONFIG = SceneConfig(intrinsics="realsense")


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1)))
    )


def test_canonical_from_plane_follows_the_paper(rng):
    for _ in range(20):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        centroid = rng.normal(size=3)
        pose = canonical.canonical_from_plane(normal, centroid)  # T_obj←cam
        inverse = np.linalg.inv(pose)  # [R, t; 0, 1]
        rotation = inverse[:3, :3]
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)
        np.testing.assert_allclose(rotation[:, 2], normal, atol=1e-12)  # R = [n_x, n_y, n_z]
        expected_x = np.array([normal[1], -normal[0], 0.0]) / np.hypot(normal[0], normal[1])
        np.testing.assert_allclose(rotation[:, 0], expected_x, atol=1e-12)
        np.testing.assert_allclose(inverse[:3, 3], centroid, atol=1e-12)
        np.testing.assert_allclose(canonical.invert_rigid(inverse), pose, atol=1e-12)


def test_plane_and_box_synthetic_cloud(rng):
    """A noisy plane with a box on it: the normal within 0.2°, the box's centroid within 2 mm."""
    normal_true = np.array([0.1, -0.8, -0.4])
    normal_true /= np.linalg.norm(normal_true)
    basis = np.linalg.svd(normal_true[None])[2][1:]  # two in-plane axes
    plane_origin = np.array([0.0, 0.3, 1.8])
    if normal_true @ -plane_origin < 0:
        normal_true = -normal_true
    table = plane_origin + rng.uniform(-0.6, 0.6, (20000, 2)) @ basis
    table += rng.normal(0, 0.001, (20000, 1)) * normal_true
    box = plane_origin + rng.uniform(-0.1, 0.1, (5000, 2)) @ basis
    box += rng.uniform(0.02, 0.3, (5000, 1)) * normal_true
    frame = canonical.estimate_canonical_frame(np.vstack([table, box]), CONFIG, rng)
    assert _angle_deg(frame.normal, normal_true) < 0.2
    np.testing.assert_allclose(frame.centroid, box.mean(axis=0), atol=0.002)
    assert frame.object_mask[20000:].all() and not frame.object_mask[:20000].any()


@pytest.fixture(scope="module")
def renderer():
    return render.get_renderer()


def _scene_cloud(renderer, mesh, elevation_deg: float, seed: int):
    """Table + object cloud of camera 1 (camera frame, noise on) and the true object mask."""
    mesh.apply_translation(-mesh.center_mass)
    rng = np.random.default_rng(seed)
    config = dataclasses.replace(
        CONFIG, elevation_min_deg=elevation_deg, elevation_max_deg=elevation_deg
    )
    plan = placement.plan_scene(mesh.vertices, placement.standing_rotation(mesh), config, rng)
    camera = plan.cameras.poses[0]
    views = renderer.render(
        f"canonical-{seed}",
        mesh,
        plan.pose_world_object,
        camera[None],
        plan.intrinsics,
        config.znear_m,
        config.zfar_m,
        config.table_size_m,
    )
    valid = views.depth[0] > 0
    noise = render.depth_noise(
        int(valid.sum()), config.depth_noise_m, config.depth_noise_clip_m, rng
    )
    points = render.backproject(views.depth[0], valid, plan.intrinsics, noise)  # camera frame
    is_object = views.mask[0][valid]
    return points, is_object, camera


@pytest.mark.parametrize(
    "build, elevation, seed",
    [
        (build_chair, 10.0, 0),
        (build_chair, 50.0, 1),
        (build_crate, 10.0, 2),
        (build_crate, 30.0, 3),
        (build_stool4, 45.0, 4),
    ],
)
def test_estimate_matches_the_ground_truth_of_the_same_definition(renderer, build, elevation, seed):
    mesh = build(np.random.default_rng(seed))
    points, is_object, camera = _scene_cloud(renderer, mesh, elevation, seed)
    assert 0 < is_object.sum() < len(points)  # object and table both seen
    frame = canonical.estimate_canonical_frame(points, CONFIG, np.random.default_rng(seed))
    truth = canonical.ground_truth_canonical(camera, points[is_object])
    true_normal = camera[:3, :3].T @ [0.0, 0.0, 1.0]
    assert _angle_deg(frame.normal, true_normal) < 0.3
    estimate_rotation = np.linalg.inv(frame.pose_object_camera)[:3, :3]
    true_rotation = np.linalg.inv(truth)[:3, :3]
    residual = estimate_rotation.T @ true_rotation
    assert np.degrees(np.arccos(np.clip((np.trace(residual) - 1) / 2, -1, 1))) < 0.5
    # The estimate drops the object's lowest canonical_min_height_m: its centroid moves up a little.
    offset = np.linalg.inv(frame.pose_object_camera)[:3, 3] - np.linalg.inv(truth)[:3, 3]
    assert np.linalg.norm(offset) < 0.01
    # Table points are not object points (a few noisy ones at the object's foot aside).
    wrong = frame.object_mask & ~is_object
    assert wrong.sum() <= 0.001 * len(points)


def test_no_support_plane_is_reported(rng):
    ball = rng.normal(size=(3000, 3))
    ball = 0.2 * ball / np.linalg.norm(ball, axis=1, keepdims=True) + [0, 0, 1.5]
    with pytest.raises(canonical.NoSupportPlane):
        canonical.estimate_canonical_frame(ball, CONFIG, rng)
