"""cloud_pairs (learning/cloud_pairs.py, flows/cloud_pairs.py): selection's own candidates of a
scene labelled on the mesh, payloads, a seeded lift sample, success; the cloud file a model crops
from; bad scenes in one line; the stage cached per scene on a real warehouse."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from da2_tasks.config import RunConfig, SceneConfig, load_config
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.learning import closed_loop
from da2_tasks.learning.candidates import ScoreReference
from da2_tasks.learning.cloud import CameraView, CloudError
from da2_tasks.learning.cloud_pairs import lift_sample, scene_cloud_pairs
from da2_tasks.learning.features import SceneCrops, crop_index
from da2_tasks.scenes import render
from schemas.records import LIFT_STRATA, CloudPairs
from tests.helpers import crate_scene

SCENES = SceneConfig(intrinsics="realsense")
LIFTS = 6
CONFIG = dataclasses.replace(
    RunConfig(),
    scenes=SCENES,
    select=dataclasses.replace(RunConfig().select, cloud_pair_lifts=LIFTS),
)
REFERENCE = ScoreReference(msv_max=0.08, threshold_medium=0.5, threshold_good=0.6)


@pytest.fixture(scope="module")
def scene():
    return crate_scene(render.get_renderer(), SCENES, CONFIG.sampling.approach_distance_m)


@pytest.fixture(scope="module")
def labelled(scene):
    views, truth, _, camera1 = scene
    return scene_cloud_pairs(
        views, truth, load_gripper(), CONFIG, REFERENCE, camera1, "cloud_pairs/x.npz"
    )


def test_lift_sample_is_half_random_half_lowest_bound_and_seeded():
    rows = np.arange(100, 200)
    bound = np.linspace(10.0, 1.0, 100)  # the last rows may need the least force
    picked, stratum = lift_sample(rows, bound, 20, 0.5, np.random.default_rng(3))
    again, _ = lift_sample(rows, bound, 20, 0.5, np.random.default_rng(3))
    np.testing.assert_array_equal(picked, again)
    assert len(set(picked)) == 20 and set(picked) <= set(rows)
    assert (stratum == 0).sum() == (stratum == 1).sum() == 10
    random_rows = set(picked[stratum == 0])
    rest = [r for r in rows[::-1] if r not in random_rows]  # lowest bound first
    assert set(picked[stratum == 1]) == set(rest[:10])
    few, few_stratum = lift_sample(rows[:3], bound[:3], 20, 0.5, np.random.default_rng(0))
    assert sorted(few) == [100, 101, 102] and len(few_stratum) == 3
    none, _ = lift_sample(rows, bound, 0, 0.5, np.random.default_rng(0))
    assert len(none) == 0
    only_payload, s = lift_sample(rows, bound, 5, 0.0, np.random.default_rng(0))
    assert (s == 1).all() and sorted(only_payload) == list(range(195, 200))


def test_rows_are_selections_candidates_labelled_as_the_closed_loop_labels_them(scene, labelled):
    views, truth, _, _ = scene
    record = labelled.record
    judged = closed_loop.label_candidates(views, truth, load_gripper(), CONFIG, REFERENCE)
    found, labels = judged.found, judged.labels
    assert len(record) == len(found.index_a) == labelled.counts["n_candidates"] > 0
    np.testing.assert_array_equal(record.grasp_a, found.index_a)
    np.testing.assert_array_equal(record.grasp_b, found.index_b)
    np.testing.assert_array_equal(record.pose_a, found.grasps.poses[found.index_a])
    for name in (
        "collision_free",
        "force_closure",
        "label",
        "mesh_collision_a",
        "gripper_collision",
    ):
        np.testing.assert_array_equal(getattr(record, name), labels[name], err_msg=name)
    np.testing.assert_array_equal(record.score, labels["score"])
    # T_canonical_tcp through the true T_object_canonical is the labelled T_object_tcp
    cloud = labelled.cloud
    np.testing.assert_allclose(
        np.einsum("ij,njk->nik", cloud["T_object_canonical"], record.pose_a),
        judged.poses[found.index_a],
        atol=1e-12,
    )
    assert (record.width_a > 0).all() and (record.width_a <= 0.085 + 1e-9).all()


def test_labels_are_the_mesh_truth_of_the_stored_poses(scene, labelled):
    """Independently of label_candidates: each stored pose, mapped through the true
    T_object_canonical, collides with the mesh exactly where FCL (or a box wholly inside the
    mesh) says so; the pair flags compose as documented."""
    _, truth, mesh, _ = scene
    record, cloud = labelled.record, labelled.cloud
    rows = np.random.default_rng(0).choice(len(record), size=min(150, len(record)), replace=False)
    for side in ("a", "b"):
        poses = np.einsum(
            "ij,njk->nik", cloud["T_object_canonical"], getattr(record, f"pose_{side}")[rows]
        )
        centres, _, _ = truth.collider.gripper.boxes_at(poses, CONFIG.sampling.approach_distance_m)
        inside = mesh.ray.contains_points(centres.reshape(-1, 3)).reshape(len(rows), -1)
        expected = truth.collider.exact_collides(poses) | inside.any(axis=1)
        np.testing.assert_array_equal(getattr(record, f"mesh_collision_{side}")[rows], expected)
    hit = (
        record.mesh_collision_a
        | record.mesh_collision_b
        | record.table_collision
        | record.gripper_collision
    )
    np.testing.assert_array_equal(record.collision_free, ~hit)
    assert (record.antipodal <= record.contacts_found).all()
    assert (record.force_closure <= record.contacts_found).all()
    known = ~np.isnan(record.score)
    np.testing.assert_array_equal(known, record.contacts_found)
    q = record.score[known]
    classes = np.where(
        q >= REFERENCE.threshold_good, 2, np.where(q >= REFERENCE.threshold_medium, 1, 0)
    )
    np.testing.assert_array_equal(record.label[known], classes)
    assert (record.label[~known] == -1).all()
    assert record.collision_free.any() and hit.any()  # the scene exercises both outcomes


def test_success_payload_and_lifts_agree(labelled):
    record = labelled.record
    true_pair = record.collision_free & record.force_closure
    success = record.success
    assert (success[~true_pair] == 0).all()  # collides or no closure: fails without a lift
    simulated = record.simulated
    assert simulated.sum() == min(LIFTS, true_pair.sum()) == labelled.counts["n_lifts"]
    assert (true_pair[simulated]).all()
    np.testing.assert_array_equal(success[simulated], record.lifted[simulated])
    assert np.isnan(success[true_pair & ~simulated]).all()
    assert set(np.unique(record.lift_stratum[simulated])) <= {0, 1}
    assert (record.lift_stratum == LIFT_STRATA.index("random")).sum() == LIFTS // 2
    assert np.isfinite(record.max_payload_kg[simulated]).all()  # every simulated pair solved
    exact = np.isfinite(record.max_payload_kg)
    assert (record.force_closure[exact]).all()
    payload = CONFIG.physics.payload_kg
    np.testing.assert_array_equal(
        record.payload_ok[exact], record.max_payload_kg[exact] >= payload * (1 - 1e-6)
    )
    assert not record.payload_ok[~record.force_closure].any()
    assert (record.pads_touching[simulated] >= 0).all() and (
        record.pads_touching[~simulated] == -1
    ).all()


def test_the_table_round_trips_and_null_means_unknown(labelled):
    record = labelled.record
    table = record.to_table("scene", "object")
    assert table.schema.equals(CloudPairs.schema) and table.num_rows == len(record)
    back = CloudPairs.from_table(table)
    for name in ("grasp_a", "lift_stratum", "lifted", "pads_touching", "label", "payload_ok"):
        np.testing.assert_array_equal(getattr(back, name), getattr(record, name), err_msg=name)
    np.testing.assert_array_equal(back.pose_b, record.pose_b)
    np.testing.assert_array_equal(back.max_payload_kg, record.max_payload_kg)
    success = table.column("success").to_numpy(zero_copy_only=False)
    known = ~np.isnan(record.success)
    assert table.column("success").null_count == (~known).sum()
    np.testing.assert_array_equal(success[known].astype(bool), record.success[known] == 1)
    assert table.column("lifted").null_count == (~record.simulated).sum()
    assert set(table.column("cloud_path").to_pylist()) == {"cloud_pairs/x.npz"}


def test_the_cloud_file_gives_the_crops_of_every_candidate(labelled):
    record, cloud = labelled.record, labelled.cloud
    crops = SceneCrops.from_arrays(cloud)  # what the training stage's loader reads
    np.testing.assert_array_equal(crops.row_a, record.grasp_a)
    np.testing.assert_array_equal(crops.n_points_a, record.n_closing_a)  # selection's own count
    np.testing.assert_array_equal(crops.n_points_b, record.n_closing_b)
    offsets, indices = crop_index(crops.points, cloud["grasp_poses"], load_gripper())
    np.testing.assert_array_equal(offsets, crops.offsets)
    np.testing.assert_array_equal(indices, crops.indices)
    assert len(cloud["normals"]) == len(cloud["view"]) == len(crops.points)
    assert set(np.unique(cloud["view"])) == {0, 1}  # both cameras fused


def test_bad_scenes_are_one_line(scene):
    views, truth, _, camera1 = scene
    gripper = load_gripper()
    with pytest.raises(CloudError, match="second camera is missing") as missing:
        closed_loop.camera_views(None, None, "x", np.eye(4), [np.eye(4), None], None, SCENES, [])
    direction = np.random.default_rng(0).normal(size=(5000, 3))
    ball = direction / np.linalg.norm(direction, axis=1, keepdims=True) * 0.3 + [0, 0, 2]
    with pytest.raises(CloudError) as no_table:  # no support plane in the cloud
        scene_cloud_pairs(
            [CameraView(ball, np.eye(4), views[0].intrinsics)],
            truth,
            gripper,
            CONFIG,
            REFERENCE,
            camera1,
            "x.npz",
        )
    narrow = dataclasses.replace(CONFIG, select=dataclasses.replace(CONFIG.select, max_grasps=2))
    narrow = dataclasses.replace(
        narrow, select=dataclasses.replace(narrow.select, min_pair_distance_m=5.0)
    )
    with pytest.raises(CloudError, match="no feasible pair") as empty:  # no candidate pair
        scene_cloud_pairs(views, truth, gripper, narrow, REFERENCE, camera1, "x.npz")
    for error in (missing, no_table, empty):
        assert "\n" not in str(error.value)
    empty_rows = CloudPairs.empty("x.npz", 0.08, 0.5, 0.6).to_table("s", "o")
    assert empty_rows.num_rows == 0 and empty_rows.schema.equals(CloudPairs.schema)


def test_the_stage_writes_a_shard_per_scene_cached_deterministic_and_one_line_per_bad_scene(
    tiny_warehouse, tmp_path
):
    from da2_tasks.store.queries import connect
    from da2_tasks.store.warehouse import Warehouse
    from flows.cloud_pairs import run_cloud_pairs

    root = tmp_path / "wh"
    shutil.copytree(tiny_warehouse, root)
    config = dataclasses.replace(
        CONFIG, select=dataclasses.replace(CONFIG.select, cloud_pair_lifts=2)
    )
    scene_ids = [
        r[0] for r in connect(root).sql("select scene_id from scenes order by 1").fetchall()
    ]
    first = run_cloud_pairs(root, config, ("train", "val", "test"), limit=2)
    assert first["n_executed"] == 2 and first["scenes"] == scene_ids[:2] and not first["skipped"]
    con = connect(root)
    rows = con.sql(
        "select scene_id, count(*), count(lifted), count(success), "
        # success known true only for a collision-free force-closure pair that lifted
        "count(*) filter (where success and not (collision_free and force_closure and lifted)), "
        # a simulated pair's success is its lift; a pair that collides or has no closure fails
        "count(*) filter (where lifted is not null and success is distinct from lifted), "
        "count(*) filter (where not (collision_free and force_closure) "
        "  and success is distinct from false), "
        # unknown exactly where a true pair was not simulated
        "count(*) filter (where (success is null) <> "
        "  (collision_free and force_closure and lifted is null)) "
        "from cloud_pairs group by 1 order by 1"
    ).fetchall()
    assert [r[0] for r in rows] == scene_ids[:2]
    for _, n, lifted, known, *wrong in rows:
        assert n > 0 and lifted == 2 and known >= lifted and wrong == [0, 0, 0, 0]
    from da2_tasks.store.queries import rows as query_rows

    summary = query_rows(con, "cloud_pairs_summary")  # one row per split (or 'all')
    n_scenes = con.sql("select count(*) from scenes where status = 'ok'").fetchall()[0][0]
    assert sum(r["scenes"] for r in summary) == n_scenes
    assert sum(r["scenes_with_candidates"] for r in summary) == 2
    assert sum(r["candidates"] for r in summary) == sum(r[1] for r in rows)
    assert sum(r["lifts"] for r in summary) == 4  # 2 per scene: one random, one payload
    for r in (r for r in summary if r["lifts"]):
        assert r["lifts_random"] == r["lifts_payload"] == r["lifts"] // 2
        assert r["successes"] == round(r["lifted_share"] * r["lifts"])  # only lifts succeed
    paths = con.sql("select distinct cloud_path from cloud_pairs").fetchall()
    assert len(paths) == 2
    for (path,) in paths:
        assert SceneCrops.from_arrays(np.load(root / path)).points.shape[1] == 3
    again = run_cloud_pairs(root, config, ("train", "val", "test"), limit=2)
    assert again["n_executed"] == 0 and again["n_cached"] == 2  # an unchanged run: nothing
    # determinism: a scene computed again (its shard and cloud file gone) is the same table
    wh = Warehouse(root)
    before = wh.read("cloud_pairs", scene_ids[0])
    (cloud_path,) = set(before.column("cloud_path").to_pylist())
    cloud_before = dict(np.load(root / cloud_path))
    wh.shard_path("cloud_pairs", scene_ids[0]).unlink()
    (root / cloud_path).unlink()
    redo = run_cloud_pairs(root, config, ("train", "val", "test"), limit=2)
    assert redo["n_executed"] == 1 and redo["n_cached"] == 1
    assert wh.read("cloud_pairs", scene_ids[0]).equals(before)
    cloud_after = np.load(root / cloud_path)
    assert set(cloud_after) == set(cloud_before)
    for name, array in cloud_before.items():
        np.testing.assert_array_equal(cloud_after[name], array, err_msg=name)
    # a scene with no candidate pair: its rows are none, the run says why in one line
    narrow = dataclasses.replace(
        config, select=dataclasses.replace(config.select, max_grasps=2, min_pair_distance_m=5.0)
    )
    broken = run_cloud_pairs(root, narrow, ("train", "val", "test"), limit=1)
    assert broken["n_failed"] == 0 and len(broken["skipped"]) == 1
    assert "no feasible pair" in broken["skipped"][0] and "\n" not in broken["skipped"][0]
    assert wh.read("cloud_pairs", scene_ids[0]).num_rows == 0


def test_the_lift_checks_settings_rekey_the_closed_loop_not_cloud_pairs(tmp_path):
    """cloud_pairs ranks no candidate: tuning select.cloud_lift_* or payload_com (or the
    cloud_lift kernel) re-runs the closed loop, whose picks it changes, and never this
    20-minute stage nor the evaluated pairs' analytic reference; a setting they do read (the
    voxel grid) re-keys them all."""
    from flows import keys

    config, reference, where = load_config("learn"), (0.08, 0.5, 0.6), tmp_path / "wh"
    checked = dataclasses.replace(
        config,
        select=dataclasses.replace(
            config.select,
            cloud_lift_mass_factor=2.0,
            cloud_lift_relaxed_factor=1.5,
            payload_com="points_mean",
        ),
    )
    voxels = dataclasses.replace(
        config, select=dataclasses.replace(config.select, voxel_size_m=0.004)
    )

    def both(c):
        return (
            keys.cloud_pairs_key("s", where, c, reference),
            keys.closed_loop_key("s", where, c, [], reference),
        )

    (pairs, loop), (pairs_checked, loop_checked) = both(config), both(checked)
    assert pairs_checked == pairs and loop_checked != loop
    inputs = {"crop_keys": ["c"], "samples_digest": "d"}  # nor the analytic reference's key
    analytic = [keys.analytic_key(inputs, 0.08, "robotiq_2f85", c) for c in (config, checked)]
    assert analytic[0] == analytic[1]
    assert keys.analytic_key(inputs, 0.08, "robotiq_2f85", voxels) != analytic[0]
    pairs_voxels, loop_voxels = both(voxels)
    assert pairs_voxels != pairs and loop_voxels != loop
    assert set(keys.RANKING_NEUTRAL) == {
        f.name for f in dataclasses.fields(config.select) if f.name.startswith("cloud_lift_")
    } | {"payload_com"}  # every setting of the check and the payload's, at the value left out
