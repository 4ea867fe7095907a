"""``--tasks object``: one Prefect task per object, each stage cached under its stage task's key.

Real Prefect (test harness), real Parquet, real rendering. The per-object grain must be
invisible in the data: the same tables as a task per stage, the same cache records (a
warehouse built one way is all hits the other way), the same repair of damaged outputs, and a
failing stage named with its object while the other objects go on.
"""

from __future__ import annotations

import os

import pytest

from da2_tasks.store.warehouse import Warehouse
from flows.pipeline import TASK_GRAINS
from tests.helpers import good_meshes, small_flow_config, task_run_states, task_run_tables

pytestmark = [pytest.mark.slow, pytest.mark.render]

CONFIG = small_flow_config()

TABLES = (
    "objects",
    "grasps",
    "grasp_stats",
    "pairs",
    "pair_stats",
    "pair_physics",
    "scenes",
    "scene_pairs",
    "scene_reach",
)
COUNTS = ("n_objects", "n_ok", "n_rejected", "n_tasks", "n_grasps", "n_pairs", "n_scenes")
COUNTS += ("n_visible", "n_usable", "n_payload_ok", "n_reachable", "n_failed")


def _tables(root) -> dict[str, str]:
    """Every table's rows in a fixed order, as text (reach's NaN joint angles compare equal)."""
    con = Warehouse(root).connect()
    try:
        return {
            t: repr(con.sql(f"select * from {t} order by all").to_arrow_table().to_pylist())
            for t in TABLES
        }
    finally:
        con.close()


def _executed(summary: dict) -> list[str]:
    return sorted(name for name, state in summary["task_states"] if state != "Cached")


def test_one_task_per_object_gives_the_stage_tasks_tables_and_cache_records(
    prefect_harness, tmp_path
):
    from flows.pipeline import run_dataset
    from flows.runners import ProcessRunner

    assert TASK_GRAINS == ("stage", "object")
    folder = tmp_path / "meshes"
    good_meshes(folder)
    by_stage = run_dataset(tmp_path / "stage", CONFIG, folder, preset="tiny")
    runner = ProcessRunner(max_workers=2)  # the grain meant for scale: pickled plans/results
    by_object = run_dataset(
        tmp_path / "object", CONFIG, folder, preset="tiny", task_runner=runner, tasks="object"
    )
    assert by_object["n_failed"] == 0, by_object["failures"]
    assert {k: by_object[k] for k in COUNTS} == {k: by_stage[k] for k in COUNTS}
    assert sorted(by_object["task_states"]) == sorted(by_stage["task_states"])
    assert by_object["n_executed"] == by_object["n_tasks"] == 2 * 6  # 6 stages, 1 scene
    # Prefect records one task run per object, not per stage; each one's table artifact (its
    # page in the UI) lists every stage the stage grain runs as a task, with its state.
    assert len(task_run_states(by_object["run_id"], 2)) == 2
    tables_shown = task_run_tables(by_object["run_id"])
    assert sorted(tables_shown) == sorted(f"object-{p.stem}" for p in folder.iterdir())
    shown = [(row["stage"], row["state"]) for rows in tables_shown.values() for row in rows]
    assert sorted(shown) == sorted(by_object["task_states"])
    tables = _tables(tmp_path / "stage")
    assert _tables(tmp_path / "object") == tables
    assert all(rows != "[]" for rows in tables.values()), tables

    # The cache records are the stage tasks' own: each warehouse is all hits the other way.
    again = run_dataset(tmp_path / "object", CONFIG, folder, preset="tiny")
    assert again["n_executed"] == 0 and again["n_cached"] == by_stage["n_tasks"]
    states = task_run_states(again["run_id"], again["n_tasks"])
    assert set(states) == {"Cached"} and len(states) == again["n_tasks"]
    again = run_dataset(tmp_path / "stage", CONFIG, folder, preset="tiny", tasks="object")
    assert again["n_executed"] == 0 and again["n_cached"] == by_stage["n_tasks"]
    assert _tables(tmp_path / "stage") == tables


def test_one_task_per_object_repairs_damage_and_names_a_failing_stage(prefect_harness, tmp_path):
    """Damage the way a user meets it: one object's grasps shard deleted (its sample stage runs
    again, nothing else of it), the other's mesh garbled in place with its size and time kept
    (only ``--repair``'s full check would see it) and its grasps deleted: its sample stage
    fails with the object's name and the reason in one line, its later stages do not run, the
    first object completes."""
    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    wh = Warehouse(tmp_path / "wh")
    first = run_dataset(wh.root, CONFIG, folder, preset="tiny", tasks="object")
    assert first["n_failed"] == 0, first["failures"]
    con = wh.connect()
    ids = dict(con.sql("select source_path, object_id from objects").fetchall())
    con.close()
    stool, plank = ids["stool.ply"], ids["plank.stl"]
    before = _tables(wh.root)
    wh.shard_path("grasps", stool).unlink()
    wh.shard_path("grasps", plank).unlink()
    mesh = wh.mesh_path(plank)
    kept = mesh.stat()
    mesh.write_bytes(b"\0" * kept.st_size)
    os.utime(mesh, ns=(kept.st_atime_ns, kept.st_mtime_ns))  # as a disk's error: time kept too

    second = run_dataset(wh.root, CONFIG, folder, preset="tiny", tasks="object")
    assert second["n_failed"] == 1
    (failure,) = second["failures"]
    assert failure.startswith(f"sample plank ({plank}): ") and "\n" not in failure, failure
    assert _executed(second) == [f"sample plank ({plank})", f"sample stool ({stool})"]
    assert second["n_repaired"] == 2
    assert not [n for n, _ in second["task_states"] if plank in n and n.startswith("label")]
    assert wh.shard_path("grasps", stool).is_file()  # rewritten
    assert not wh.shard_path("grasps", plank).exists()  # nothing half-written

    # Repair the mesh (the ingest stage rewrites it once the shard names it damaged): delete
    # the mesh and the next run is whole again, equal to the first.
    mesh.unlink()
    third = run_dataset(wh.root, CONFIG, folder, preset="tiny", tasks="object")
    assert third["n_failed"] == 0, third["failures"]
    assert _tables(wh.root) == before
