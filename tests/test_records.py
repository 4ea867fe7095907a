"""Each table's record writes exactly its schema and reads back what it wrote."""

from __future__ import annotations

import numpy as np
import pytest

from da2_tasks.config import SamplingConfig
from da2_tasks.grasps.gripper import load_gripper
from da2_tasks.grasps.sampling import sample_grasps
from schemas.records import (
    RECORDS,
    GraspSet,
    GraspStats,
    PairSet,
    PairStats,
    ScenePairs,
    SceneRecord,
)
from schemas.tables import SCHEMAS


@pytest.fixture(scope="module")
def grasps() -> GraspSet:
    import trimesh

    mesh = trimesh.creation.box(extents=(0.06, 0.3, 0.3))
    config = SamplingConfig(target_grasps=40)
    return sample_grasps(mesh, config, load_gripper(), np.random.default_rng(3))


def _same(a, b) -> None:
    for name in a.__dataclass_fields__:
        if name == "stats":
            continue
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=name)
            assert x.dtype == np.asarray(y).dtype or name.startswith("T_"), name
        elif isinstance(x, float) and np.isnan(x):
            assert np.isnan(y), name
        else:
            assert x == y, name


def test_every_table_with_a_kernel_has_a_record_of_its_schema():
    for table, record in RECORDS.items():
        assert record.schema.equals(SCHEMAS[table]), table


def test_grasps_round_trip_and_the_sampler_output_is_the_record(grasps):
    assert len(grasps) > 0 and grasps.cone_tan == SamplingConfig().cone_tan
    table = grasps.to_table("obj")
    assert table.schema.equals(SCHEMAS["grasps"]) and table.num_rows == len(grasps)
    back = GraspSet.from_table(table)
    _same(grasps, back)
    np.testing.assert_allclose(table.column("width_m").to_numpy(), grasps.width_m)
    stats = GraspStats.from_counts(grasps.stats)
    assert GraspStats.from_table(stats.to_table("obj")) == stats
    assert stats.n_grasps == len(grasps)


def test_pairs_and_pair_stats_round_trip():
    rng = np.random.default_rng(0)
    pairs = PairSet(
        grasp_a=np.array([0, 1, 2]),
        grasp_b=np.array([3, 4, 5]),
        omega=rng.random(3),
        msv=rng.random(3),
        lambda_min=rng.random(3),
        cos_theta_g=rng.random(3),
        tercile=np.array([0, 1, 2], dtype=np.int8),
    )
    back = PairSet.from_table(pairs.to_table("obj"))
    _same(pairs, back)
    np.testing.assert_array_equal(back.pair_id, [0, 1, 2])
    stats = PairStats.from_counts(6, {"n_candidates": 15, "n_kept": 3})
    assert stats.n_too_close == 0 and stats.reason is None
    assert PairStats.from_table(stats.to_table("obj")) == stats


def test_scene_records_round_trip_including_a_skipped_scene():
    skipped = SceneRecord.skipped(
        "obj-000",
        "obj",
        0,
        "no stable pose",
        np.arange(6.0),
        intrinsics_preset="realsense",
        voxel_size_m=0.0,
        depth_noise_m=0.001,
        seed=7,
    )
    table = skipped.to_table()
    assert table.schema.equals(SCHEMAS["scenes"])
    _same(skipped, SceneRecord.from_table(table))
    pairs = ScenePairs(
        pair_id=np.arange(3, dtype=np.int32),
        n_points_a=np.array([0, 9, 30], dtype=np.int32),
        n_points_b=np.array([12, 20, 40], dtype=np.int32),
        visible=np.array([False, True, True]),
        table_collision=np.array([False, False, True]),
    )
    back = ScenePairs.from_table(pairs.to_table("obj-000", "obj"))
    _same(pairs, back)
    assert back.usable.tolist() == [False, True, False]
    assert ScenePairs.empty().to_table("s", "o").num_rows == 0
