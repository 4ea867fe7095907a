"""The real dataset flow: real Prefect (test harness), real Parquet, real DuckDB.

Covers: bad meshes become rejected rows and the run goes on; a second run executes no task
(read from Prefect's task-run states); changing one mesh re-executes only that object;
same seed ⇒ identical tables; kill -9 mid-run, then a re-run completes with no partial shard.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import trimesh

from da2_tasks.config import load_config
from da2_tasks.store.files import DIR_MTIMES_MARKER
from da2_tasks.store.warehouse import Warehouse
from schemas import SCHEMAS
from tests.helpers import (
    BAD_MESHES,
    TABLES_BY_OBJECT,
    assert_same_tables,
    good_meshes,
    run_da2,
    small_flow_config,
    table_rows,
    task_run_states,
    write_mesh,
)

pytestmark = pytest.mark.slow

CONFIG = small_flow_config()


@pytest.fixture
def mixed_folder(tmp_path) -> Path:
    folder = tmp_path / "meshes"
    folder.mkdir()
    good_meshes(folder)
    for name, (data, _) in BAD_MESHES.items():
        (folder / name).write_bytes(data)
    return folder


@pytest.mark.render
def test_flow_rejects_bad_meshes_caches_and_reruns_only_what_changed(
    prefect_harness, mixed_folder, warehouse
):
    from flows.pipeline import run_dataset

    first = run_dataset(warehouse, CONFIG, mixed_folder, preset="tiny")
    assert first["n_failed"] == 0, first["failures"]
    assert first["n_objects"] == 2 + len(BAD_MESHES)
    assert first["n_ok"] == 2 and first["n_rejected"] == len(BAD_MESHES)

    wh = Warehouse(warehouse)
    objects = {r["source_path"]: r for r in table_rows(wh, "objects", "source_path")}
    for name, (_, reason) in BAD_MESHES.items():
        assert objects[name]["status"] == "rejected" and reason in objects[name]["reason"]
    for name in ("stool.ply", "plank.stl"):
        row = objects[name]
        assert row["status"] == "ok" and row["reason"] is None
        assert 0.6 <= max(row["extents_m"]) <= 1.0
        assert (wh.root / row["mesh_path"]).exists()
    con = wh.connect()
    per_object = dict(con.sql("select object_id, count(*) from grasps group by 1").fetchall())
    assert set(per_object) == {objects[n]["object_id"] for n in ("stool.ply", "plank.stl")}
    assert con.sql("select count(*) from pairs").fetchall()[0][0] > 0
    labels = con.sql("select label, count(*) from pair_scores group by 1").fetchall()
    assert {label for label, _ in labels} <= {0, 1, 2} and labels
    runs = con.sql("select run_id, n_tasks, n_executed from runs").fetchall()
    assert runs == [(first["run_id"], first["n_tasks"], first["n_executed"])]
    con.close()

    # Second run, nothing changed: every task run is a cache hit, per Prefect's own records.
    second = run_dataset(warehouse, CONFIG, mixed_folder, preset="tiny")
    states = task_run_states(second["run_id"], second["n_tasks"])
    assert len(states) == second["n_tasks"] == first["n_tasks"]
    assert set(states) == {"Cached"}, states
    assert second["n_executed"] == 0

    # Change one mesh: only that object's tasks execute.
    write_mesh(mixed_folder / "plank.stl", trimesh.creation.box([0.9, 0.3, 0.03]))
    third = run_dataset(warehouse, CONFIG, mixed_folder, preset="tiny")
    states = task_run_states(third["run_id"], third["n_tasks"])
    executed = [name for name, state in third["task_states"] if state != "Cached"]
    assert executed and all("plank" in name for name in executed), executed
    assert states.count("Completed") == len(executed)
    assert sum(1 for name in executed if name.startswith("ingest")) == 1

    # A cache record cut short (kill -9 while Prefect wrote it) is a miss, not a failure.
    record = max((warehouse / "cache").iterdir(), key=lambda p: p.stat().st_mtime_ns)
    record.write_bytes(record.read_bytes()[:40])
    fourth = run_dataset(warehouse, CONFIG, mixed_folder, preset="tiny")
    assert fourth["n_failed"] == 0 and fourth["n_executed"] == 1, fourth["task_states"]


@pytest.mark.render
def test_same_seed_gives_identical_tables(prefect_harness, tmp_path):
    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    tables = []
    for name in ("a", "b"):
        wh = Warehouse(tmp_path / name)
        summary = run_dataset(wh.root, CONFIG, folder, preset="tiny")
        assert summary["n_failed"] == 0
        tables.append({t: table_rows(wh, t, "all") for t in TABLES_BY_OBJECT})
    for table in TABLES_BY_OBJECT:
        assert tables[0][table] == tables[1][table], table
        assert tables[0][table], table
    other = run_dataset(
        tmp_path / "c",
        load_config(
            "tiny",
            seed=7,
            sampling={"target_grasps": 60},
            pairs={"max_pairs": 60, "per_tercile": 20},
        ),
        folder,
        preset="tiny",
    )
    assert other["n_failed"] == 0
    assert table_rows(Warehouse(tmp_path / "c"), "grasps", "all") != tables[0]["grasps"]


def _da2(args: list[str], env: dict, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "flows.cli", *args],
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )


@pytest.mark.render
@pytest.mark.parametrize("grain", ["stage", "object"])
def test_kill_minus_nine_then_resume_leaves_no_partial_shard(tmp_path, isolated_prefect_env, grain):
    """Killed mid-run with either task grain: no partial shard, and the next run resumes from
    the cache (what the killed run finished is a hit)."""
    warehouse = tmp_path / "wh"
    args = ["dataset", "--preset", "tiny", "--limit", "6", "--warehouse", str(warehouse)]
    args += ["--tasks", grain]
    process = _da2(args, isolated_prefect_env)
    grasp_dir = warehouse / "tables" / "grasps"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if grasp_dir.exists() and len(list(grasp_dir.glob("shard=*/data.parquet"))) >= 2:
            break  # the empty shard + one object's: mid-run
        time.sleep(0.05)
    assert process.poll() is None, (
        "run finished before it could be killed:\n" + process.stdout.read()
    )
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()

    # Every shard on disk is complete and readable; no temp file is visible to a glob.
    for path in (warehouse / "tables").rglob("*.parquet"):
        pq.read_table(path)

    resumed = _da2(args, isolated_prefect_env)
    output, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, output
    # the first line says how it runs: --tasks given, threads chosen for 6 objects
    first = f"da2 dataset: 6 objects, --runner thread --tasks {grain} --workers 2 ("
    assert output.startswith(first), output
    assert "6 objects (of 14 source meshes; limit 6): 6 ok" in output
    assert "0 failed" in output
    cached = re.search(r"(\d+) cached, 0 failed", output)
    assert cached and int(cached.group(1)) > 0, output
    leftovers = [p for p in (warehouse / "tables").rglob("*") if p.name.startswith(".")]
    assert [p.name for p in leftovers] == [DIR_MTIMES_MARKER]  # the writers' marker, no temp file
    for path in (warehouse / "tables").rglob("*.parquet"):
        table = path.parts[-3]
        assert pq.read_table(path).schema.equals(SCHEMAS[table], check_metadata=False)
    con = Warehouse(warehouse).connect()
    assert con.sql("select count(distinct object_id) from pair_stats").fetchall()[0][0] == 6


def test_cli_missing_meshes_folder_is_a_one_line_error(tmp_path, isolated_prefect_env):
    args = ["dataset", "--meshes", str(tmp_path / "nope"), "--warehouse", str(tmp_path / "wh")]
    result = run_da2(args, isolated_prefect_env)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "meshes folder not found" in result.stderr
    assert not (tmp_path / "wh").exists()


def _servers_marked(marker: str) -> list[int]:
    """Prefect servers (uvicorn) whose environment carries ``marker``: started by us."""
    found = []
    for entry in os.listdir("/proc"):
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
            environ = Path(f"/proc/{entry}/environ").read_bytes()
        except OSError:
            continue
        if b"uvicorn" in cmdline and marker.encode() in environ:
            found.append(int(entry))
    return found


@pytest.mark.render
def test_dask_cluster_runs_the_same_flow_to_the_same_tables(prefect_harness, tmp_path, monkeypatch):
    """The flows run unchanged on a Dask cluster (prefect-dask), worker processes included,
    and produce the same tables as the local thread runner. The workers report to the flow's
    API (their task runs are in it) and start no Prefect server of their own."""
    from prefect_dask import DaskTaskRunner

    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    run_dataset(tmp_path / "local", CONFIG, folder, preset="tiny")
    marker = f"da2-test-{uuid.uuid4()}"
    monkeypatch.setenv("DA2_TEST_MARKER", marker)  # inherited by every process the run starts
    runner = DaskTaskRunner(
        cluster_kwargs={"n_workers": 2, "threads_per_worker": 1, "processes": True}
    )
    on_dask = run_dataset(tmp_path / "dask", CONFIG, folder, preset="tiny", task_runner=runner)
    assert on_dask["n_failed"] == 0 and on_dask["n_executed"] == on_dask["n_tasks"] > 0
    assert len(task_run_states(on_dask["run_id"], on_dask["n_tasks"])) == on_dask["n_tasks"]
    assert not _servers_marked(marker)
    assert_same_tables(tmp_path / "dask", tmp_path / "local")


@pytest.mark.render
def test_the_process_runner_runs_the_same_flow_to_the_same_tables(prefect_harness, tmp_path):
    """`--runner process` (flows/runners.py: Prefect's pool, the settings serialised once per
    settings object) gives the tables of the thread runner, every task run recorded."""
    from flows.pipeline import run_dataset
    from flows.runners import ProcessRunner

    folder = tmp_path / "meshes"
    good_meshes(folder)
    run_dataset(tmp_path / "local", CONFIG, folder, preset="tiny")
    runner = ProcessRunner(max_workers=2)
    pooled = run_dataset(tmp_path / "pool", CONFIG, folder, preset="tiny", task_runner=runner)
    assert pooled["n_failed"] == 0 and pooled["n_executed"] == pooled["n_tasks"] > 0
    assert len(task_run_states(pooled["run_id"], pooled["n_tasks"])) == pooled["n_tasks"]
    assert_same_tables(tmp_path / "pool", tmp_path / "local")


@pytest.mark.render
def test_a_shard_rewritten_by_another_config_is_not_a_cache_hit(prefect_harness, tmp_path):
    """Shards are keyed by object, cache records by config: after A → B → A the tables must
    hold A's rows again, not B's left behind by a cache hit."""
    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    (folder / "plank_copy.stl").write_bytes((folder / "plank.stl").read_bytes())
    wh = Warehouse(tmp_path / "wh")
    smaller = load_config(
        "tiny",
        limit=100,
        sampling={"target_grasps": 40},
        pairs={"max_pairs": 60, "per_tercile": 20},
        scenes={"scenes_per_object": 1},
    )

    first = run_dataset(wh.root, CONFIG, folder, preset="tiny")
    assert first["n_failed"] == 0
    assert any("plank_copy.stl: duplicate_of plank.stl" in line for line in first["rejected"])
    objects = table_rows(wh, "objects", "all")
    assert len([r for r in objects if r["status"] == "ok"]) == 2  # one object per content
    (copy,) = [r for r in objects if r["source_path"] == "plank_copy.stl"]  # ... and a row
    assert copy["status"] == "rejected" and copy["reason"].startswith("duplicate_of plank.stl")
    tables_a = {t: table_rows(wh, t, "all") for t in TABLES_BY_OBJECT}
    run_dataset(wh.root, smaller, folder, preset="tiny")
    assert {r["target"] for r in table_rows(wh, "grasp_stats", "all")} == {40}
    again = run_dataset(wh.root, CONFIG, folder, preset="tiny")
    assert again["n_failed"] == 0 and again["n_executed"] > 0
    for table in TABLES_BY_OBJECT:
        assert table_rows(wh, table, "all") == tables_a[table], table
    # ... and with the shards right again, the next run is all cache hits.
    assert run_dataset(wh.root, CONFIG, folder, preset="tiny")["n_executed"] == 0


@pytest.mark.render
def test_a_new_version_of_a_source_supersedes_the_old_one(prefect_harness, tmp_path):
    """Same file, another seed: the new object replaces the old in the views; the old shards
    move to superseded/ (nothing is deleted)."""
    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    wh = Warehouse(tmp_path / "wh")
    run_dataset(wh.root, CONFIG, folder, preset="tiny")
    old_ids = {r["object_id"] for r in table_rows(wh, "objects", "all")}
    reseeded = load_config(
        "tiny",
        limit=100,
        seed=5,
        sampling={"target_grasps": 60},
        pairs={"max_pairs": 60, "per_tercile": 20},
        scenes={"scenes_per_object": 1},
    )
    summary = run_dataset(wh.root, reseeded, folder, preset="tiny")
    assert summary["n_failed"] == 0
    con = wh.connect()
    for table in ("objects", "grasps", "pairs", "scenes", "scene_pairs"):
        ids = {row[0] for row in con.sql(f"select distinct object_id from {table}").fetchall()}
        assert len(ids) == 2 and not ids & old_ids, table
    con.close()
    kept = {
        p.name.removeprefix("shard=")
        for p in (wh.root / "superseded").rglob("shard=*")
        if p.parent.name == "objects"
    }
    assert kept == old_ids


@pytest.mark.render
def test_a_deleted_shard_is_rewritten_on_the_next_run(prefect_harness, tmp_path):
    """Cache records outlive shards deleted by hand, or a task killed between two writes:
    such a task runs again instead of being a hit that names missing data."""
    from flows.pipeline import run_dataset

    folder = tmp_path / "meshes"
    good_meshes(folder)
    wh = Warehouse(tmp_path / "wh")
    run_dataset(wh.root, CONFIG, folder, preset="tiny")
    before = table_rows(wh, "grasps", "all")
    victim = next(p for p in (wh.tables_dir / "grasps").glob("shard=*") if "_empty" not in p.name)
    (victim / "data.parquet").unlink()
    again = run_dataset(wh.root, CONFIG, folder, preset="tiny")
    assert again["n_failed"] == 0
    assert [name for name, state in again["task_states"] if state != "Cached"] == [
        name
        for name, _ in again["task_states"]
        if name.startswith("sample") and victim.name.removeprefix("shard=") in name
    ]
    assert table_rows(wh, "grasps", "all") == before
