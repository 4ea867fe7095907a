"""Selection on a raw cloud (docs/spec.md §8): export, geometry invariants, bad input, analytic
scores,
the closed-loop table. Uses the session's tiny warehouse (read only; copied where written)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from da2_tasks.config import load_config
from da2_tasks.grasps import measures
from da2_tasks.grasps.collision import grippers_collide
from da2_tasks.grasps.gripper import load_gripper, tcp_poses
from da2_tasks.grasps.sampling import MeshCollider
from da2_tasks.learning.cloud import analytic_pair_scores
from da2_tasks.learning.select import select_pairs
from da2_tasks.learning.selection_checks import closed_loop_checks
from da2_tasks.objects import ingest
from da2_tasks.scenes.canonical import invert_rigid
from da2_tasks.scenes.placement import poses_in_world, table_collisions
from da2_tasks.store.queries import connect, run_query
from da2_tasks.store.warehouse import Warehouse
from flows.cli import main
from flows.select import export_scene_cloud, score_reference

CONFIG = load_config("tiny")


@pytest.fixture(scope="module")
def exported(tiny_warehouse):
    """Every scene's camera-1 cloud: {scene_id: (points (n, 3) camera frame, SceneRow)}."""
    wh = Warehouse(tiny_warehouse)
    ids = [r[0] for r in connect(tiny_warehouse).sql("select scene_id from scenes").fetchall()]
    return {sid: export_scene_cloud(wh, sid, CONFIG) for sid in ids}


def test_export_cloud_lies_on_mesh_or_table(tiny_warehouse, exported, tmp_path):
    scene_id = sorted(exported)[0]
    out = tmp_path / "cloud.npy"
    assert (
        main(["export-cloud", scene_id, "--out", str(out), "--warehouse", str(tiny_warehouse)]) == 0
    )
    points = np.load(out)
    np.testing.assert_array_equal(points, exported[scene_id][0])  # deterministic noise
    alias = tmp_path / "alias.npy"  # the spelling: `da2 export cloud SCENE_ID`
    wh = str(tiny_warehouse)
    assert main(["export", "cloud", scene_id, "--out", str(alias), "--warehouse", wh]) == 0
    np.testing.assert_array_equal(np.load(alias), points)
    row = exported[scene_id][1]
    world = points @ row.pose_world_camera1[:3, :3].T + row.pose_world_camera1[:3, 3]
    mesh = ingest.load_normalised(Warehouse(tiny_warehouse).mesh_path(row.object_id))
    sample = world[np.random.default_rng(0).choice(len(world), 3000, replace=False)]
    on_table = np.abs(sample[:, 2]) <= 0.0055  # the top face z = 0, depth noise clipped at 5 mm
    on_side = (sample[:, 2] <= 0.0055) & (sample[:, 2] >= -0.0555)  # the box's side faces
    on_side &= np.max(np.abs(sample[:, :2]), axis=1) >= 0.6 - 0.02
    local = (sample - row.pose_world_object[:3, 3]) @ row.pose_world_object[:3, :3]
    _, distance, _ = trimesh.proximity.closest_point(mesh, local)
    on_mesh = distance <= 0.0055
    assert (on_table | on_side | on_mesh).mean() > 0.995
    assert on_mesh.sum() > 100 and on_table.sum() > 100  # both are in the cloud


def test_selection_pairs_are_free_of_table_and_each_other(tiny_warehouse, exported):
    gripper = load_gripper()
    msv_max = score_reference(Warehouse(tiny_warehouse))[0]
    mesh_free_top1 = 0
    for _scene_id, (points, row) in sorted(exported.items()):
        try:
            _, selections = select_pairs(points, gripper, CONFIG.select, msv_max, ("analytic",), 5)
        except ValueError:
            continue  # "no feasible pair" is a legitimate answer on one view
        chosen = selections["analytic"]
        for poses in (chosen.poses_a, chosen.poses_b):  # proper rigid transforms
            rotations = poses[:, :3, :3]
            np.testing.assert_allclose(
                rotations @ rotations.transpose(0, 2, 1),
                np.eye(3)[None].repeat(len(poses), 0),
                atol=1e-9,
            )
            np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-9)
        object_camera = invert_rigid(row.pose_world_object) @ row.pose_world_camera1
        a = np.einsum("ij,njk->nik", object_camera, chosen.poses_a)
        b = np.einsum("ij,njk->nik", object_camera, chosen.poses_b)
        approach = CONFIG.sampling.approach_distance_m
        assert not grippers_collide(gripper, a, b, approach).any()
        for poses in (a, b):
            world = poses_in_world(row.pose_world_object, poses)
            assert not table_collisions(gripper, world, approach, CONFIG.scenes.table_size_m).any()
        mesh = ingest.load_normalised(Warehouse(tiny_warehouse).mesh_path(row.object_id))
        collider = MeshCollider(mesh, gripper, approach)
        mesh_free_top1 += int(not (collider.collides(a[:1]) | collider.collides(b[:1]))[0])
    # One camera hides the far side of every part: the mesh check can fail, but not everywhere.
    assert mesh_free_top1 >= 1


