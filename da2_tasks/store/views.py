"""The views of a connection: one per table over the compacted layer and the shards, then the
derived views of ``sql/views_*.sql`` (a materialised one read from its stored files).

``create_views`` (what ``Warehouse.connect``, ``da2 sql`` and ``da2.duckdb`` read) defines
each table's view as its compacted parts minus the rows of shards changed or removed since,
plus those shards' current files: exactly the rows of the per-shard views. Its cost: one
``stat`` per table whose folder is untouched since the compaction (every writer bumps the
folder's mtime, ``files.note_write``); for a touched table one ``stat`` per shard and the
footers of the changed shards only. Damage is handled as ``compact.py``'s docstring says.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from da2_tasks.store.files import (
    COMPACTED,
    DIR_MTIMES_MARKER,
    EMPTY_SHARD,
    SHARD_COLUMN,
    SHARD_FILE,
    SQL_DIR,
    CompactionError,
    check_identifier,
    load_manifest,
    load_table_shards,
    scan_shards,
    shard_file,
    shard_problem,
    table_dir_mtime,
)
from schemas import SCHEMAS

# The derived views (sql/views_*.sql) a compaction materialises, in the order they are built
# (a view built later reads the stored rows of those before it). The committed queries read
# these instead of scanning, joining and sorting millions of rows: dataset-wide maxima and
# quantiles, per-object and per-group aggregates, the joins the figures need.
MATERIALISED_VIEWS = (
    "score_normaliser",  # max σ_m of the reference pairs (1 row)
    "score_terciles",  # the balanced class thresholds (1 row)
    "pair_scores",  # every pair's scores and class (one row per pair)
    "object_pair_counts",  # per object: pairs, score sum/mean/max, pairs per class
    "object_grasp_counts",  # per object: grasps
    "object_pair_fingerprints",  # per object: pairs, min / max of ω and σ_m (imports' match)
    "pair_measures",  # the four dexterity measures of every pair (a narrow file)
    "pair_measure_stats",  # per dexterity measure: count, min, quantiles, max, mean
    "pair_gamma",  # every pair's Q_for with its grasp's friction cone γ (Fig. 3a)
    "gamma_q_for_stats",  # per γ: objects, pairs, mean and quartiles of Q_for
    "pair_payload",  # pair_scores joined with pair_physics (one row per pair)
    "payload_disagreement_ranked",  # the 1000 pairs each way whose label and payload disagree
    "payload_label_stats",  # per class: payload shares and quartiles
    "payload_tercile_stats",  # per ω-tercile: the same
    "payload_measure_auc",  # per measure: ROC AUC for payload_ok
    "lift_facts",  # every simulated lift with its pair's scores and payload
    "reach_counts",  # scene pairs per (setup, category, usable, reachable, class)
    "prediction_confusion",  # predictions per (model, split, true class, predicted class)
    "prediction_rankings",  # per (model, split, method, scene): ranking metrics
)
# Snappy, not zstd: the materialised files (and the stored query results, ``query_cache``) are
# read whole by the full-scan queries, and decoding zstd costs ~4× more CPU than the scan itself
# (20 M doubles: 0.3 s vs 1.2 s).
MATERIALISED_COMPRESSION = "snappy"


def _view_statements() -> dict[str, str]:
    """Each derived view's SQL (``CREATE OR REPLACE VIEW name AS ...``), comments removed."""
    views = {}
    for sql_file in sorted(SQL_DIR.glob("views_*.sql")):
        code = "\n".join(line.split("--", 1)[0] for line in sql_file.read_text().splitlines())
        for statement in code.split(";"):
            found = re.match(r"\s*CREATE OR REPLACE VIEW (\w+) AS", statement, re.IGNORECASE)
            if found:
                views[found.group(1)] = statement
    return views


def view_tables(name: str, views: dict[str, str] | None = None) -> tuple[str, ...]:
    """The tables a derived view reads, through the views it reads (every identifier of its
    SQL that names a table or a view; a name in a string only adds a dependency: safe)."""
    views = views if views is not None else _view_statements()
    seen, tables, todo = set(), set(), [name]
    while todo:
        view = todo.pop()
        if view in seen:
            continue
        seen.add(view)
        for word in set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", views[view])[5:]):
            if word in SCHEMAS:
                tables.add(word)
            elif word in views and word != view:
                todo.append(word)
    return tuple(sorted(tables))


# Each materialised view -> the tables it depends on: when none of those changed since the
# compaction, the view reads its stored rows; otherwise it is computed from the tables.
MATERIALISED: dict[str, tuple[str, ...]] = {
    name: view_tables(name, _view_statements()) for name in MATERIALISED_VIEWS
}


def views_hash() -> str:
    """The hash of the derived views' SQL: stored results computed with other SQL are stale."""
    digest = hashlib.sha256()
    for sql_file in sorted(SQL_DIR.glob("views_*.sql")):
        digest.update(sql_file.read_bytes())
    return digest.hexdigest()[:16]


def quote(text: str) -> str:
    """A SQL string literal."""
    return "'" + text.replace("'", "''") + "'"


