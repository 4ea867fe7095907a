"""Rendering: camera conventions, back-projection onto the posed mesh, segmentation, noise, GL
errors."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from trimesh.transformations import rotation_matrix

from da2_tasks.config import SceneConfig
from da2_tasks.objects.procedural import build_chair
from da2_tasks.scenes import cameras, placement, render

REALSENSE = cameras.INTRINSICS["realsense"]
NOISE_OFF = SceneConfig(intrinsics="realsense", depth_noise_m=0.0)


@pytest.fixture(scope="module")
def renderer():
    return render.get_renderer()


@pytest.fixture(scope="module")
def chair():
    mesh = build_chair(np.random.default_rng(3))
    mesh.apply_translation(-mesh.center_mass)  # the object frame of docs/spec.md §1
    return mesh


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return trimesh.transformations.quaternion_matrix(q)


# ----------------------------------------------------------------------------------------------
# Conventions
# ----------------------------------------------------------------------------------------------


def test_opencv_opengl_conversion_flips_y_and_z(rng):
    pose_cv = _random_rotation(rng)
    pose_cv[:3, 3] = rng.normal(size=3)
    pose_gl = cameras.gl_from_cv(pose_cv)
    np.testing.assert_allclose(cameras.cv_from_gl(pose_gl), pose_cv, atol=1e-15)
    np.testing.assert_allclose(pose_gl[:3, 0], pose_cv[:3, 0])  # x shared
    np.testing.assert_allclose(pose_gl[:3, 1], -pose_cv[:3, 1])  # y up vs down
    np.testing.assert_allclose(pose_gl[:3, 2], -pose_cv[:3, 2])  # z backward vs forward
    np.testing.assert_allclose(pose_gl[:3, 3], pose_cv[:3, 3])  # same centre
    # A point 1 m in front of the camera: +z in OpenCV, −z in OpenGL.
    point = pose_cv[:3, :3] @ [0.0, 0.0, 1.0] + pose_cv[:3, 3]
    assert (np.linalg.inv(pose_cv) @ np.append(point, 1.0))[2] == pytest.approx(1.0)
    assert (np.linalg.inv(pose_gl) @ np.append(point, 1.0))[2] == pytest.approx(-1.0)


def test_look_at_is_level_and_aims_at_the_target(rng):
    for _ in range(20):
        target = rng.uniform(-0.3, 0.3, 3)
        eye = target + rng.uniform(0.5, 2.0) * np.array(
            [*rng.normal(size=2), rng.uniform(0.2, 1.0)]
        )
        pose = cameras.look_at_cv(eye, target)
        rotation = pose[:3, :3]
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)
        local = np.linalg.inv(pose) @ np.append(target, 1.0)
        np.testing.assert_allclose(local[:2], 0.0, atol=1e-12)  # on the optical axis
        assert local[2] > 0.0  # in front (OpenCV z forward)
        assert abs(rotation[2, 0]) < 1e-12  # image x horizontal: no roll
        assert rotation[2, 1] < 0.0  # image y points down in the world


def test_a_wrong_camera_convention_would_be_caught(renderer, chair):
    """The object is seen (in the image centre) only with the OpenCV → OpenGL conversion."""
    camera = cameras.look_at_cv(np.array([1.6, 0.2, 0.9]), np.zeros(3))
    good = renderer.render("chair", chair, np.eye(4), camera[None], REALSENSE, 0.05, 6.0)
    assert good.mask[
        0,
        REALSENSE.height // 2 - 40 : REALSENSE.height // 2 + 40,
        REALSENSE.width // 2 - 40 : REALSENSE.width // 2 + 40,
    ].any()
    flipped = cameras.gl_from_cv(camera)  # handing an OpenGL pose where OpenCV is expected
    wrong = renderer.render("chair", chair, np.eye(4), flipped[None], REALSENSE, 0.05, 6.0)
    assert not wrong.mask.any()  # it looks away from the object


# ----------------------------------------------------------------------------------------------
# Back-projection
# ----------------------------------------------------------------------------------------------


def test_tilted_plane_back_projects_onto_itself_to_microns(renderer):
    """Pixel centres: half a pixel off would put these points ~1 mm off the plane."""
    slab = trimesh.creation.box((3.0, 3.0, 0.01))
    camera = cameras.look_at_cv(np.array([0.0, 0.0, 1.5]), np.array([0.0, 0.001, 0.0]))
    for axis in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]):
        pose = rotation_matrix(0.6, axis)
        views = renderer.render("slab", slab, pose, camera[None], REALSENSE, 0.05, 6.0)
        points = render.to_world(
            render.backproject(views.depth[0], views.mask[0], REALSENSE), camera
        )
        distance = np.abs((points - pose[:3, 3]) @ pose[:3, 2] - 0.005)  # to the top face
        assert len(points) > 100_000
        assert np.percentile(distance, 99) < 1e-4


@pytest.mark.render
def test_noise_free_points_lie_on_the_posed_mesh(renderer, chair):
    config = NOISE_OFF
    rotation = placement.standing_rotation(chair)
    plan = placement.plan_scene(chair.vertices, rotation, config, np.random.default_rng(7))
    points, view, n_view = render.render_cloud(
        renderer,
        chair,
        "chair",
        plan.pose_world_object,
        plan.cameras.poses,
        plan.intrinsics,
        config,
        np.random.default_rng(0),
    )
    assert points.dtype == np.float32 and view.dtype == np.uint8
    assert n_view.min() > 2000 and np.array_equal(np.bincount(view), n_view)
    posed = chair.copy()
    posed.apply_transform(plan.pose_world_object)
    sample = points[np.random.default_rng(1).choice(len(points), 4000, replace=False)]
    _, distance, _ = trimesh.proximity.closest_point(posed, sample.astype(np.float64))
    assert np.median(distance) < 1e-3
    assert np.percentile(distance, 99) < 5e-3
    assert points[:, 2].min() > -1e-3  # nothing below the table top


def test_object_only_render_equals_segmentation_against_the_table(renderer, chair):
    """The cheap path (object alone) gives exactly the object pixels of a table + object render."""
    rotation = placement.standing_rotation(chair)
    plan = placement.plan_scene(chair.vertices, rotation, NOISE_OFF, np.random.default_rng(11))
    alone = renderer.render(
        "chair", chair, plan.pose_world_object, plan.cameras.poses, REALSENSE, 0.05, 6.0
    )
    with_table = renderer.render(
        "chair",
        chair,
        plan.pose_world_object,
        plan.cameras.poses,
        REALSENSE,
        0.05,
        6.0,
        table_size_m=NOISE_OFF.table_size_m,
    )
    assert np.array_equal(alone.mask, with_table.mask)
    np.testing.assert_array_equal(alone.depth[alone.mask], with_table.depth[with_table.mask])
    table_pixels = (with_table.depth > 0) & ~with_table.mask
    assert table_pixels.sum() > 1000  # the table was drawn, and is not in the object mask
    assert (alone.depth[~alone.mask] == 0).all()


@pytest.mark.render
def test_depth_noise_is_bounded_and_only_on_valid_pixels(renderer, chair):
    rotation = placement.standing_rotation(chair)
    plan = placement.plan_scene(chair.vertices, rotation, NOISE_OFF, np.random.default_rng(5))
    args = (renderer, chair, "chair", plan.pose_world_object, plan.cameras.poses, plan.intrinsics)
    clean, _, clean_n = render.render_cloud(*args, NOISE_OFF, np.random.default_rng(0))
    noisy_config = dataclasses.replace(NOISE_OFF, depth_noise_m=0.001, depth_noise_clip_m=0.005)
    noisy, _, noisy_n = render.render_cloud(*args, noisy_config, np.random.default_rng(0))
    assert np.array_equal(clean_n, noisy_n)  # same pixels: no point invented or dropped
    camera = plan.cameras.poses[0]
    z_clean = render.to_world(clean[: clean_n[0]].astype(np.float64), np.linalg.inv(camera))[:, 2]
    z_noisy = render.to_world(noisy[: noisy_n[0]].astype(np.float64), np.linalg.inv(camera))[:, 2]
    delta = z_noisy - z_clean
    assert np.abs(delta).max() <= 0.005 + 1e-6
    assert 0.0008 < delta.std() < 0.0012


@pytest.mark.render
def test_a_camera_below_the_table_top_sees_no_object_through_the_table(renderer, chair):
    """With a camera at z < 0 the table is drawn and segmented: it hides the object."""
    rotation = placement.standing_rotation(chair)
    plan = placement.plan_scene(chair.vertices, rotation, NOISE_OFF, np.random.default_rng(2))
    target = plan.cameras.target
    below = cameras.look_at_cv(np.array([0.4, 0.0, -0.6]), target)  # under the table, looking up
    above = cameras.look_at_cv(target + np.array([1.6, 0.0, 0.6]), target)
    _points, _, n_view = render.render_cloud(
        renderer,
        chair,
        "chair",
        plan.pose_world_object,
        np.stack([below, above]),
        REALSENSE,
        NOISE_OFF,
        np.random.default_rng(0),
    )
    assert n_view[0] == 0 and n_view[1] > 1000
    # Without the table, that camera would see the chair: the table-drawing branch matters.
    alone = renderer.render(
        "chair", chair, plan.pose_world_object, below[None], REALSENSE, 0.05, 6.0
    )
    assert alone.mask.sum() > 1000


@pytest.mark.render
def test_voxel_downsampled_cloud_is_a_subset_of_the_full_one(renderer, chair):
    rotation = placement.standing_rotation(chair)
    plan = placement.plan_scene(chair.vertices, rotation, NOISE_OFF, np.random.default_rng(4))
    args = (renderer, chair, "chair", plan.pose_world_object, plan.cameras.poses, REALSENSE)
    full, _, n_full = render.render_cloud(*args, NOISE_OFF, np.random.default_rng(0))
    voxel = dataclasses.replace(NOISE_OFF, voxel_size_m=0.005)
    coarse, view, n_coarse = render.render_cloud(*args, voxel, np.random.default_rng(0))
    assert np.array_equal(n_full, n_coarse)  # counts before downsampling
    assert len(view) == len(coarse) < len(full) / 2
    assert {tuple(p) for p in coarse} <= {tuple(p) for p in full}


def test_voxel_downsample_keeps_one_point_per_voxel(rng):
    points = rng.uniform(0.0, 0.1, (5000, 3))
    keep = render.voxel_downsample(points, 0.01)
    keys = np.floor(points[keep] / 0.01).astype(int)
    assert len(np.unique(keys, axis=0)) == len(keep)  # one per voxel
    assert len(np.unique(np.floor(points / 0.01).astype(int), axis=0)) == len(keep)  # every voxel


# ----------------------------------------------------------------------------------------------
# Renderer reuse and GL errors
# ----------------------------------------------------------------------------------------------


@pytest.mark.render
def test_one_renderer_per_process_uploads_each_mesh_once(renderer, chair):
    assert render.get_renderer() is renderer
    box = trimesh.creation.box((0.2, 0.2, 0.2))
    camera = cameras.look_at_cv(np.array([1.5, 0.0, 0.5]), np.zeros(3))
    renderer.render("box-upload-test", box, np.eye(4), camera[None], REALSENSE, 0.05, 6.0)
    uploads = renderer.n_uploads
    for _ in range(3):
        renderer.render("box-upload-test", box, np.eye(4), camera[None], REALSENSE, 0.05, 6.0)
    assert renderer.n_uploads == uploads


def test_renderer_is_usable_from_other_threads(renderer, chair):
    from concurrent.futures import ThreadPoolExecutor

    camera = cameras.look_at_cv(np.array([1.6, 0.2, 0.9]), np.zeros(3))

    def job(_):
        return renderer.render(
            "chair", chair, np.eye(4), camera[None], REALSENSE, 0.05, 6.0
        ).mask.sum()

    with ThreadPoolExecutor(max_workers=3) as pool:
        counts = list(pool.map(job, range(6)))
    assert len(set(counts)) == 1 and counts[0] > 0


def test_a_machine_without_gl_gets_one_clear_error():
    env = dict(os.environ, PYOPENGL_PLATFORM="da2-no-such-platform")
    code = (
        "from da2_tasks.scenes import render\n"
        "try:\n    render.get_renderer()\nexcept render.RenderUnavailable as error:\n"
        "    print(error)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    message = done.stdout
    assert "PYOPENGL_PLATFORM=egl" in message and "PYOPENGL_PLATFORM=osmesa" in message
    assert "libosmesa6" in message and "libegl1" in message
    assert "da2-no-such-platform" in message  # says what was tried


def test_render_stage_is_skipped_with_one_failure_when_gl_is_missing(monkeypatch):
    from flows import pipeline as dataset

    def broken(platform="egl"):
        raise render.RenderUnavailable("no GL here. " + render.GL_HELP)

    monkeypatch.setattr(render, "check_gl", broken)
    import types

    from da2_tasks.config import RunConfig

    summary = dataset.RunSummary(run_id="test")
    errors: list[str] = []

    def fail(message: str) -> None:  # _Run.fail: one failure, one logged error
        summary.n_failed += 1
        summary.failures.append(message)
        errors.append(message)

    run = types.SimpleNamespace(config=RunConfig(), summary=summary, fail=fail)
    assert dataset._render_available(run) is False
    assert summary.n_failed == 1 and len(summary.failures) == 1 and len(errors) == 1
    assert "PYOPENGL_PLATFORM=egl" in summary.failures[0]
