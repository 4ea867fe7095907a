"""Fault injection, in-process part: damage every kind of artefact a task writes, twice in a
row, and check that each run repairs it (re-running only the damaged object's task), that
queries over intact tables keep working meanwhile, and that a moved warehouse stays cached.

Real Prefect (the session's test server), real Parquet, real DuckDB; every round asserts the
warehouse afterwards: ``verify`` clean and the tables equal to the clean run's.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from da2_tasks.store.verify import verify
from da2_tasks.store.warehouse import Warehouse, existing_objects
from tests.helpers import small_flow_config

pytestmark = pytest.mark.slow

CONFIG = small_flow_config(limit=2)
TABLES = ("objects", "grasps", "grasp_stats", "pairs", "pair_stats", "scenes", "scene_pairs")


def _tables(root: Path) -> dict[str, list]:
    con = Warehouse(root).connect()
    try:
        return {
            t: con.sql(f"select * exclude (seed) from {t} order by all").fetchall()
            if t in ("objects", "scenes")
            else con.sql(f"select * from {t} order by all").fetchall()
            for t in TABLES
        }
    finally:
        con.close()


@pytest.fixture(scope="module")
def clean(tmp_path_factory, prefect_harness) -> tuple[Path, dict]:
    """A clean 2-object warehouse (builtin set, tiny preset, --limit 2) and its tables."""
    from flows.pipeline import run_dataset

    root = tmp_path_factory.mktemp("clean") / "wh"
    summary = run_dataset(root, CONFIG, preset="tiny")
    assert summary["n_failed"] == 0, summary["failures"]
    assert summary["n_objects"] == summary["n_ok"] == 2 and summary["n_scenes"] == 2
    return root, _tables(root)


def _executed(summary: dict) -> list[str]:
    return sorted(name.split()[0] for name, state in summary["task_states"] if state != "Cached")


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def test_every_artefact_kind_is_repaired_every_time_it_is_damaged(clean, tmp_path):
    """Truncate, truncate again, delete, delete again: a pairs shard, a mesh, a cloud. Each
    run re-executes exactly the tasks that wrote the damaged files — one label, one ingest,
    one render — and leaves the tables equal to the clean run's, with verify clean."""
    from flows.pipeline import run_dataset

    root = tmp_path / "wh"
    shutil.copytree(clean[0], root)
    wh = Warehouse(root)
    objects = sorted(p.stem for p in wh.meshes_dir.glob("*.ply"))
    pairs = wh.shard_path("pairs", objects[0])
    mesh = wh.mesh_path(objects[1])
    cloud = next((root / "clouds").glob(f"{objects[0]}-*.npz"))
    for damage in (_truncate, _truncate, Path.unlink, Path.unlink):
        for path in (pairs, mesh, cloud):
            damage(path)
        problems = verify(wh, full=False)
        assert {d.path for d in problems.damage} >= {
            wh.relative(p) for p in (pairs, mesh, cloud)
        }, problems.lines()
        summary = run_dataset(root, CONFIG, preset="tiny")
        assert summary["n_failed"] == 0, summary["failures"]
        assert _executed(summary) == ["ingest", "label", "render"], summary["task_states"]
        assert summary["n_repaired"] == 3
        report = verify(wh)
        assert report.ok, report.lines()
        assert _tables(root) == clean[1]
    # ... and once intact, a run is all cache hits again.
    assert run_dataset(root, CONFIG, preset="tiny")["n_executed"] == 0


