"""Warehouse: explicit schemas, atomic shards, DuckDB views (in memory and in da2.duckdb)."""

from __future__ import annotations

import os
import subprocess

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from da2_tasks.store.files import SchemaError, atomic_write_table
from da2_tasks.store.warehouse import Warehouse
from schemas import PARTITION_KEY, SCHEMAS, describe
from tests.helpers import object_row


def test_every_field_is_documented():
    for table in SCHEMAS:
        assert table in PARTITION_KEY
        for name, _type, doc in describe(table):
            assert len(doc) > 5, f"{table}.{name} has no doc"
    pose = SCHEMAS["grasps"].field("pose")
    assert str(pose.type) == "fixed_size_list<item: double>[16]" and not pose.nullable


def test_empty_warehouse_has_every_view(tmp_path):
    con = Warehouse(tmp_path).init().connect()
    for table in SCHEMAS:
        assert con.sql(f"select count(*) from {table}").fetchall()[0][0] == 0
        columns = [row[0] for row in con.sql(f"describe {table}").fetchall()]
        assert columns == SCHEMAS[table].names, table


def test_init_refreshes_a_zero_row_shard_of_an_older_schema(tmp_path):
    """A warehouse made before a column was added (its zero-row shard lacks it) still opens."""
    wh = Warehouse(tmp_path).init()
    path = wh.shard_path("selection_checks", "_empty")
    older = SCHEMAS["selection_checks"].empty_table().drop_columns(["far_unseen"])
    atomic_write_table(older, path)
    untouched = wh.shard_path("objects", "_empty").stat().st_mtime_ns
    columns = [row[0] for row in wh.init().connect().sql("describe selection_checks").fetchall()]
    assert columns == SCHEMAS["selection_checks"].names
    assert wh.shard_path("objects", "_empty").stat().st_mtime_ns == untouched  # current: kept


def test_views_read_shards_of_an_older_schema_before_and_after_init(tmp_path):
    """A data shard written before a nullable column existed reads with that column null, and
    a warehouse whose zero-row shard is older (no stage ran since) still opens read-only: the
    stale zero-row shard is left out of the view, which keeps the current columns."""
    wh = Warehouse(tmp_path).init()
    older = SCHEMAS["train_epochs"].empty_table().drop_columns(["success_ap"])
    atomic_write_table(older, wh.shard_path("train_epochs", "_empty"))  # before any init
    columns = [row[0] for row in wh.connect().sql("describe train_epochs").fetchall()]
    assert columns == SCHEMAS["train_epochs"].names
    wh.init()
    row = {f.name: 1.0 for f in older.schema if pa.types.is_floating(f.type)}
    row |= {"model_id": "m", "epoch": 1, "split": "val", "n_pairs": 3}
    atomic_write_table(
        pa.Table.from_pylist([row], schema=older.schema), wh.shard_path("train_epochs", "m")
    )
    found = wh.connect().sql("select model_id, success_ap, loss from train_epochs").fetchall()
    assert found == [("m", None, 1.0)]


def test_a_warehouse_written_before_a_column_existed_opens_read_only(tmp_path):
    """Compacted parts and a data shard both written before a nullable column existed, and a
    zero-row shard as old (nothing has run since the upgrade): the read-only views still give
    every current column, null where the files lack it — `da2 stats` on last month's
    warehouse (it failed with a Binder error when grasps gained its gripper column)."""
    from da2_tasks.store import compact

    wh = Warehouse(tmp_path).init()
    older = SCHEMAS["train_epochs"].empty_table().drop_columns(["success_ap"])

    def epoch(model_id: str) -> pa.Table:
        row = {f.name: 1.0 for f in older.schema if pa.types.is_floating(f.type)}
        row |= {"model_id": model_id, "epoch": 1, "split": "val", "n_pairs": 3}
        return pa.Table.from_pylist([row], schema=older.schema)

    atomic_write_table(epoch("a"), wh.shard_path("train_epochs", "a"))
    compact.compact(wh.root)
    for part in (wh.root / "compacted").glob("*/train_epochs/*.parquet"):  # compacted back then
        pq.write_table(pq.read_table(part).drop_columns(["success_ap"]), part)
    atomic_write_table(epoch("b"), wh.shard_path("train_epochs", "b"))  # since the compaction
    atomic_write_table(older, wh.shard_path("train_epochs", "_empty"))
    con = Warehouse(tmp_path).connect()
    found = con.sql("select model_id, success_ap, loss from train_epochs order by 1").fetchall()
    assert found == [("a", None, 1.0), ("b", None, 1.0)]
    assert [r[0] for r in con.sql("describe train_epochs").fetchall()] == SCHEMAS[
        "train_epochs"
    ].names


def test_written_shards_are_visible_through_views_and_the_duckdb_file(tmp_path):
    wh = Warehouse(tmp_path).init()
    wh.write("objects", "aaaa", object_row("aaaa"))
    wh.write("objects", "bbbb", object_row("bbbb", "chair"))
    con = wh.connect()
    rows = con.sql("select category, count(*) from objects group by 1 order by 1").fetchall()
    assert rows == [("chair", 1), ("stool4", 1)]
    path = wh.write_duckdb_file()
    # The file names no absolute path: it reads the warehouse it sits in, wherever that is.
    moved = tmp_path.parent / (tmp_path.name + "-moved")
    tmp_path.rename(moved)
    file_con = duckdb.connect(str(moved / path.name), read_only=True)
    file_con.execute("SET file_search_path = ?", [str(moved)])
    assert file_con.sql("select count(*) from objects").fetchall()[0][0] == 2
    file_con.close()
    assert str(tmp_path).encode() not in (moved / path.name).read_bytes()