def _cli_select(tmp_path, cloud, *extra, warehouse=None) -> tuple[int, Path]:
    """``da2 select --cloud CLOUD --out tmp_path/best.json EXTRA`` (no warehouse by default)."""
    out = tmp_path / "best.json"
    warehouse = tmp_path / "none" if warehouse is None else warehouse
    argv = ["select", "--cloud", str(cloud), "--out", str(out), "--warehouse", str(warehouse)]
    return main([*argv, *extra]), out


@pytest.mark.parametrize(
    "case",
    ["shape", "nan", "few", "no_plane", "format", "missing"],
)
def test_bad_clouds_exit_2_with_one_line(tmp_path, capsys, case, rng):
    path = tmp_path / "cloud.npy"
    if case == "shape":
        np.save(path, rng.normal(size=(1000, 2)))
    elif case == "nan":
        points = rng.normal(size=(1000, 3))
        points[5, 1] = np.nan
        np.save(path, points)
    elif case == "few":
        np.save(path, rng.normal(size=(10, 3)))
    elif case == "no_plane":
        direction = rng.normal(size=(5000, 3))
        np.save(
            path, direction / np.linalg.norm(direction, axis=1, keepdims=True) * 0.3 + [0, 0, 2]
        )
    elif case == "format":
        path = tmp_path / "cloud.xyz"
        path.write_text("1 2 3\n")
    else:
        path = tmp_path / "absent.npy"
    code, out = _cli_select(tmp_path, path, "--png", str(tmp_path / "best.png"))
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("da2 select: error:"), err
    assert not out.exists() and not (tmp_path / "best.png").exists()


def test_checkpoint_of_another_config_exits_2(tmp_path, capsys, exported):
    from da2_tasks.learning.checkpoint import CheckpointMeta, save_checkpoint
    from da2_tasks.learning.model import build_model, paper_config, tiny_config

    meta = CheckpointMeta(
        model_id="x", model_config=paper_config("paper"), threshold_medium=0.5,
        threshold_good=0.6, msv_max=0.05, scale_m=0.5, voxel_size_m=0.003,
        points_per_gripper=32, gripper="robotiq_2f85", split_hash="s",
    )  # fmt: skip
    checkpoint = save_checkpoint(tmp_path / "bad.pt", build_model(tiny_config()), meta)
    cloud = tmp_path / "cloud.npy"
    np.save(cloud, next(iter(exported.values()))[0])
    code, out = _cli_select(tmp_path, cloud, "--checkpoint", str(checkpoint))
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "bad.pt" in err, err
    assert not out.exists()


def test_select_cli_writes_json_and_png(tmp_path, tiny_warehouse, exported, capsys):
    scene_id = sorted(exported)[0]  # the chair: pairs on one view
    cloud = tmp_path / "cloud.npy"
    np.save(cloud, exported[scene_id][0])
    png = tmp_path / "best.png"
    code, out = _cli_select(
        tmp_path, cloud, "--png", str(png), "--top-k", "3", warehouse=tiny_warehouse
    )
    assert code == 0, capsys.readouterr().err
    result = json.loads(out.read_text())
    assert len(result["pairs"]) == 3 and png.stat().st_size > 10_000
    scores = [p["score"] for p in result["pairs"]]
    assert scores == sorted(scores, reverse=True)
    pose = np.array(result["pairs"][0]["T_cam_tcp_a"])
    assert pose.shape == (4, 4) and np.isclose(np.linalg.det(pose[:3, :3]), 1.0)