def test_one_damaged_shard_leaves_every_other_query_working(clean, tmp_path):
    """Without a compacted layer (a warehouse never compacted) the views read the shards: the
    damaged one is left out and named. (With one, see the next test.)"""
    root = tmp_path / "wh"
    shutil.copytree(clean[0], root, ignore=shutil.ignore_patterns("compacted"))
    wh = Warehouse(root)
    victim = next(p for p in (root / "tables" / "pairs").glob("shard=*") if "_empty" not in p.name)
    _truncate(victim / "data.parquet")
    skipped: list[str] = []
    con = wh.connect(on_damage=skipped.append)
    assert con.sql("select count(*) from objects").fetchall()[0][0] == 2
    assert con.sql("select count(*) from grasps").fetchall()[0][0] == len(clean[1]["grasps"])
    assert 0 < con.sql("select count(*) from pairs").fetchall()[0][0] < len(clean[1]["pairs"])
    assert len(skipped) == 1 and "tables/pairs/" in skipped[0]
    report = verify(wh)
    object_id = victim.name.removeprefix("shard=")
    assert [d.owner for d in report.damage] == [object_id]
    lines = report.lines()
    assert lines[0].startswith(f"object {object_id} (") and "the manifest recorded" in lines[0]
    assert lines[-1] == f"repair: da2 dataset --warehouse {wh.root} --repair"  # the last run's
    # A deleted shard no longer lowers the counts silently: verify names it.
    (victim / "data.parquet").unlink()
    assert any(d.problem == "missing" for d in verify(wh, full=False).damage)


def test_damage_after_compaction_keeps_queries_and_the_next_run_repairs_it(clean, tmp_path):
    """A compacted shard truncated in place: the views serve its compacted rows (the table
    folder is untouched, so they do not look at the file), verify names it, and the next run
    re-executes its one task, compacts again and reads compacted files only."""
    from da2_tasks.store.files import current_version
    from flows.pipeline import run_dataset

    root = tmp_path / "wh"
    shutil.copytree(clean[0], root)
    wh = Warehouse(root)
    before = current_version(root)
    assert before is not None
    victim = next(p for p in (root / "tables" / "pairs").glob("shard=*") if "_empty" not in p.name)
    _truncate(victim / "data.parquet")
    named: list[str] = []
    con = wh.connect(on_damage=named.append)
    assert con.sql("select count(*) from pairs").fetchall()[0][0] == len(clean[1]["pairs"])
    assert con.sql("select count(*) from pair_scores").fetchall()[0][0] == len(clean[1]["pairs"])
    problems = verify(wh, full=False)
    assert [d.path for d in problems.damage] == [wh.relative(victim / "data.parquet")]
    summary = run_dataset(root, CONFIG, preset="tiny")
    assert summary["n_failed"] == 0 and summary["n_repaired"] == 1, summary["task_states"]
    assert "label" in _executed(summary)
    assert verify(wh).ok
    assert _tables(root) == clean[1]
    after = current_version(root)
    assert after != before
    views = wh.connect().sql("select sql from duckdb_views() where view_name = 'pairs'")
    assert "/tables/" not in views.fetchall()[0][0]  # the repaired shard is compacted


