"""The compacted query layer: the views show exactly the per-shard rows, before and after
incremental compactions, and a failed compaction leaves the previous version current."""

from __future__ import annotations

import json
import shutil

import duckdb
import pyarrow.parquet as pq
import pytest

from da2_tasks.store import compact
from da2_tasks.store.files import (
    SHARD_COLUMN,
    compacted_dir,
    current_version,
    load_manifest,
    load_table_shards,
    note_write,
    scan_shards,
)
from da2_tasks.store.query_cache import QUERY_CACHE, cached_query
from da2_tasks.store.versions import (
    dataset_version_ids,
    record_dataset_version,
    version_filter_views,
)
from da2_tasks.store.views import MATERIALISED, MATERIALISED_VIEWS, create_views
from da2_tasks.store.warehouse import Warehouse
from schemas import SCHEMAS
from tests.helpers import normal, per_shard_connection, sorted_rows


@pytest.fixture
def wh(tiny_warehouse, tmp_path) -> Warehouse:
    shutil.copytree(tiny_warehouse, tmp_path / "wh", ignore=shutil.ignore_patterns("compacted"))
    shutil.rmtree(tmp_path / "wh" / "tables" / "dataset_versions")  # the dataset run's own
    return Warehouse(tmp_path / "wh").init()


def _con(root, per_shard: bool):
    """The reference views over every shard (``per_shard``), or the compacted views."""
    if per_shard:
        return per_shard_connection(root)
    con = duckdb.connect()
    con.execute("SET VARIABLE da2_root = ?", [str(root)])
    con.execute("CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')")
    create_views(con, root)
    return con


def assert_same_as_shards(root):
    """Every table and every materialised view: the same rows and types as computed from the
    shards (a materialised view is served from its files only while its tables are current)."""
    reference, compacted = _con(root, True), _con(root, False)
    for table in (*SCHEMAS, *MATERIALISED):
        assert sorted_rows(compacted, table) == sorted_rows(reference, table), table
        assert compacted.sql(f"describe {table}").fetchall() == (
            reference.sql(f"describe {table}").fetchall()
        ), table


def test_views_equal_per_shard_views_through_changes(wh):
    assert_same_as_shards(wh.root)  # never compacted: shards only
    report = compact.compact(wh.root)
    assert report.rows["pairs"] > 0 and report.shards_read > 0
    assert_same_as_shards(wh.root)
    con = _con(wh.root, False)
    files = con.sql("select count(*) from duckdb_views() where sql like '%/tables/pairs/%'")
    assert files.fetchall()[0][0] == 0  # the pairs view reads compacted files only

    # Change one object's pairs, remove another's, add a new shard: the views follow at once.
    ids = sorted(r[0] for r in con.sql("select distinct object_id from pairs").fetchall())
    changed, removed = ids[0], ids[1]
    rows = wh.read("pairs", changed).slice(0, 5)
    wh.write("pairs", changed, rows)
    shutil.rmtree(wh.shard_path("pairs", removed).parent)
    wh.write("pairs", "feedfacefeedface", wh.read("pairs", ids[2]).slice(0, 3))
    assert_same_as_shards(wh.root)

    # The next compaction reads only the two new files and rebuilds only pairs.
    report = compact.compact(wh.root)
    assert report.shards_read == 2
    assert report.tables_rebuilt == ("pairs",)
    assert_same_as_shards(wh.root)
    again = compact.compact(wh.root)
    assert again.shards_read == 0 and again.tables_rebuilt == () and again.parts_written == 0
    assert_same_as_shards(wh.root)


def _reads_materialised(root, name: str = "pair_scores") -> bool:
    con = _con(root, False)
    sql = con.sql("select sql from duckdb_views() where view_name = ?", params=[name]).fetchall()
    return "/compacted/" in sql[0][0]


