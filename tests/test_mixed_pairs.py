"""Mixed pairs (``sampling.gripper_b``): arm A carries the 2F-85, arm B another gripper.

Grasps are sampled for each gripper, and each pair holds one of each: the invariants of today's
grasps and pairs hold with each grasp checked against its own gripper (trimesh for the surface
and the boxes, FCL for the gripper–gripper overlap of A's boxes against B's, a naive 6×12 grasp
matrix for the measures: the helpers of tests/test_gripper_sampling.py and test_measures.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from da2_tasks.config import PairConfig, SamplingConfig, load_config
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.grasps.pairing import label_pairs
from da2_tasks.grasps.sampling import sample_grasps, sample_run_grasps
from da2_tasks.scenes import crops
from da2_tasks.store.files import EMPTY_SHARD
from da2_tasks.store.warehouse import Warehouse
from schemas.records import GraspSet, PairSet, PairStats, ScenePairs, SceneRecord
from tests.helpers import good_meshes
from tests.test_measures import check_pair_set
from tests.test_sampling import _box_sample_points

CONFIG = SamplingConfig(target_grasps=60)
PAIRS = PairConfig(max_pairs=60, per_tercile=20)
APPROACH_M = CONFIG.approach_distance_m


def _mixed(mesh: trimesh.Trimesh, name_b: str, key: str, config: SamplingConfig = CONFIG):
    grippers = [load_gripper(), load_gripper(name_b)]
    rngs = [np.random.default_rng(7), np.random.default_rng(8)]
    return grippers, sample_run_grasps(mesh, config, grippers, rngs, mesh_key=key)


def check_grasps_of_each_gripper(mesh: trimesh.Trimesh, grasps: GraspSet, grippers) -> None:
    """Contacts on the surface, widths within the grasp's own gripper's opening, no box of the
    grasp's own gripper (at the pose and along the approach) inside the mesh."""
    for contact in (grasps.contact1, grasps.contact2):
        _closest, distance, _faces = trimesh.proximity.closest_point(mesh, contact)
        assert distance.max() < 1e-6
    for index, gripper in enumerate(grippers):
        own = grasps.gripper == index
        assert own.any(), f"no grasp of {gripper.name}"
        assert (grasps.width_m[own] <= gripper.max_width_m + 1e-12).all()
        points = _box_sample_points(grasps.poses[own], APPROACH_M, gripper=gripper)
        signed = trimesh.proximity.signed_distance(mesh, points.reshape(-1, 3))
        assert (signed < 1e-6).all(), f"a box of {gripper.name} penetrates the mesh"


@pytest.fixture(scope="module")
def stool() -> trimesh.Trimesh:
    from da2_tasks.objects.procedural import builtin_objects

    mesh = next(o for o in builtin_objects(1) if o.category == "stool4").mesh.copy()
    mesh.apply_translation(-mesh.center_mass)
    return mesh


