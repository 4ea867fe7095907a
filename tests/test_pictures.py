"""Fig. 1-style pictures: marker geometry, camera, the rendered PNG and `da2 show object`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from da2_tasks.grasps.gripper import load_gripper, tcp_poses
from da2_tasks.reports import pictures
from da2_tasks.reports.pictures import PairDrawing, PictureConfig
from da2_tasks.store.files import atomic_write_bytes
from da2_tasks.store.warehouse import Warehouse
from tests.helpers import object_row

GRIPPER = load_gripper()
SMALL = PictureConfig(render_size_px=(320, 240), figure_size_px=(400, 300), figure_dpi=50, top_k=6)
PALM_BACK_Z = -0.1409  # the 2F-85 palm's back face in the TCP frame (docs/spec.md §2)


def plate_grasps(n: int, rng) -> np.ndarray:
    """(n, 4, 4) grasps across a 4 cm plate's thickness, approaching horizontally."""
    xy = rng.uniform([-0.2, -0.12], [0.2, 0.12], size=(n, 2))
    c1 = np.c_[xy, np.full(n, 0.02)]
    c2 = np.c_[xy, np.full(n, -0.02)]
    angle = rng.uniform(0, 2 * np.pi, n)
    return tcp_poses(c1, c2, np.c_[np.cos(angle), np.sin(angle), np.zeros(n)])


@pytest.fixture(scope="module")
def plate_root(tmp_path_factory) -> Path:
    """A warehouse with a plate, 6 grasps and 5 pairs; grasp 0 is in the three best pairs."""
    root = tmp_path_factory.mktemp("pictures") / "warehouse"
    wh = Warehouse(root).init()
    mesh = trimesh.creation.box(extents=(0.5, 0.3, 0.04))
    atomic_write_bytes(mesh.export(file_type="ply"), wh.mesh_path("plate"))
    plate = dict(source_path="plate.ply", source_name="plate", extents_m=[0.5, 0.3, 0.04])
    plate |= dict(area_m2=mesh.area, volume_m3=mesh.volume, mesh_path="meshes/plate.ply")
    wh.write("objects", "plate", object_row("plate", "board", **plate))
    poses = plate_grasps(6, np.random.default_rng(7))
    wh.write(
        "grasps",
        "plate",
        {
            "object_id": ["plate"] * 6,
            "grasp_id": np.arange(6, dtype=np.int32),
            "pose": list(poses.reshape(6, 16)),
            "contact1": list(poses[:, :3, 3] + [0, 0, 0.02]),
            "contact2": list(poses[:, :3, 3] - [0, 0, 0.02]),
            "normal1": [[0.0, 0.0, 1.0]] * 6,
            "normal2": [[0.0, 0.0, -1.0]] * 6,
            "width_m": np.full(6, 0.04),
            "block_id": np.zeros(6, dtype=np.int16),
            "approach_index": np.zeros(6, dtype=np.int8),
            "cone_tan": np.full(6, 0.4),
            "gripper": np.zeros(6, dtype=np.int8),
        },
    )
    pairs = [
        (0, 1, 0.01),
        (0, 2, 0.02),
        (0, 3, 0.03),
        (4, 5, 0.5),
        (1, 4, 0.8),
    ]  # lower ω, better score
    wh.write(
        "pairs",
        "plate",
        {
            "object_id": ["plate"] * 5,
            "pair_id": np.arange(5, dtype=np.int32),
            "grasp_a": np.array([p[0] for p in pairs], dtype=np.int32),
            "grasp_b": np.array([p[1] for p in pairs], dtype=np.int32),
            "omega": np.array([p[2] for p in pairs]),
            "msv": np.full(5, 0.02),
            "lambda_min": np.full(5, 4e-4),
            "cos_theta_g": np.full(5, 0.5),
            "tercile": np.array([0, 0, 1, 1, 2], dtype=np.int8),
        },
    )
    empty = dict(source_path="e.ply", source_sha256="1" * 64, source_name="e")
    empty |= dict(extents_m=[0.5, 0.3, 0.04], volume_m3=0.1, mesh_path="meshes/plate.ply")
    wh.write("objects", "empty", object_row("empty", "board", **empty))
    return root