def test_materialised_views_dependencies():
    """Each materialised view names every table it reads, through the views it reads (a
    stale set would serve old rows): pair_scores depends on splits (the reference objects)
    and runs (the score settings), the reach counts on the scene tables."""
    deps = MATERIALISED
    assert set(deps["pair_scores"]) == {"pairs", "objects", "runs", "splits"}
    assert set(deps["object_grasp_counts"]) == {"grasps"}
    assert {"scene_reach", "scene_pairs", "pairs", "objects"} <= set(deps["reach_counts"])
    assert {"predictions", "pairs", "splits"} <= set(deps["prediction_rankings"])
    assert list(deps) == list(MATERIALISED_VIEWS)


def test_folder_mtimes_hook_and_materialised_scores(wh):
    """With writers bumping their table's folder (note_write), an untouched table costs one
    stat; a shard rewritten in place is still seen; pair_scores reads its materialised files
    only while pairs, objects and runs are unchanged."""
    note_write(wh.root, "pairs")  # the first hooked write creates the marker
    compact.compact(wh.root)
    assert_same_as_shards(wh.root)
    assert _reads_materialised(wh.root)
    key = sorted(k for k in scan_shards(wh.root, "pairs") if k != "_empty")[0]
    wh.write("pairs", key, wh.read("pairs", key).slice(0, 7))  # rewritten in place
    assert not _reads_materialised(wh.root)
    assert not _reads_materialised(wh.root, "pair_measure_stats")  # every view on pairs
    assert _reads_materialised(wh.root, "object_grasp_counts")  # grasps did not change
    assert_same_as_shards(wh.root)
    report = compact.compact(wh.root)
    assert report.tables_rebuilt == ("pairs",) and report.shards_read == 1
    assert all(_reads_materialised(wh.root, name) for name in MATERIALISED)
    assert_same_as_shards(wh.root)
    # A new splits shard changes the reference objects: the scores are computed again.
    wh.write("splits", "other", wh.read("splits", "default"))
    note_write(wh.root, "splits")
    assert not _reads_materialised(wh.root) and _reads_materialised(wh.root, "pair_gamma")
    assert_same_as_shards(wh.root)


# Parameters for every committed query over the tiny warehouse (the first object, split...).
def _query_params(con) -> dict:
    first = con.sql(
        "select object_id, count(*), min(omega), max(omega), min(msv), max(msv) from pairs "
        "group by object_id order by 1"
    )
    object_id, n_pairs, omega_min, omega_max, msv_min, msv_max = first.fetchall()[0]
    return {
        "bins": 7, "k": 3, "object_id": object_id, "paper_medium": 0.8, "paper_good": 0.9,
        "model_id": "m", "split": "test", "setup": "ur5e_pair", "usable_only": True,
        "n": n_pairs, "scene_ids": ["x"], "omega_min": omega_min, "omega_max": omega_max,
        "msv_min": msv_min, "msv_max": msv_max, "tol": 1e-9, "n_boot": 50, "seed": 0,
    }  # fmt: skip


def test_committed_queries_equal_over_materialised_views(wh):
    """Every committed query answers the same from the materialised views as from the shards,
    with the parameters given (the statistics are computed once per compacted version)."""
    from da2_tasks.store.queries import query_names, query_parameters, query_text

    compact.compact(wh.root)
    assert all(_reads_materialised(wh.root, name) for name in MATERIALISED)
    reference, compacted = _con(wh.root, True), _con(wh.root, False)
    values = _query_params(reference)
    for name in query_names():
        sql = query_text(name)
        params = {p: values[p] for p in query_parameters(sql)}
        want = reference.sql(sql, params=params) if params else reference.sql(sql)
        got = compacted.sql(sql, params=params) if params else compacted.sql(sql)
        assert got.types == want.types and got.columns == want.columns, name
        assert normal(got.fetchall()) == normal(want.fetchall()), name