def test_rows_that_break_the_schema_are_refused(tmp_path):
    wh = Warehouse(tmp_path).init()
    row = object_row("cccc")
    row["extents_m"] = [[0.1, 0.2]]  # 2 values for a fixed 3-list
    with pytest.raises(SchemaError, match="objects"):
        wh.write("objects", "cccc", row)
    missing = object_row("dddd")
    del missing["category"]
    with pytest.raises(SchemaError, match="missing columns"):
        wh.write("objects", "dddd", missing)
    assert not wh.shard_path("objects", "cccc").exists()


def test_atomic_write_leaves_the_old_shard_when_interrupted(tmp_path, monkeypatch):
    wh = Warehouse(tmp_path).init()
    path = wh.write("objects", "eeee", object_row("eeee"))
    before = path.read_bytes()

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(pq, "write_table", crash)
    with pytest.raises(KeyboardInterrupt):
        wh.write("objects", "eeee", object_row("eeee", "chair"))
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == ["data.parquet"]  # no temp file left


def test_atomic_write_replaces_in_one_step(tmp_path):
    target = tmp_path / "t" / "data.parquet"
    atomic_write_table(SCHEMAS["runs"].empty_table(), target)
    inode_before = os.stat(target).st_ino
    atomic_write_table(SCHEMAS["runs"].empty_table(), target)
    assert os.stat(target).st_ino != inode_before  # a new file moved into place, not rewritten


def test_shards_get_ordinary_file_permissions(tmp_path):
    """Atomic writes go through mkstemp (0600); the final file must be readable by others."""
    path = Warehouse(tmp_path).init().write("objects", "ffff", object_row("ffff"))
    mask = os.umask(0)
    os.umask(mask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~mask


def test_abandoned_temp_files_are_removed_and_live_ones_kept(tmp_path):
    from da2_tasks.store.files import remove_abandoned_temp_files

    folder = tmp_path / "tables" / "grasps" / "shard=x"
    folder.mkdir(parents=True)
    dead = _dead_pid()
    abandoned = folder / f".{dead}-abc.parquet.tmp"
    live = folder / f".{os.getpid()}-def.parquet.tmp"
    abandoned.write_bytes(b"partial")
    live.write_bytes(b"in progress")
    assert remove_abandoned_temp_files(tmp_path) == [abandoned]
    assert not abandoned.exists() and live.exists()


def _dead_pid() -> int:
    process = subprocess.Popen(["true"])
    process.wait()
    return process.pid


def test_concurrent_duckdb_file_writers_never_collide(tmp_path):
    """Two writers of da2.duckdb at once (today: two runs finishing together) each use their
    own temporary name; the last rename wins and the file is whole."""
    from concurrent.futures import ThreadPoolExecutor

    wh = Warehouse(tmp_path).init()
    wh.write("objects", "aaaa", object_row("aaaa"))
    with ThreadPoolExecutor(4) as pool:
        paths = list(pool.map(lambda _: wh.write_duckdb_file(), range(8)))
    assert set(paths) == {wh.duckdb_path}
    assert not list(tmp_path.glob("*.tmp*"))
    con = duckdb.connect(str(wh.duckdb_path), read_only=True)
    con.execute("SET file_search_path = ?", [str(tmp_path)])
    assert con.sql("select count(*) from objects").fetchall()[0][0] == 1
    con.close()


def test_the_lock_names_its_holder_and_refuses_a_second_taker(tmp_path):
    import os
    import socket

    from da2_tasks.store.warehouse import WarehouseLocked, lock_holder, warehouse_lock

    messages = []
    with warehouse_lock(tmp_path):
        assert lock_holder(tmp_path).startswith(f"pid {os.getpid()} on {socket.gethostname()}")
        with (
            pytest.raises(WarehouseLocked, match=f"in use by pid {os.getpid()}"),
            warehouse_lock(tmp_path, wait_s=0.3, on_wait=messages.append),
        ):
            pass
    assert len(messages) == 1 and "waiting for it to finish" in messages[0]
    with warehouse_lock(tmp_path, wait_s=0):  # free again
        pass


def test_connect_writes_nothing(tmp_path):
    wh = Warehouse(tmp_path / "wh").init()
    wh.write("objects", "aaaa", object_row("aaaa"))
    before = sorted((tmp_path / "wh").rglob("*"))
    con = wh.connect()
    assert con.sql("select count(*) from objects").fetchall()[0][0] == 1
    assert con.sql("select count(*) from imported_qualities").fetchall()[0][0] == 0
    con.close()
    assert sorted((tmp_path / "wh").rglob("*")) == before
    assert Warehouse(tmp_path / "none").connect().sql("select count(*) from runs").fetchall()
    assert not (tmp_path / "none").exists()