def _path_expr(relative: str) -> str:
    """A path under the warehouse as SQL: the root from the ``da2_root()`` macro."""
    return "da2_root() || " + quote("/" + relative)


# DuckDB's name of each arrow type a column may have (the NULL a file without it reads as).
_DUCKDB_TYPES = {
    "bool": "BOOLEAN",
    "int8": "TINYINT",
    "int16": "SMALLINT",
    "int32": "INTEGER",
    "int64": "BIGINT",
    "float": "FLOAT",
    "double": "DOUBLE",
    "string": "VARCHAR",
    "large_string": "VARCHAR",
}


def _duckdb_type(kind: Any) -> str:
    import pyarrow as pa

    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        return _duckdb_type(kind.value_type) + "[]"
    if str(kind) not in _DUCKDB_TYPES:
        raise TypeError(f"no DuckDB type for arrow type {kind}")
    return _DUCKDB_TYPES[str(kind)]


def _column_list(table: str, present: set[str] | None = None) -> str:
    """The table's columns in the schema's order; a column not ``present`` in the files read
    (written before it existed; None: all are) reads as a typed NULL."""
    names = []
    for field in SCHEMAS[table]:
        name = '"' + field.name.replace('"', '""') + '"'
        if present is None or field.name in present:
            names.append(name)
        else:
            names.append(f"CAST(NULL AS {_duckdb_type(field.type)}) AS {name}")
    return ", ".join(names)


def _file_columns(paths: list[Path]) -> set[str] | None:
    """Every column name the Parquet files' footers hold; None when a footer does not read (a
    damaged file is the view's to find: ``create_views`` then falls back as it always has)."""
    import pyarrow.parquet as pq

    try:
        return {name for path in paths for name in pq.read_schema(path).names}
    except Exception:  # OSError, ArrowInvalid, a damaged footer's decode error
        return None


def _parts_select(root: Path, table: str, version: str, parts: list[dict], stale: list[str]) -> str:
    files = ", ".join(_path_expr(f"{COMPACTED}/{version}/{p['file']}") for p in parts)
    where = ""
    if stale:
        where = f" WHERE {SHARD_COLUMN} NOT IN ({', '.join(quote(k) for k in stale)})"
    # a version compacted before a column existed lacks it (one footer: parts share a schema)
    present = _file_columns([Path(root) / COMPACTED / version / parts[0]["file"]])
    return f"SELECT {_column_list(table, present)} FROM read_parquet([{files}]){where}"


def table_view_select(
    root: Path,
    table: str,
    manifest: dict[str, Any] | None,
    on_damage: Callable[[str], None] | None = None,
) -> tuple[str, bool]:
    """The SELECT of a table's view, and whether it reads the compacted files only.

    Compacted parts minus the rows of shards changed or removed since, plus the current files
    of shards not (or no longer) in the compaction; columns in the schema's order. With the
    writers' folder-mtime hook (``note_write``) an untouched table costs one ``stat``;
    otherwise every shard is ``stat``-ed (exact either way) and the changed ones' footers
    read: a damaged one is named through ``on_damage`` and left out, or, when the compacted
    version holds its rows, served from there (``compact.py``'s docstring).
    """
    entry = (manifest or {}).get("tables", {}).get(table)
    record: dict[str, Any]
    if manifest is None or entry is None:
        current, record, version = scan_shards(root, table), {"shards": {}, "parts": []}, ""
    else:
        version = manifest["version"]
        marker = (Path(root) / "tables" / DIR_MTIMES_MARKER).exists()
        untouched = entry["dir_mtime_ns"] is not None and (
            table_dir_mtime(root, table) == entry["dir_mtime_ns"]
        )
        if manifest.get("dir_mtimes") and marker and untouched and entry["parts"]:
            return _parts_select(root, table, version, entry["parts"], []), True
        try:
            record = load_table_shards(root, manifest, table)
        except CompactionError as error:  # the compacted version is damaged: the shards
            if on_damage is not None:
                on_damage(f"{error}; the {table} view reads its shards (run da2 compact)")
            return table_view_select(root, table, None, on_damage)
        current = scan_shards(root, table)
    compacted = {k: tuple(v) for k, v in record["shards"].items()}
    stale = sorted(k for k, v in compacted.items() if current.get(k) != v)
    fresh = sorted(k for k, v in current.items() if compacted.get(k) != v and k != EMPTY_SHARD)
    damaged = {}
    for key in fresh:
        problem = shard_problem(shard_file(root, table, key), None)
        if problem is not None:
            damaged[key] = problem
    for key in stale:
        if key not in current and shard_file(root, table, key).parent.is_dir():
            damaged[key] = "missing"  # deleted from its folder (a moved shard takes its folder)
    for key, problem in sorted(damaged.items()):
        if on_damage is None:
            continue
        where = f"tables/{table}/shard={key}/{SHARD_FILE}: {problem}; "
        if key in compacted:
            on_damage(where + f"the {table} view serves its rows as compacted")
        else:
            on_damage(where + f"left out of the {table} view")
    stale = [k for k in stale if k not in damaged]  # damaged and compacted: the parts' rows
    fresh = [k for k in fresh if k not in damaged]  # damaged and new: left out
    branches = []
    if record["parts"]:
        branches.append(_parts_select(root, table, version, record["parts"], stale))
    if fresh or not branches:
        # The zero-row shard gives an empty table its types and, read beside the data shards by
        # name, every column a shard written before that column existed lacks (as nulls). One
        # written by an older schema (``Warehouse.init`` rewrites it) cannot: left out.
        # Without a current one (no stage ran since the schema grew) the shards' own footers
        # say which columns they lack.
        current_empty = _current_empty_shard(root, table)
        keys = fresh + ([EMPTY_SHARD] if current_empty else [])
        if not keys:
            return "", not stale  # no readable file at all: create_views makes it empty
        present = None
        if not current_empty:
            present = _file_columns([shard_file(root, table, k) for k in keys])
        columns = _column_list(table, present)
        files = ", ".join(_path_expr(f"tables/{table}/shard={k}/{SHARD_FILE}") for k in keys)
        branches.append(
            f"SELECT {columns} FROM read_parquet([{files}], union_by_name = true)"
            if len(keys) > 1
            else f"SELECT {columns} FROM read_parquet([{files}])"
        )
    return " UNION ALL ".join(branches), not stale and not fresh