def test_spheres_stack_behind_the_palm_along_the_approach(rng):
    poses = plate_grasps(5, rng)
    slots = np.array([0, 1, 2, 0, 3])
    centres = pictures.sphere_centres(poses, slots, PALM_BACK_Z, 0.01, 0.02)
    local = np.einsum(
        "nji,nj->ni", poses[:, :3, :3], centres - poses[:, :3, 3]
    )  # back into each TCP frame
    np.testing.assert_allclose(local[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(local[:, 2], PALM_BACK_Z - 0.01 - 0.02 * slots)


def test_stick_gripper_keeps_the_gripper_dimensions():
    sticks = pictures.stick_gripper(GRIPPER, 0.004)
    low, high = sticks.bounds
    assert low[2] == pytest.approx(PALM_BACK_Z, abs=0.005) and high[2] == pytest.approx(
        0.0059, abs=0.005
    )
    assert high[0] == pytest.approx(
        0.049 + 0.004, abs=1e-6
    )  # finger pads' centre lines, x = ±0.049
    assert low[0] == pytest.approx(-0.049 - 0.004, abs=1e-6)


def test_look_at_pose_points_the_camera_at_the_target():
    eye, target = np.array([1.0, -2.0, 1.5]), np.array([0.1, 0.2, 0.3])
    pose = pictures.look_at_pose(eye, target)
    rotation = pose[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    forward = -rotation[:, 2]  # OpenGL cameras look along −z
    np.testing.assert_allclose(forward, (target - eye) / np.linalg.norm(target - eye))
    assert rotation[2, 1] > 0  # image up is world up


def test_pair_drawings_mark_only_reused_grasps(plate_root):
    from da2_tasks.store.queries import connect, rows

    top = rows(connect(plate_root), "object_top_pairs", object_id="plate", k=4)
    drawings = pictures.pair_drawings(top, min_uses=2)
    assert [r["pair_id"] for r in top] == [0, 1, 2, 3]
    assert [d.sphere_index[0] for d in drawings] == [
        0,
        1,
        2,
        -1,
    ]  # grasp 0: three pairs, three spheres
    assert [d.sphere_index[1] for d in drawings] == [-1, -1, -1, -1]
    colours, lo, hi = pictures.score_colours(np.array([d.score for d in drawings]), "viridis")
    assert colours.shape == (4, 4) and lo < hi


def test_one_outlier_does_not_squeeze_the_colour_range(rng):
    scores = np.concatenate([0.8 + 0.05 * rng.random(29), [0.1]])  # one outlying pair
    lo, hi = pictures.score_limits(scores, quantile=0.05)
    assert lo > 0.5 and hi < 0.85  # the bar spans the central scores, not 0.1 … 0.85
    colours, *_ = pictures.score_colours(scores, "viridis", quantile=0.05)
    bottom = pictures.score_colours(np.array([lo]), "viridis")[0][0]
    assert np.allclose(colours[-1], bottom)  # the outlier takes the bar's end colour
    assert pictures.score_limits(scores) == (scores.min(), scores.max())


def test_points_project_where_the_camera_looks():
    config = PictureConfig(render_size_px=(320, 240))
    target = np.array([0.1, -0.2, 0.3])
    pose = pictures.look_at_pose(target + np.array([1.0, 1.0, 0.5]), target)
    u, v = pictures.project_points(target[None], pose, config)[0]
    assert np.allclose([u, v], [160.0, 120.0])
    above = pictures.project_points(target[None] + [0.0, 0.0, 0.1], pose, config)[0]
    assert above[1] < v  # world up is image up (v grows downwards)


@pytest.mark.render
def test_the_rendered_pairs_change_the_picture(plate_root):
    from da2_tasks.objects.ingest import load_normalised

    mesh = load_normalised(plate_root / "meshes" / "plate.ply")
    poses = plate_grasps(2, np.random.default_rng(1))
    pair = PairDrawing(poses=poses, score=0.9, sphere_index=np.array([0, -1]))
    alone = pictures.render_pairs(mesh, [], GRIPPER, SMALL)
    with_pair = pictures.render_pairs(mesh, [pair], GRIPPER, SMALL)
    boxes = pictures.render_pairs(
        mesh, [pair], GRIPPER, dataclasses.replace(SMALL, gripper_style="boxes")
    )
    assert alone.shape == (240, 320, 3) and alone.dtype == np.uint8
    assert (alone < 250).any(axis=2).mean() > 0.02  # the object is drawn on the white background
    changed = np.abs(with_pair.astype(int) - alone.astype(int)).sum(axis=2) > 30
    assert changed.sum() > 50  # two thin stick grippers and a sphere at 320 × 240
    assert (
        np.abs(boxes.astype(int) - alone.astype(int)).sum(axis=2) > 30
    ).mean() > changed.mean()  # boxes are bulkier
    with pytest.raises(ValueError, match="gripper_style"):
        pictures.render_pairs(
            mesh, [pair], GRIPPER, dataclasses.replace(SMALL, gripper_style="blobs")
        )


@pytest.mark.render
def test_object_picture_png_has_the_configured_size(plate_root, tmp_path):
    out = pictures.write_object_picture(plate_root, "plate", tmp_path / "plate.png", SMALL)
    with Image.open(out) as image:
        assert image.format == "PNG" and image.size == SMALL.figure_size_px
        assert np.asarray(image.convert("L")).std() > 5
    with pytest.raises(pictures.PictureError, match="no object"):
        pictures.write_object_picture(plate_root, "nope", tmp_path / "x.png", SMALL)
    with pytest.raises(pictures.PictureError, match="no kept pairs"):
        pictures.write_object_picture(plate_root, "empty", tmp_path / "x.png", SMALL)


@pytest.mark.render
def test_da2_show_object(plate_root, tmp_path, capsys):
    from flows import cli

    out = tmp_path / "object.png"
    assert (
        cli.main(
            [
                "show",
                "object",
                "plate",
                "--out",
                str(out),
                "--top-k",
                "3",
                "--warehouse",
                str(plate_root),
            ]
        )
        == 0
    )
    with Image.open(out) as image:
        assert image.size == PictureConfig().figure_size_px
    assert cli.main(["show", "object", "nope", "--warehouse", str(plate_root)]) == 2
    assert "no object 'nope'" in capsys.readouterr().err


@pytest.mark.render
def test_the_report_carries_the_fig1_picture(plate_root, tmp_path):
    from da2_tasks.config import StatsConfig
    from da2_tasks.reports.report import write_report

    config = StatsConfig(figure_size_px=(320, 180), figure_dpi=40, picture_top_k=4)
    files = write_report(plate_root, tmp_path / "report", config, picture=True)
    assert files.picture == tmp_path / "report" / "fig1_object.png" and files.picture_error is None
    assert "![Fig. 1](fig1_object.png)\n\n*Fig. 1.* " in files.report_md.read_text()