def test_failed_compaction_keeps_previous_version(wh):
    import pyarrow as pa

    first = compact.compact(wh.root)
    before = sorted_rows(_con(wh.root, False), "grasps")
    victim = sorted(wh.tables_dir.joinpath("grasps").glob("shard=[0-9a-f]*"))[0]
    # rows that do not fit the schema (a required column missing): the compaction fails
    pq.write_table(pa.table({"object_id": ["x"]}), victim / "data.parquet")
    with pytest.raises(ValueError, match="column 'grasp_id' missing"):  # SchemaError
        compact.compact(wh.root)
    assert current_version(wh.root) == first.version
    versions = [p.name for p in (wh.root / "compacted").iterdir() if p.is_dir()]
    assert versions == [first.version]  # the half-built version was removed
    pointer = json.loads((wh.root / "compacted" / "CURRENT").read_text())
    assert pointer == {"version": first.version}
    manifest = load_manifest(wh.root)
    assert manifest["version"] == first.version
    for part in manifest["tables"]["grasps"]["parts"]:
        assert pq.read_metadata(wh.root / "compacted" / first.version / part["file"]).num_rows
    assert len(before) == manifest["tables"]["grasps"]["parts"][0]["rows"]


def _compacted_rows(root, table: str) -> dict[str, int]:
    """Rows per shard in the current compacted version's parts of ``table``."""
    manifest = load_manifest(root)
    files = [
        root / "compacted" / manifest["version"] / p["file"]
        for p in manifest["tables"][table]["parts"]
    ]
    column = (
        pq.read_table(files[0]).column(SHARD_COLUMN).to_pylist()
        if len(files) == 1
        else [k for f in files for k in pq.read_table(f).column(SHARD_COLUMN).to_pylist()]
    )
    return {k: column.count(k) for k in set(column)}


def test_a_damaged_changed_shard_does_not_fail_the_compaction(wh):
    """Three grasps shards change after a compaction: one rewritten (intact), one compacted
    shard overwritten with garbage, one new shard truncated. The compaction names the two
    damaged ones (kept as compacted / left out: what the views serve), compacts the rest, and
    the views answer as before it; once the files are repaired, the next compaction reads them."""
    compact.compact(wh.root)
    ids = sorted(k for k in scan_shards(wh.root, "grasps") if k != "_empty")
    garbage, rewritten, new = ids[0], ids[1], "feedfacefeedface"
    original = wh.read("grasps", garbage)
    wh.write("grasps", rewritten, wh.read("grasps", rewritten).slice(0, 2))
    wh.shard_path("grasps", garbage).write_bytes(b"not parquet")
    path = wh.write("grasps", new, wh.read("grasps", ids[2]).slice(0, 3))
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    served: list[str] = []
    before = sorted_rows(wh.connect(on_damage=served.append), "grasps")

    named: list[str] = []
    report = compact.compact(wh.root, on_damage=named.append)
    assert current_version(wh.root) == report.version
    assert report.damaged == tuple(named) and len(named) == 2, named
    assert "2 damaged shards not read" in report.line()
    line = {key: next(n for n in named if f"shard={key}/" in n) for key in (garbage, new)}
    assert "not a readable Parquet file" in line[garbage] and "compacted rows kept" in line[garbage]
    assert "not a readable Parquet file" in line[new] and "left out" in line[new]
    counts = _compacted_rows(wh.root, "grasps")
    assert counts[rewritten] == 2 and counts[garbage] == original.num_rows and new not in counts
    assert set(ids) <= set(counts)  # every other object's rows are in the new version
    assert len(served) == 2  # the views named both before the compaction
    again: list[str] = []
    assert sorted_rows(wh.connect(on_damage=again.append), "grasps") == before  # readers agree
    assert again == []  # the folder is as compacted: the fast path does not look (verify does)
    wh.write("grasps", ids[3], wh.read("grasps", ids[3]))  # touched: the views look, and name
    assert sorted_rows(wh.connect(on_damage=again.append), "grasps") == before and len(again) == 2

    # Repaired (a run rewrites them): still changed since the version, so the next one reads them.
    wh.write("grasps", garbage, original)
    wh.write("grasps", new, wh.read("grasps", ids[2]).slice(0, 3))
    named.clear()
    report = compact.compact(wh.root, on_damage=named.append)
    assert named == [] and report.damaged == ()
    counts = _compacted_rows(wh.root, "grasps")
    assert counts[garbage] == original.num_rows and counts[new] == 3
    assert_same_as_shards(wh.root)