def test_analytic_pair_scores_equal_measures_on_a_box():
    """A 6 cm thick slab sampled every 2 mm with exact normals: the cloud contacts are the exact
    line–face intersections, so the measures equal ``measures.pair_measures``."""
    half = np.array([0.03, 0.15, 0.15])
    grid = np.arange(-0.15, 0.15 + 1e-9, 0.002)
    yy, zz = np.meshgrid(grid, grid, indexing="ij")
    faces = []
    for sign in (1.0, -1.0):
        faces.append(np.stack([np.full(yy.size, sign * half[0]), yy.ravel(), zz.ravel()], axis=1))
    points = np.concatenate(faces)
    normals = np.concatenate(
        [np.tile([1.0, 0, 0], (yy.size, 1)), np.tile([-1.0, 0, 0], (yy.size, 1))]
    )
    rng = np.random.default_rng(3)
    g = 6
    y, z = rng.uniform(-0.1, 0.1, g), rng.uniform(-0.1, 0.1, g)
    p1 = np.stack([np.full(g, half[0]), y, z], axis=1)
    p2 = np.stack([np.full(g, -half[0]), y, z], axis=1)
    approach = np.tile([0.0, np.sqrt(0.5), -np.sqrt(0.5)], (g, 1))
    poses = tcp_poses(p1, p2, approach)
    index_a, index_b = np.triu_indices(g, k=1)
    got = analytic_pair_scores(points, normals, poses, index_a, index_b, msv_max=0.05)
    contacts = np.stack([p1[index_a], p2[index_a], p1[index_b], p2[index_b]], axis=1)
    exact_normals = np.tile(np.array([[1.0, 0, 0], [-1.0, 0, 0]] * 2), (len(index_a), 1, 1))
    want = measures.pair_measures(contacts, exact_normals)
    assert got["found"].all() and not got["mirrored"].any()
    for name in ("omega", "lambda_min", "msv", "cos_theta_g"):
        np.testing.assert_allclose(got[name], want[name], rtol=1e-9, atol=1e-12)
    q = 0.4 * (1 - want["omega"]) + 0.5 * want["msv"] / 0.05 + 0.1 * want["cos_theta_g"]
    np.testing.assert_allclose(got["score"], q, rtol=1e-9)


def test_closed_loop_table(tiny_warehouse, exported, tmp_path):
    """Each method's pick on a scene's two re-rendered camera clouds, judged on the mesh: the
    rows are consistent (good ⇒ collision-free and force closure; collision-free ⇒ no
    collision of any kind; every ok pick has its poses) and the committed report reads them."""
    from flows.select import judged_scene

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    wh = Warehouse(root).init()
    reference = score_reference(wh)
    gripper = load_gripper(CONFIG.sampling.gripper)
    for scene_id in sorted(exported)[:2]:
        row = exported[scene_id][1]
        scene = judged_scene(wh, scene_id, CONFIG, gripper)
        checks = closed_loop_checks(scene.views, scene.truth, gripper, CONFIG, [], reference)
        wh.write("selection_checks", scene_id, checks.to_table(scene_id, row.object_id))
    con = connect(root)
    counts = con.sql(
        "select method, count(*) from selection_checks group by method order by 1"
    ).fetchall()
    methods = (
        "analytic",
        "analytic_lift",
        "analytic_payload",
        "oracle",
        "oracle_lift",
        "oracle_payload",
        "random",
    )
    assert counts == [(m, 2) for m in methods]
    bad = con.execute(
        "select count(*) from selection_checks "
        "where (good and not (collision_free and force_closure)) "
        "or (collision_free and (mesh_collision or table_collision or gripper_collision)) "
        "or (status = 'ok' and T_object_tcp_a is null)"
    ).fetchall()[0][0]
    assert bad == 0
    report = run_query(con, "selection_report", scene_ids=sorted(exported)[:2]).to_pylist()
    assert {r["method"] for r in report} == set(methods)
    for r in report:
        assert 0 <= r["pct_good"] <= r["pct_collision_free"] <= 100


def test_closed_loop_empty_split_exits_2(tiny_warehouse, tmp_path, capsys):
    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    wh = Warehouse(root).init()
    objects = connect(root).sql("select object_id, category from objects").fetchall()
    wh.write(
        "splits",
        "default",
        {
            "split_set": ["default"] * len(objects),
            "object_id": [o for o, _ in objects],
            "category": [c for _, c in objects],
            "split": ["train"] * len(objects),
            "seed": [0] * len(objects),
            "val_fraction": [0.0] * len(objects),
            "test_fraction": [0.0] * len(objects),
            "split_hash": ["h"] * len(objects),
        },
    )
    code = main(["closed-loop", "--split", "test", "--warehouse", str(root), "--preset", "tiny"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "split 'test'" in err, err
    assert not list((root / "tables" / "selection_checks").glob("shard=*-*"))
