"""Scenes: standing pose, placement, cameras, table collisions, the render task, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from da2_tasks.config import SceneConfig, load_config
from da2_tasks.grasps.gripper import load_gripper, tcp_poses
from da2_tasks.objects.procedural import build_stool4, export_bytes
from da2_tasks.scenes import cameras, placement
from da2_tasks.store.refs import LabelResult, ObjectRef
from da2_tasks.store.warehouse import Warehouse
from schemas import SCHEMAS

GRIPPER = load_gripper()


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))[:3, :3]


# ----------------------------------------------------------------------------------------------
# Placement
# ----------------------------------------------------------------------------------------------


def test_a_tall_box_stands_upright():
    box = trimesh.creation.box((0.3, 0.4, 0.8))
    rotation = placement.standing_rotation(box)
    np.testing.assert_allclose(rotation[:, 2] @ [0, 0, 1], 1.0, atol=1e-9)  # object +z = world +z
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-9)


def test_standing_is_the_most_aligned_stable_pose(rng):
    mesh = build_stool4(rng)
    mesh.apply_translation(-mesh.center_mass)
    mesh.apply_transform(np.r_[np.c_[_random_rotation(rng), np.zeros(3)], [[0, 0, 0, 1]]])
    rotation = placement.standing_rotation(mesh)
    transforms, _ = mesh.compute_stable_poses(center_mass=np.zeros(3))
    assert rotation[2, 2] >= transforms[:, 2, 2].max() - 1e-9


def test_placement_rests_on_the_table_centre(rng):
    mesh = build_stool4(rng)
    mesh.apply_translation(-mesh.center_mass)
    rotation = placement.standing_rotation(mesh)
    for yaw in rng.uniform(0, 2 * np.pi, 5):
        pose = placement.place_object(mesh.vertices, rotation, yaw)
        world = mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
        assert world[:, 2].min() == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose((world.min(0) + world.max(0))[:2] / 2, 0.0, atol=1e-12)
        np.testing.assert_allclose(
            pose[:3, :3] @ [0, 0, 1], rotation @ [0, 0, 1], atol=1e-12
        )  # yaw keeps z


def test_a_flat_mesh_has_no_usable_stable_pose():
    flat = trimesh.Trimesh(
        vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
        faces=[[0, 1, 2], [1, 3, 2]],
        process=False,
    )
    with pytest.raises(placement.NoStablePose):
        placement.standing_rotation(flat)


# ----------------------------------------------------------------------------------------------
# Cameras
# ----------------------------------------------------------------------------------------------


def test_cameras_follow_the_spec_ranges_and_are_antipodal():
    config = SceneConfig()
    target = np.array([0.02, -0.01, 0.4])
    for seed in range(200):
        rig = cameras.sample_cameras(target, config, np.random.default_rng(seed))
        assert config.radius_min_m <= rig.radius[0] <= config.radius_max_m
        assert abs(rig.radius[1] - rig.radius[0]) <= config.second_radius_jitter_m
        low, high = np.radians([config.elevation_min_deg, config.elevation_max_deg])
        assert np.all((rig.elevation >= low) & (rig.elevation <= high))
        assert (
            abs(rig.elevation[1] - rig.elevation[0])
            <= np.radians(config.second_elevation_jitter_deg) + 1e-12
        )
        gap = np.mod(rig.azimuth[1] - rig.azimuth[0], 2 * np.pi)  # π ± 10°
        assert abs(gap - np.pi) <= np.radians(config.second_azimuth_jitter_deg) + 1e-12
        for i, pose in enumerate(rig.poses):
            offset = pose[:3, 3] - target
            assert np.linalg.norm(offset) == pytest.approx(rig.radius[i], abs=1e-12)
            assert np.arcsin(offset[2] / rig.radius[i]) == pytest.approx(
                rig.elevation[i], abs=1e-12
            )
            np.testing.assert_allclose(pose[:3, 2], -offset / np.linalg.norm(offset), atol=1e-12)
            assert pose[2, 3] > 0.0  # above the table


def test_camera_one_azimuth_covers_the_circle():
    config = SceneConfig()
    azimuth = np.array(
        [
            cameras.sample_cameras(np.zeros(3), config, np.random.default_rng(s)).azimuth[0]
            for s in range(400)
        ]
    )
    counts, _ = np.histogram(azimuth, bins=4, range=(0, 2 * np.pi))
    assert counts.min() > 60  # roughly uniform


def test_intrinsics_presets():
    assert cameras.intrinsics_preset("kinect_azure").as_list() == [
        631.55,
        631.21,
        638.44,
        366.50,
        1280,
        720,
    ]
    assert cameras.intrinsics_preset("realsense").as_list() == [
        616.37,
        616.20,
        310.26,
        236.60,
        640,
        480,
    ]
    with pytest.raises(ValueError, match="kinect_azure"):
        cameras.intrinsics_preset("webcam")


def test_scene_rng_is_a_spawned_child_independent_of_the_count():
    sha = "ab" * 32
    from da2_tasks.rng import RngStream, object_rng

    children = object_rng(0, sha, RngStream.SCENES).bit_generator.seed_seq.spawn(5)
    for k in (0, 3):
        expected = np.random.default_rng(children[k]).random(4)
        np.testing.assert_array_equal(placement.scene_rng(0, sha, k).random(4), expected)
    assert placement.scene_rng(0, sha, 0).random() != placement.scene_rng(0, sha, 1).random()


# ----------------------------------------------------------------------------------------------
# Table collisions
# ----------------------------------------------------------------------------------------------


def _vertical_pose(height: float, down: bool, x: float = 0.0) -> np.ndarray:
    """A TCP at (x, 0, height), approach +z pointing down (from above) or up (from below)."""
    pose = np.eye(4)
    if down:
        pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = [x, 0.0, height]
    return pose


def test_table_collision_thresholds_match_the_gripper_geometry():
    size = SceneConfig().table_size_m
    approach = 0.05
    tip = GRIPPER.box_max[:, 2].max()  # fingertips at TCP z = +0.0059
    back = GRIPPER.box_min[:, 2].min() - approach  # swept palm back at TCP z = −0.1909
    eps = 1e-4
    poses = np.stack(
        [
            _vertical_pose(tip + eps, down=True),
            _vertical_pose(tip - eps, down=True),
            _vertical_pose(-back + eps, down=False),
            _vertical_pose(-back - eps, down=False),
            _vertical_pose(0.01, down=False, x=0.9),  # beside the table: no contact
        ]
    )
    hits = placement.table_collisions(GRIPPER, poses, approach, size)
    assert hits.tolist() == [False, True, False, True, False]


def test_table_collisions_agree_with_corner_points(rng):
    """Each box swept along the approach; colliding iff a box corner is under the table top
    (for a table much larger than the gripper and grippers above its centre)."""
    size = (10.0, 10.0, 1.0)
    approach = 0.05
    rotations = np.stack([_random_rotation(rng) for _ in range(300)])
    poses = np.tile(np.eye(4), (300, 1, 1))
    poses[:, :3, :3] = rotations
    poses[:, :3, 3] = np.c_[rng.uniform(-0.1, 0.1, (300, 2)), rng.uniform(-0.05, 0.25, 300)]
    centres, rots, half = GRIPPER.boxes_at(poses, approach)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T  # (8, 3)
    corners = centres[:, :, None, :] + np.einsum("nij,ckj->ncki", rots, signs[None] * half[:, None])
    expected = (corners[..., 2] <= 0.0).any(axis=(1, 2))
    assert np.array_equal(placement.table_collisions(GRIPPER, poses, approach, size), expected)
    assert 0 < expected.sum() < 300


# ----------------------------------------------------------------------------------------------
# The render task on a small warehouse
# ----------------------------------------------------------------------------------------------


def _surface_grasps(mesh, rng, n: int) -> np.ndarray:
    """TCP poses at surface points, approaching along the inward normal (for counting tests)."""
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(1 << 31)))
    normals = mesh.face_normals[faces]
    helper = np.where(np.abs(normals[:, 2:]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    closing = np.cross(normals, helper)
    closing /= np.linalg.norm(closing, axis=1, keepdims=True)
    centre = points - 0.01 * normals
    return tcp_poses(centre + 0.02 * closing, centre - 0.02 * closing, -normals)


def _small_warehouse(root, mesh, rng, object_id="0123456789abcdef", n_grasps=60, n_pairs=150):
    wh = Warehouse(root).init()
    path = wh.mesh_path(object_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(export_bytes(mesh))
    poses = _surface_grasps(mesh, rng, n_grasps)
    zeros3 = [np.zeros(3)] * n_grasps
    wh.write(
        "grasps",
        object_id,
        {
            "object_id": [object_id] * n_grasps,
            "grasp_id": np.arange(n_grasps, dtype=np.int32),
            "pose": list(poses.reshape(n_grasps, 16)),
            "contact1": zeros3,
            "contact2": zeros3,
            "normal1": zeros3,
            "normal2": zeros3,
            "width_m": np.full(n_grasps, 0.04),
            "block_id": np.zeros(n_grasps, dtype=np.int16),
            "approach_index": np.zeros(n_grasps, dtype=np.int8),
            "cone_tan": np.full(n_grasps, 0.4),
            "gripper": np.zeros(n_grasps, dtype=np.int8),
        },
    )
    a, b = np.triu_indices(n_grasps, k=1)
    pick = np.sort(rng.choice(len(a), n_pairs, replace=False))
    wh.write(
        "pairs",
        object_id,
        {
            "object_id": [object_id] * n_pairs,
            "pair_id": np.arange(n_pairs, dtype=np.int32),
            "grasp_a": a[pick].astype(np.int32),
            "grasp_b": b[pick].astype(np.int32),
            "omega": rng.uniform(0, 1, n_pairs),
            "msv": rng.uniform(0, 0.05, n_pairs),
            "lambda_min": rng.uniform(0, 0.0025, n_pairs),
            "cos_theta_g": rng.uniform(0, 1, n_pairs),
            "tercile": (np.arange(n_pairs) * 3 // n_pairs).astype(np.int8),
        },
    )
    ref = ObjectRef(object_id, "cd" * 32, "stool-test", "stool4", "ok", None)
    obj = LabelResult(ref, n_grasps, n_pairs, None, None, ())
    return wh, obj, poses


@pytest.fixture
def small_scene(tmp_path, rng):
    mesh = build_stool4(rng)
    mesh.apply_translation(-mesh.center_mass)
    config = load_config("tiny")
    wh, obj, poses = _small_warehouse(tmp_path / "wh", mesh, rng)
    return wh, obj, poses, config


@pytest.mark.render
def test_render_task_writes_scene_rows_cloud_and_pair_counts(small_scene):
    from flows.scenes import load_cloud, render_scene

    wh, obj, poses, config = small_scene
    result = render_scene.fn(obj, 0, str(wh.root), config)
    assert result.status == "ok" and result.n_pairs == 150
    scene = wh.read("scenes", result.scene_id).to_pylist()[0]
    pairs = wh.read("scene_pairs", result.scene_id)
    assert pairs.schema.equals(SCHEMAS["scene_pairs"], check_metadata=False)
    points, view = load_cloud(wh, scene["points_path"])
    assert points.dtype == np.float32 and points.shape == (scene["n_points"], 3)
    assert scene["n_points"] == scene["n_points_camera1"] + scene["n_points_camera2"]
    assert np.bincount(view).tolist() == [scene["n_points_camera1"], scene["n_points_camera2"]]
    world_object = np.array(scene["T_world_object"]).reshape(4, 4)
    object_world = np.array(scene["T_object_world"]).reshape(4, 4)
    np.testing.assert_allclose(world_object @ object_world, np.eye(4), atol=1e-12)
    assert scene["intrinsics"] == cameras.INTRINSICS["realsense"].as_list()
    # Counts equal a brute-force count on the stored cloud.
    grasps_world = placement.poses_in_world(world_object, poses)
    stored = wh.read("pairs", obj.obj.object_id)
    grasp_a, grasp_b = stored.column("grasp_a").to_numpy(), stored.column("grasp_b").to_numpy()
    brute = np.array([_brute_count(points, pose) for pose in grasps_world])
    np.testing.assert_array_equal(pairs.column("n_points_a").to_numpy(), brute[grasp_a])
    np.testing.assert_array_equal(pairs.column("n_points_b").to_numpy(), brute[grasp_b])
    visible = (brute[grasp_a] >= 20) & (brute[grasp_b] >= 20)
    np.testing.assert_array_equal(pairs.column("visible").to_numpy(), visible)
    collision = pairs.column("table_collision").to_numpy()
    np.testing.assert_array_equal(pairs.column("usable").to_numpy(), visible & ~collision)
    assert 0 < visible.sum() < 150  # some pairs face the cameras, some do not
    assert scene["n_visible"] == visible.sum() and scene["n_table_collision"] == collision.sum()


def _brute_count(points: np.ndarray, pose: np.ndarray) -> int:
    local = (points.astype(np.float64) - pose[:3, 3]) @ pose[:3, :3]  # Rᵀ (p − t)
    return int(
        np.all((local >= GRIPPER.closing_min) & (local <= GRIPPER.closing_max), axis=1).sum()
    )


@pytest.mark.render
def test_render_task_is_deterministic(small_scene, tmp_path):
    from flows.scenes import render_scene

    wh, obj, _, config = small_scene
    first = render_scene.fn(obj, 1, str(wh.root), config)
    cloud = (wh.root / "clouds" / f"{first.scene_id}.npz").read_bytes()
    scene_rows = wh.read("scenes", first.scene_id)
    pair_rows = wh.read("scene_pairs", first.scene_id)
    again = render_scene.fn(obj, 1, str(wh.root), config)
    assert again.scene_id == first.scene_id
    assert (wh.root / "clouds" / f"{first.scene_id}.npz").read_bytes() == cloud
    assert wh.read("scenes", first.scene_id).equals(scene_rows)
    assert wh.read("scene_pairs", first.scene_id).equals(pair_rows)
    other = render_scene.fn(obj, 2, str(wh.root), config)
    assert wh.read("scenes", other.scene_id).column("yaw_rad")[0] != scene_rows.column("yaw_rad")[0]


@pytest.mark.render
def test_an_object_without_stable_pose_is_recorded_and_skipped(tmp_path, rng):
    from flows.scenes import render_scene

    flat = trimesh.Trimesh(
        vertices=[[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0], [0.5, 0.5, 0]],
        faces=[[0, 1, 2], [1, 3, 2]],
        process=False,
    )
    (
        wh,
        obj,
        _,
    ) = _small_warehouse(
        tmp_path / "wh", flat, rng, object_id="fedcba9876543210", n_grasps=10, n_pairs=5
    )
    result = render_scene.fn(obj, 0, str(wh.root), load_config("tiny"))
    assert result.status == "skipped" and "stable" in result.reason
    con = wh.connect()
    status, reason, path = con.execute(
        "select status, reason, points_path from scenes where scene_id = ?", [result.scene_id]
    ).fetchall()[0]
    assert status == "skipped" and reason and path is None
    assert con.execute("select count(*) from scene_pairs").fetchall()[0][0] == 0


def test_cache_key_ignores_the_scene_count_but_not_the_scene(small_scene):
    from flows.keys import render_cache_key

    wh, obj, _, config = small_scene
    more = dataclasses.replace(
        config, scenes=dataclasses.replace(config.scenes, scenes_per_object=8)
    )
    noisier = dataclasses.replace(
        config, scenes=dataclasses.replace(config.scenes, depth_noise_m=0.002)
    )

    def key(cfg, k=0):
        return render_cache_key(
            None, {"obj": obj, "config": cfg, "scene_index": k, "warehouse": str(wh.root)}
        )

    assert key(config) == key(more)
    assert key(config) != key(config, 1)
    assert key(config) != key(noisier)


@pytest.mark.render
def test_the_warehouse_views_see_scenes(small_scene):
    from flows.scenes import render_scene

    wh, obj, _, config = small_scene
    render_scene.fn(obj, 0, str(wh.root), config)
    con = wh.connect()
    visible, total = con.sql(
        "select count(*) filter (where visible), count(*) from scene_pairs"
    ).fetchall()[0]
    assert total == 150 and 0 < visible <= total
    columns = [row[0] for row in con.sql("describe scenes").fetchall()]
    assert columns == SCHEMAS["scenes"].names


@pytest.mark.render
@pytest.mark.slow
def test_dataset_flow_renders_scenes_end_to_end(tmp_path, prefect_harness):
    from flows.pipeline import run_dataset

    config = load_config("tiny", limit=1)
    summary = run_dataset(tmp_path / "wh", config)
    assert summary["n_failed"] == 0, summary["failures"]
    assert summary["n_scenes"] == config.scenes.scenes_per_object
    con = Warehouse(tmp_path / "wh").connect()
    n_scenes, n_pairs = con.sql(
        "select count(*), sum(n_pairs) from scenes where status = 'ok'"
    ).fetchall()[0]
    assert n_scenes == 1 and n_pairs == con.sql("select count(*) from scene_pairs").fetchall()[0][0]
    again = run_dataset(tmp_path / "wh", config)
    assert again["n_executed"] == 0  # every task, the render task included, is a cache hit