def test_da2_compact_over_a_damaged_shard_compacts_the_rest_and_a_run_repairs_it(
    clean, tmp_path, capsys
):
    """The way a user hits it: after a run, one object's pairs shard is overwritten with
    garbage; `da2 compact` exits 0, names it in one line and publishes a version holding the
    other object's pairs (re-packed) and the damaged shard's rows as compacted before (what
    the views serve); the next run repairs the shard and compacts it again."""
    import pyarrow.parquet as pq

    from da2_tasks.store.files import SHARD_COLUMN, current_version, load_manifest, scan_shards
    from flows.cli import main
    from flows.pipeline import run_dataset

    root = tmp_path / "wh"
    shutil.copytree(clean[0], root)
    wh = Warehouse(root)
    before = current_version(root)
    keys = sorted(k for k in scan_shards(root, "pairs") if k != "_empty")
    victim, other = wh.shard_path("pairs", keys[0]), keys[1]
    victim.write_bytes(b"garbage, not parquet")

    def compacted_pairs() -> dict[str, int]:
        manifest = load_manifest(root)
        parts = manifest["tables"]["pairs"]["parts"]
        column = [
            k
            for p in parts
            for k in pq.read_table(root / "compacted" / manifest["version"] / p["file"])
            .column(SHARD_COLUMN)
            .to_pylist()
        ]
        return {k: column.count(k) for k in set(column)}

    counts = compacted_pairs()
    capsys.readouterr()
    assert main(["compact", "--warehouse", str(root)]) == 0
    out, err = capsys.readouterr()
    assert current_version(root) != before and "1 damaged shards not read" in out
    assert len(err.splitlines()) == 1 and f"shard={keys[0]}/" in err, err
    assert "not a readable Parquet file" in err and "compacted rows kept" in err
    assert compacted_pairs() == counts  # the other object's rows re-packed, the victim's kept
    assert other in counts
    con = wh.connect()
    assert con.sql("select count(*) from pairs").fetchall()[0][0] == len(clean[1]["pairs"])

    summary = run_dataset(root, CONFIG, preset="tiny")  # the start-of-run check finds it
    assert summary["n_failed"] == 0 and summary["n_repaired"] == 1, summary["task_states"]
    assert verify(wh).ok and _tables(root) == clean[1]
    capsys.readouterr()
    assert main(["compact", "--warehouse", str(root)]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "damaged" not in out  # repaired and compacted: nothing to name
    assert compacted_pairs() == counts


def test_a_stage_command_records_what_it_wrote(clean, tmp_path, capsys):
    """`da2 physics` with another payload rewrites every pair_physics shard: they are recorded
    in the manifest (verify stays clean, the next run repairs nothing), compacted, and
    da2.duckdb shows them."""
    import duckdb

    from da2_tasks.store.files import current_version
    from flows.cli import main
    from flows.pipeline import run_dataset

    root = tmp_path / "wh"
    shutil.copytree(clean[0], root)
    wh = Warehouse(root)
    before = current_version(root)
    held = "select count(*) filter (where payload_ok) from pair_physics"
    assert main(["physics", "--warehouse", str(root), "--preset", "tiny",
                 "--payload-kg", "0.5"]) == 0  # fmt: skip
    assert "compacted version" in capsys.readouterr().out
    assert current_version(root) != before
    report = verify(wh)
    assert report.ok, report.lines()
    light = wh.connect().sql(held).fetchall()[0][0]
    file_con = duckdb.connect(str(wh.duckdb_path), read_only=True)
    file_con.execute("SET file_search_path = ?", [str(root)])
    assert file_con.sql(held).fetchall()[0][0] == light
    file_con.close()
    summary = run_dataset(root, CONFIG, preset="tiny")  # back to the run's own payload
    assert summary["n_repaired"] == 0, summary["task_states"]
    assert wh.connect().sql(held).fetchall()[0][0] < light


def test_a_moved_warehouse_stays_cached(clean, tmp_path):
    """No absolute path in keys, task results or da2.duckdb: copied elsewhere, every task is
    a cache hit and the DuckDB file reads the copy."""
    import duckdb

    from flows.pipeline import run_dataset

    moved = tmp_path / "elsewhere" / "copy"
    shutil.copytree(clean[0], moved)
    summary = run_dataset(moved, CONFIG, preset="tiny")
    assert summary["n_executed"] == 0 and summary["n_tasks"] == 12, summary["task_states"]
    assert str(clean[0]).encode() not in (moved / "da2.duckdb").read_bytes()
    con = duckdb.connect(str(moved / "da2.duckdb"), read_only=True)
    con.execute("SET file_search_path = ?", [str(moved)])
    assert con.sql("select count(*) from objects").fetchall()[0][0] == 2
    con.close()
    assert verify(Warehouse(moved)).ok


def test_an_export_of_this_warehouse_is_recognised(clean):
    """The import check: a file whose bytes are one of our sources or normalised meshes."""
    from da2_tasks.store.files import file_sha256

    wh = Warehouse(clean[0])
    mesh = sorted(wh.meshes_dir.glob("*.ply"))[0]
    found = existing_objects(wh, [file_sha256(mesh), "0" * 64])
    assert found == {file_sha256(mesh): mesh.stem}