def _current_empty_shard(root: Path, table: str) -> bool:
    """Whether the table's zero-row shard is readable and has the table's current columns."""
    import pyarrow.parquet as pq

    path = shard_file(root, table, EMPTY_SHARD)
    if shard_problem(path, None):
        return False
    # (the schema itself, not an empty table of it: building a table imports pandas, which
    # `da2 sql`'s start must not — tests/test_cli_start.py)
    return pq.read_schema(path).equals(SCHEMAS[table], check_metadata=False)


def _create_table_view(con: Any, name: str, table: str, select: str) -> None:
    if not select:  # not even the zero-row shard reads: an empty view of the right types
        con.register(f"_da2_empty_{table}", SCHEMAS[table].empty_table())
        select = f"SELECT * FROM _da2_empty_{table}"
    con.execute(f"CREATE OR REPLACE VIEW {name} AS {select}")


LOAD = object()  # create_views' default: read the current compacted version's manifest


def create_views(
    con: Any,
    root: Path,
    manifest: Any = LOAD,
    prefix: str = "",
    on_damage: Callable[[str], None] | None = None,
) -> None:
    """Define every table's view over the compacted layer (see ``table_view_select``), then
    the derived views of ``sql/views_*.sql``; a derived view of ``MATERIALISED`` whose tables
    are all unchanged since the compaction then reads its materialised files. The connection
    needs the ``da2_root()`` macro (``Warehouse.connect`` defines it).

    manifest : a compacted version's manifest; None: no compaction (each view reads the
        shards); default (``LOAD``): the current version's (``files.load_manifest``).
    prefix : name the table views ``<prefix><table>`` instead, and define nothing else
        (``versions.version_filter_views`` uses it).
    on_damage : gets one line per damaged shard the views see (left out, or served from the
        compacted version).
    """
    import duckdb

    root = Path(root)
    if manifest is LOAD:
        manifest = load_manifest(root)
    assert manifest is None or isinstance(manifest, dict)
    current = set()
    for table in SCHEMAS:
        check_identifier(table)
        select, is_current = table_view_select(root, table, manifest, on_damage)
        try:
            _create_table_view(con, f"{prefix}{table}", table, select)
        except duckdb.Error as error:  # a compacted part that cannot be read: the shards
            if manifest is None:
                raise
            if on_damage is not None:
                where = f"{COMPACTED}/{manifest['version']}/{table}"
                why = str(error).splitlines()[0][:120]
                on_damage(f"{where}: unreadable ({why}); the {table} view reads its shards")
            select, is_current = table_view_select(root, table, None, on_damage)
            _create_table_view(con, f"{prefix}{table}", table, select)
        if is_current:
            current.add(table)
    if prefix:
        return
    version = manifest["version"] if manifest is not None else ""
    whole = manifest is not None and current.issuperset(SCHEMAS)
    con.execute("SET VARIABLE da2_compacted = ?", [version if whole else ""])
    materialised = (manifest or {}).get("materialised", {})
    hashed = views_hash() if materialised else None
    served = {}  # the materialised views whose tables are current: read from their files
    for name, depends in MATERIALISED.items():
        done = materialised.get(name)
        if done and done["views_hash"] == hashed and current.issuperset(depends):
            served[name] = ", ".join(
                _path_expr(f"{COMPACTED}/{version}/{p['file']}") for p in done["parts"]
            )
    con.execute("SET parquet_metadata_cache = true")  # each footer read once per connection
    for name, statement in _view_statements().items():  # in file order; binding a served
        if name in served:  # view's SQL would read every footer it depends on, for nothing
            files = served[name]
            con.execute(f"CREATE OR REPLACE VIEW {name} AS SELECT * FROM read_parquet([{files}])")
        else:
            con.execute(statement)