def test_a_compacted_shard_deleted_from_its_folder_keeps_itssorted_rows(wh):
    """A file gone from its shard folder is damage, not a removal: the compaction keeps its
    compacted rows (as the views serve them) and names it; a removed folder drops its rows."""
    import shutil as sh

    compact.compact(wh.root)
    ids = sorted(k for k in scan_shards(wh.root, "pairs") if k != "_empty")
    n = wh.read("pairs", ids[0]).num_rows
    wh.shard_path("pairs", ids[0]).unlink()
    sh.rmtree(wh.shard_path("pairs", ids[1]).parent)
    named: list[str] = []
    compact.compact(wh.root, on_damage=named.append)
    assert len(named) == 1 and f"shard={ids[0]}/" in named[0] and "missing" in named[0], named
    counts = _compacted_rows(wh.root, "pairs")
    assert counts[ids[0]] == n and ids[1] not in counts
    con = wh.connect()
    assert con.sql(f"select count(*) from pairs where object_id = '{ids[0]}'").fetchall()[0][0] == n


def test_parts_split_at_shard_boundaries(wh):
    from da2_tasks.config import CompactionConfig

    config = CompactionConfig(part_rows=700, row_group_rows=128)
    compact.compact(wh.root, config)
    manifest = load_manifest(wh.root)
    parts = load_table_shards(wh.root, manifest, "pairs")["parts"]
    assert len(parts) > 1
    seen = [k for p in parts for k in p["keys"]]
    assert len(seen) == len(set(seen))  # each shard's rows in one part
    for part in parts:
        keys = pq.read_table(wh.root / "compacted" / manifest["version"] / part["file"])
        column = keys.column(SHARD_COLUMN).to_pylist()
        assert column == sorted(column)  # sorted by shard key
    assert_same_as_shards(wh.root)
    # Old versions beyond keep_versions are removed.
    for _ in range(3):
        wh.write("runs", "extra", wh.read("runs", sorted(scan_shards(wh.root, "runs"))[0]))
        compact.compact(wh.root, config)
    assert len([p for p in (wh.root / "compacted").iterdir() if p.is_dir()]) == 2


def test_dataset_versions_filter(wh):
    con = _con(wh.root, False)
    ids = sorted(r[0] for r in con.sql("select object_id from objects").fetchall())
    record_dataset_version(wh.root, "run-a", ids)
    record_dataset_version(wh.root, "run-b", ids[:-2])  # two sources removed since
    con = _con(wh.root, False)
    assert dataset_version_ids(con) == ["run-a", "run-b"]
    version_filter_views(con, wh.root, "run-b")
    assert con.sql("select count(*) from objects").fetchall()[0][0] == len(ids) - 2
    dropped = set(ids[-2:])
    left = {r[0] for r in con.sql("select distinct object_id from pairs").fetchall()}
    assert left and not (left & dropped)
    assert con.sql("select count(*) from pair_scores").fetchall()[0][0] > 0  # derived views follow
    version_filter_views(con, wh.root, "run-a")
    assert con.sql("select count(*) from objects").fetchall()[0][0] == len(ids)  # history kept
    with pytest.raises(ValueError, match="no dataset version for run 'nope'"):
        version_filter_views(con, wh.root, "nope")