@pytest.mark.parametrize("name_b", ["franka_hand", "robotiq_2f140"])
def test_mixed_grasps_and_pairs_keep_the_invariants(stool, name_b):
    grippers, grasps = _mixed(stool, name_b, "stool4")
    assert np.array_equal(grasps.grasp_id, np.arange(len(grasps)))
    # arm A's grasps first, each gripper's exactly what sampling with it alone gives
    assert np.all(np.diff(grasps.gripper) >= 0)
    for index, gripper in enumerate(grippers):
        alone = sample_grasps(stool, CONFIG, gripper, np.random.default_rng(7 + index), "stool4")
        own = grasps.gripper == index
        assert np.array_equal(grasps.poses[own], alone.poses)
        assert np.array_equal(grasps.contact2[own], alone.contact2)
    assert grasps.stats["n_grasps"] == len(grasps) == 2 * CONFIG.target_grasps
    check_grasps_of_each_gripper(stool, grasps, grippers)

    pairs = label_pairs(
        grasps, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    assert len(pairs) == PAIRS.max_pairs, pairs.stats
    check_pair_set(pairs, grasps, PAIRS, grippers[0], grippers[1])
    again = label_pairs(
        grasps, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    assert np.array_equal(again.grasp_a, pairs.grasp_a) and np.array_equal(again.msv, pairs.msv)


def test_arm_b_with_the_2f140_grasps_what_no_2f85_can():
    """The mixing is real: a 10 cm slab beside a 3 cm bar. The 2F-85 (85 mm) grasps only the
    bar; with the 2F-140 on arm B, kept pairs hold the slab across its 10 cm on B's side."""
    slab = trimesh.creation.box([0.4, 0.3, 0.1])
    bar = trimesh.creation.box([0.4, 0.03, 0.03])
    bar.apply_translation([0.0, 0.3, 0.0])
    mesh = trimesh.util.concatenate([slab, bar])
    grippers, grasps = _mixed(
        mesh, "robotiq_2f140", "slab-and-bar", SamplingConfig(target_grasps=40)
    )
    check_grasps_of_each_gripper(mesh, grasps, grippers)
    assert (grasps.width_m[grasps.gripper == 0] < 0.085).all()
    pairs = label_pairs(
        grasps, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    check_pair_set(pairs, grasps, PAIRS, grippers[0], grippers[1])
    width_b = grasps.width_m[pairs.grasp_b]
    assert (width_b > 0.099).sum() >= 5, np.sort(width_b)


def test_a_gripper_without_grasps_leaves_no_pair_and_says_why(stool):
    grippers, grasps = _mixed(stool, "franka_hand", "stool4")
    only_a = GraspSet(
        grasps.poses, grasps.contact1, grasps.contact2, grasps.normal1, grasps.normal2
    )  # gripper: all 0
    pairs = label_pairs(
        only_a, PAIRS, grippers[0], APPROACH_M, np.random.default_rng(3), grippers[1]
    )
    assert len(pairs) == 0 and pairs.stats["n_candidates"] == 0
    assert (
        pairs.stats["reason"] == "no grasp of one gripper (120 of robotiq_2f85, 0 of franka_hand)"
    )


def test_one_gripper_gives_the_grasps_of_sample_grasps(stool):
    gripper = load_gripper()
    one = sample_run_grasps(stool, CONFIG, [gripper], [np.random.default_rng(7)], "stool4")
    alone = sample_grasps(stool, CONFIG, gripper, np.random.default_rng(7), "stool4")
    assert one.to_table("x").equals(alone.to_table("x"))
    assert (one.gripper == 0).all()


def test_gripper_b_keys_and_validation():
    from flows.keys import gripper_hash, grippers_hash

    default = load_config("tiny")
    same = load_config("tiny", sampling={"gripper_b": "robotiq_2f85"})
    mixed = load_config("tiny", sampling={"gripper_b": "franka_hand"})
    assert default.sampling.grippers == same.sampling.grippers == ("robotiq_2f85",)
    assert mixed.sampling.grippers == ("robotiq_2f85", "franka_hand")
    # a default run's hashes leave the new field out (its caches stay valid) ...
    assert "gripper_b" not in default.key_dict()["sampling"]
    # (the tiny preset's sampling hash as main computed it before the field existed, f1945d2)
    assert default.stage_hash("sampling") == "99b5007f8faf4178"
    # ... a mixed run's hold it and the second file's content
    assert mixed.stage_hash("sampling") != default.stage_hash("sampling")
    assert grippers_hash(mixed) == (gripper_hash("robotiq_2f85"), gripper_hash("franka_hand"))
    from da2_tasks.config import ConfigError

    with pytest.raises(ConfigError, match=r"sampling\.gripper_b"):
        load_config("tiny", sampling={"gripper_b": "no_such_gripper"})


@pytest.mark.render
def test_a_mixed_dataset_run(prefect_harness, tmp_path):
    """The dataset flow with gripper_b = the Franka Hand: grasps of both grippers, pairs of one
    of each, every invariant checked on the warehouse's tables."""
    from da2_tasks.objects import ingest
    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    config = load_config(
        "tiny",
        sampling={"target_grasps": 40, "gripper_b": "franka_hand"},
        pairs={"max_pairs": 30, "per_tercile": 10},
        scenes={"scenes_per_object": 1},
    )
    summary = run_dataset(tmp_path / "wh", config, folder, preset="tiny")
    assert summary["n_failed"] == 0, summary["failures"]
    wh = Warehouse(tmp_path / "wh")
    grippers = [load_gripper(), load_gripper("franka_hand")]
    ids = sorted(p.name.removeprefix("shard=") for p in (wh.tables_dir / "pairs").glob("shard=*"))
    ids = [i for i in ids if i != EMPTY_SHARD]
    assert len(ids) == 2, ids
    for object_id in ids:
        grasps = GraspSet.from_table(wh.read("grasps", object_id))
        stats = PairStats.from_table(wh.read("pair_stats", object_id))
        pairs = dataclasses.replace(
            PairSet.from_table(wh.read("pairs", object_id)), stats=dataclasses.asdict(stats)
        )
        mesh = ingest.load_normalised(wh.mesh_path(object_id))
        check_grasps_of_each_gripper(mesh, grasps, grippers)
        assert len(pairs) > 0, stats
        check_pair_set(pairs, grasps, config.pairs, grippers[0], grippers[1])
        # the scene counts each arm's points in its own gripper's closing volume
        (scene_dir,) = [
            p
            for p in (wh.tables_dir / "scenes").glob("shard=*")
            if p.name != f"shard={EMPTY_SHARD}"
            and SceneRecord.from_table(wh.read("scenes", p.name[6:])).object_id == object_id
        ]
        scene = SceneRecord.from_table(wh.read("scenes", scene_dir.name[6:]))
        scene_pairs = ScenePairs.from_table(wh.read("scene_pairs", scene.scene_id))
        assert np.array_equal(scene_pairs.pair_id, pairs.pair_id)
        points, _view = np.load(wh.root / scene.points_path).values()
        world = scene.T_world_object @ grasps.poses
        for counts, rows, gripper in (
            (scene_pairs.n_points_a, pairs.grasp_a, grippers[0]),
            (scene_pairs.n_points_b, pairs.grasp_b, grippers[1]),
        ):
            expected = crops.closing_volume_counts(points, world[rows], gripper)
            np.testing.assert_array_equal(counts, expected)
            assert expected.any()