def test_cli_compact_and_versions(wh, capsys):
    from flows.cli import main

    ids = sorted(k for k in scan_shards(wh.root, "objects") if k != "_empty")
    record_dataset_version(wh.root, "run-x", ids)
    assert main(["compact", "--warehouse", str(wh.root)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("da2 compact: compacted version ") and "shards read" in out
    assert current_version(wh.root) is not None
    assert main(["versions", "--warehouse", str(wh.root)]) == 0
    assert "run-x" in capsys.readouterr().out
    assert main(["compact", "--warehouse", str(wh.root / "nowhere")]) == 2


def test_cached_query_results_follow_the_version(wh):
    """A committed query's result is stored per compacted version and reused only while no
    shard is newer than that version; after a change it is computed from the views again."""
    from da2_tasks.store.queries import query_text

    sql = query_text("dataset_counts")
    calls = []

    def run(con):
        def inner():
            calls.append(1)
            return con.sql(sql).to_arrow_table()

        return inner

    assert cached_query(_con(wh.root, False), "dataset_counts", sql, {}, lambda: 1) == 1
    compact.compact(wh.root)
    con = _con(wh.root, False)
    first = cached_query(con, "dataset_counts", sql, {}, run(con))
    again = cached_query(_con(wh.root, False), "dataset_counts", sql, {}, run(con))
    assert first.equals(again) and len(calls) == 1  # the second came from the stored result
    key = sorted(k for k in scan_shards(wh.root, "pairs") if k != "_empty")[0]
    wh.write("pairs", key, wh.read("pairs", key).slice(0, 3))
    con = _con(wh.root, False)
    changed = cached_query(con, "dataset_counts", sql, {}, run(con))
    assert len(calls) == 2 and changed.column("n_pairs")[0].as_py() < (
        first.column("n_pairs")[0].as_py()
    )
    filtered = _con(wh.root, False)
    record_dataset_version(wh.root, "v1", ["nope"])
    filtered = _con(wh.root, False)
    version_filter_views(filtered, wh.root, "v1")
    assert cached_query(filtered, "dataset_counts", sql, {}, lambda: 2) == 2


def test_run_query_and_da2_sql_read_the_stored_result(wh, capsys):
    """run_query and ``da2 sql --query`` go through cached_query: after a compaction the first
    call stores its (small) result beside the version, the next reads it; a change to a shard
    makes the next call compute again; an answer above cache_max_rows is never stored."""
    from da2_tasks.store.queries import run_query
    from flows.cli import main

    compact.compact(wh.root)
    cache = compacted_dir(wh.root) / current_version(wh.root) / QUERY_CACHE
    first = run_query(wh.connect(), "dataset_counts")
    stored = sorted(cache.glob("dataset_counts-*.parquet"))
    assert len(stored) == 1 and pq.read_table(stored[0]).equals(first)
    assert run_query(wh.connect(), "dataset_counts").equals(first)
    assert main(["sql", "--query", "source_sets", "--warehouse", str(wh.root)]) == 0
    capsys.readouterr()
    assert len(list(cache.glob("source_sets-*.parquet"))) == 1
    bulk = run_query(wh.connect(), "export_objects")  # one row per object: above a cap of 1
    stored_bulk = cached_query(wh.connect(), "x", "select 1", {}, lambda: bulk, max_rows=0)
    assert stored_bulk.num_rows == bulk.num_rows > 0
    assert not list(cache.glob("x-*.parquet"))
    key = sorted(k for k in scan_shards(wh.root, "pairs") if k != "_empty")[0]
    wh.write("pairs", key, wh.read("pairs", key).slice(0, 3))
    changed = run_query(wh.connect(), "dataset_counts")
    assert changed.column("n_pairs")[0].as_py() < first.column("n_pairs")[0].as_py()


OBJECTS_WITH_PAIR_COUNT_BEFORE = """
WITH wanted AS (SELECT object_id FROM object_pair_counts WHERE n_pairs = $n)
SELECT p.object_id, list(p.omega ORDER BY p.omega) AS omega, list(p.msv ORDER BY p.msv) AS msv
FROM pairs p
SEMI JOIN wanted w USING (object_id)
GROUP BY p.object_id
ORDER BY p.object_id
"""  # objects_with_pair_count before it took the lists' ends: every object with $n pairs


def test_objects_with_pair_count_keeps_every_object_the_importer_would_match(wh):
    """The candidates (count, and the sorted lists' ends within tol) hold every object whose
    sorted ω and σ_m match within tol, with the same lists as the query without the ends; an
    end moved by more than tol leaves the object out, by less keeps it."""
    import numpy as np

    from da2_tasks.interop.da2_h5 import Da2Import, same_pairs_object
    from da2_tasks.store.queries import rows

    compact.compact(wh.root)
    con = wh.connect()
    tol = 1e-9
    everything = {
        n: con.sql(OBJECTS_WITH_PAIR_COUNT_BEFORE, params={"n": n}).to_arrow_table().to_pylist()
        for (n,) in con.sql("select distinct n_pairs from object_pair_counts").fetchall()
    }
    assert sum(len(v) for v in everything.values()) > 1
    for n, before in everything.items():
        for row in before:
            omega, msv = np.array(row["omega"]), np.array(row["msv"])
            ends = {"omega_min": omega[0], "omega_max": omega[-1]}
            ends |= {"msv_min": msv[0], "msv_max": msv[-1]}
            got = rows(con, "objects_with_pair_count", n=n, tol=tol, **ends)
            matching = [
                r
                for r in before
                if np.allclose(r["omega"], omega, rtol=0.0, atol=tol, equal_nan=True)
                and np.allclose(r["msv"], msv, rtol=0.0, atol=tol, equal_nan=True)
            ]
            assert row in got and all(r in got for r in matching)
            assert all(r in before for r in got)  # the same rows, fewer of them
            far = rows(con, "objects_with_pair_count", n=n, tol=tol, **(ends | {
                "msv_max": msv[-1] + 3 * tol}))  # fmt: skip
            assert row not in far
            near = rows(con, "objects_with_pair_count", n=n, tol=tol, **(ends | {
                "msv_max": msv[-1] + tol / 2}))  # fmt: skip
            assert row in near
            imported = Da2Import(
                object_id="x", source_sha256="x", exported_object_id=None,
                exported_source_sha256=None, mesh_ply=None, n_grasps=0, n_pairs=n,
                tables={"pairs": {"omega": omega[::-1].tolist(), "msv": msv.tolist()}},
            )  # fmt: skip
            assert same_pairs_object(con, imported, tol) == matching[0]["object_id"]


def test_da2_sql_prints_a_stored_answer_without_duckdb(wh, capsys):
    """After the run's end stores the answers (``warm_query_cache``, bulk ones too), ``da2 sql
    --query`` prints a stored one as it prints a computed one (its first rows, the row count,
    or all of it as CSV) without importing DuckDB; a shard written since makes it compute."""
    import io
    import subprocess
    import sys

    import pyarrow.csv as pacsv

    from da2_tasks.store.queries import query_text, stored_result
    from flows.cli import common, main
    from flows.finish import warm_query_cache

    compact.compact(wh.root)
    warmed = warm_query_cache(wh)
    assert {"learning_samples", "payload_measures", "measure_histograms"} <= set(warmed)
    con = _con(wh.root, False)
    for name, params in (("learning_samples", {}), ("measure_histograms", {"bins": 30})):
        want = con.sql(query_text(name), params=params).to_arrow_table()
        assert want.num_rows > 5
        path = stored_result(wh.root, name, **params)
        assert path is not None and pq.read_table(path).equals(want)
        argv = ["sql", "--query", name, "--warehouse", str(wh.root), "--max-rows", "5"]
        argv += [f"--param={k}={v}" for k, v in params.items()]
        assert main(argv) == 0
        assert capsys.readouterr().out == common.format_table(want, 5) + "\n"
        csv = io.BytesIO()
        pacsv.write_csv(want, csv)
        cli = [sys.executable, "-m", "flows.cli", *argv, "--csv"]
        done = subprocess.run(cli, capture_output=True)
        assert done.returncode == 0 and done.stdout == csv.getvalue()
    probe = (
        "import sys; from flows.cli import main; main(sys.argv[1:]); "
        "print('duckdb' in sys.modules, file=sys.stderr)"
    )
    argv = ["sql", "--query", "learning_samples", "--warehouse", str(wh.root)]
    done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr.strip().splitlines()[-1] == "False"
    key = sorted(k for k in scan_shards(wh.root, "pairs") if k != "_empty")[0]
    wh.write("pairs", key, wh.read("pairs", key).slice(0, 3))
    assert stored_result(wh.root, "learning_samples") is None
    done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr.strip().splitlines()[-1] == "True"
