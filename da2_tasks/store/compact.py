"""The compacted query layer: few sorted Parquet files per table that the views read.

Per-object shards (``tables/<table>/shard=<key>/data.parquet``) stay the unit of caching and
of atomic writes. Reading them directly does not scale: at 10 k objects a table has 10 k
files, and a view over a glob with ``union_by_name`` opens every footer each time a connection
is made. A compaction packs each table's shards into a few row-group-sized files::

    compacted/CURRENT                          {"version": "<v>"}: the version the views read
    compacted/<v>/manifest.json                per table: every shard compacted (size, mtime)
                                               and which part file holds its rows
    compacted/<v>/<table>/part-<v>-<i>.parquet  rows sorted by shard key, with a ``_shard``
                                               column naming the shard each row came from

A version is built in its own folder and published by replacing ``CURRENT`` atomically: a
compaction that crashes leaves the previous version current, and the views never see a
half-built one. Compaction is incremental: a part whose shards are all unchanged (same size and
mtime as recorded) is hard-linked into the new version; only the parts holding a changed or
removed shard (and parts too small to keep) are re-packed, from their own rows plus the changed
shards.

``create_views`` (what ``Warehouse.connect``, ``da2 sql`` and ``da2.duckdb`` read) defines
each table's view as its compacted parts minus the rows of shards changed or removed since,
plus those shards' current files: exactly the rows of the per-shard views. Its cost: one
``stat`` per table whose folder is untouched since the compaction (every writer bumps the
folder's mtime, ``warehouse.note_write``); for a touched table one ``stat`` per shard and the
footers of the changed shards only.

Damage (the reliability contract of ``warehouse.py``): a changed or new shard whose footer
cannot be read is left out of its view and named through ``on_damage``; a shard whose rows are
in the compacted version but whose file is now unreadable or missing (its folder still there)
keeps its compacted rows — as they were when compacted, read intact then — and is named too.
An untouched table folder is not looked into, so a file damaged in place without its folder
changing is served from its compacted copy unnamed: ``da2 verify`` and the start-of-run check
of ``da2 dataset`` find it against ``manifest.json``, and that run rewrites it. Both paths
therefore serve the same rows for a damaged shard. A compaction agrees with them: a changed or
new shard it cannot read is named (``on_damage``, ``CompactionReport.damaged``) and left out of
the new version — or, when the previous version held its rows, those rows are kept — and its
record stays unlike its file, so it still counts as changed: the views go on treating it as
above, and the next compaction reads it again (once a run has repaired it, its new rows). The
rest of the warehouse compacts.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from da2_tasks.config import CompactionConfig
from da2_tasks.store.warehouse import (
    DIR_MTIMES_MARKER,
    EMPTY_SHARD,
    SQL_DIR,
    SchemaError,
    Warehouse,
    _cheap_problem,
    _check_identifier,
    atomic_write_bytes,
    atomic_write_table,
)
from da2_tasks.store.warehouse import (
    note_write as note_write,  # re-exported: the writers' hook the views rely on
)
from schemas import SCHEMAS

COMPACTED = "compacted"
CURRENT = "CURRENT"
MANIFEST = "manifest.json"
SHARD_COLUMN = "_shard"  # the shard key of each compacted row (hidden by the views)
SHARD_FILE = "data.parquet"
SHARDS_FILE = "shards.json"  # per table and version: every shard's (size, mtime), part keys
MANIFEST_FORMAT = 2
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


def _view_statements() -> dict[str, str]:
    """Each derived view's SQL (``CREATE OR REPLACE VIEW name AS ...``), comments removed."""
    import re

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
    import re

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


# Materialised rows are written in this order where a query prunes by it (none now: pair_payload
# sorted by (label, max_payload_kg) made payload_label_disagreement 1.5 s instead of 1.7 s at
# 10 k objects but payload_measures, which sorts by object, 16–28 s instead of 3.5 s).
MATERIALISED_ORDER: dict[str, str] = {}
# Snappy, not zstd: the materialised files are read whole by the full-scan queries, and
# decoding zstd costs ~4× more CPU than the scan itself (20 M doubles: 0.3 s vs 1.2 s).
MATERIALISED_COMPRESSION = "snappy"
# Each materialised view -> the tables it depends on: when none of those changed since the
# compaction, the view reads its stored rows; otherwise it is computed from the tables.
MATERIALISED: dict[str, tuple[str, ...]] = {
    name: view_tables(name, _view_statements()) for name in MATERIALISED_VIEWS
}


class CompactionError(RuntimeError):
    """A compacted version that cannot be read (named, with the reason)."""


@dataclass(frozen=True)
class CompactionReport:
    version: str
    seconds: float
    tables_rebuilt: tuple[str, ...]  # tables whose parts changed
    shards_read: int  # changed shards read from their files
    parts_written: int
    parts_kept: int  # unchanged parts hard-linked from the previous version
    rows: dict[str, int]  # rows per table in the new version
    damaged: tuple[str, ...] = ()  # one line per changed shard that could not be read

    def line(self) -> str:
        rebuilt = ", ".join(self.tables_rebuilt) or "none"
        damaged = f"; {len(self.damaged)} damaged shards not read" if self.damaged else ""
        return (
            f"compacted version {self.version} in {self.seconds:.1f} s: "
            f"{self.shards_read} shards read, {self.parts_written} parts written, "
            f"{self.parts_kept} kept; tables rebuilt: {rebuilt}{damaged}"
        )


# ------------------------------------------------------------------------- shards on disk


def scan_shards(root: Path, table: str) -> dict[str, tuple[int, int]]:
    """Every shard of a table: key -> (size [bytes], mtime [ns]) of its data file."""
    folder = Path(root) / "tables" / table
    found: dict[str, tuple[int, int]] = {}
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return found
    for entry in entries:
        if not entry.name.startswith("shard="):
            continue
        try:
            st = os.stat(os.path.join(entry.path, SHARD_FILE))
        except FileNotFoundError:
            continue  # a folder whose shard was moved away (supersede) or not yet written
        found[entry.name[len("shard=") :]] = (st.st_size, st.st_mtime_ns)
    return found


def shard_file(root: Path, table: str, key: str) -> Path:
    return Path(root) / "tables" / table / f"shard={key}" / SHARD_FILE


def _dir_mtime(root: Path, table: str) -> int | None:
    try:
        return os.stat(Path(root) / "tables" / table).st_mtime_ns
    except FileNotFoundError:
        return None


def _settled_dir_mtime(root: Path, table: str, margin_s: float) -> int | None:
    """A table folder's mtime, once it is at least ``margin_s`` old: a write just after this
    read then gets a later timestamp (file-system clocks tick coarsely), never the same one.
    A folder dated further ahead than that (a writer on a machine whose clock runs ahead, on
    shared storage) is returned at once: waiting for it would never end, and a later write still
    gets another timestamp, so the views still see it."""
    while True:
        mtime = _dir_mtime(root, table)
        age = None if mtime is None else time.time_ns() - mtime
        if age is None or age >= margin_s * 1e9 or age < -margin_s * 1e9:
            return mtime
        time.sleep(margin_s)


# ------------------------------------------------------------------------- versions


def compacted_dir(root: Path) -> Path:
    return Path(root) / COMPACTED


def current_version(root: Path) -> str | None:
    """The version ``CURRENT`` names (None: never compacted)."""
    try:
        data = json.loads((compacted_dir(root) / CURRENT).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as error:
        raise CompactionError(f"{compacted_dir(root) / CURRENT}: unreadable ({error})") from error
    return str(data["version"])


def load_manifest(root: Path, version: str | None = None) -> dict | None:
    """The manifest of a version (default: the current one); None when never compacted."""
    version = version if version is not None else current_version(root)
    if version is None:
        return None
    path = compacted_dir(root) / version / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CompactionError(f"{path}: unreadable ({error})") from error
    if manifest.get("format") != MANIFEST_FORMAT:
        raise CompactionError(
            f"{path}: format {manifest.get('format')!r}, expected {MANIFEST_FORMAT} "
            "(run da2 compact)"
        )
    return manifest


def load_table_shards(root: Path, manifest: dict, table: str) -> dict:
    """A table's shard record in a version: {"shards": {key: [size, mtime]}, "parts": [...]}
    with each part's keys (kept apart from the manifest, which stays small)."""
    entry = manifest["tables"].get(table)
    if entry is None:
        return {"shards": {}, "parts": []}
    path = compacted_dir(root) / manifest["version"] / table / SHARDS_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CompactionError(f"{path}: unreadable ({error})") from error


def _views_hash() -> str:
    import hashlib

    digest = hashlib.sha256()
    for sql_file in sorted(SQL_DIR.glob("views_*.sql")):
        digest.update(sql_file.read_bytes())
    return digest.hexdigest()[:16]


def _new_version() -> str:
    """Sortable by time; carries the writer's PID so a crashed build can be told apart."""
    return f"{time.time_ns():020d}-{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _conform(table: str, data: pa.Table, source: Path) -> pa.Table:
    """A shard's rows as exactly the table's current schema (older shards lack new nullable
    columns: those are filled with nulls, as ``union_by_name`` does)."""
    schema = SCHEMAS[table]
    if data.schema.remove_metadata().equals(schema.remove_metadata()):
        return data.replace_schema_metadata(schema.metadata)  # the usual case: current schema
    columns = []
    for f in schema:
        if f.name in data.column_names:
            columns.append(data.column(f.name))
        elif f.nullable:
            columns.append(pa.nulls(data.num_rows, f.type))
        else:
            raise SchemaError(f"{source}: column {f.name!r} missing")
    try:
        return pa.Table.from_arrays(columns, schema=schema.remove_metadata()).cast(schema)
    except (pa.ArrowInvalid, pa.ArrowTypeError) as error:
        raise SchemaError(f"{source}: {error}") from error


def _with_shard(data: pa.Table, key: str) -> pa.Table:
    indices = pa.array(np.zeros(data.num_rows, dtype=np.int32))
    column = pa.DictionaryArray.from_arrays(indices, pa.array([key], pa.string()))
    return data.append_column(SHARD_COLUMN, column.cast(pa.string()))


def _read_shard(root: Path, table: str, key: str) -> pa.Table:
    path = shard_file(root, table, key)
    return _with_shard(_conform(table, pq.read_table(path), path), key)


def _read_shard_or_problem(root: Path, table: str, key: str) -> pa.Table | str:
    """A changed shard's rows, or why its file cannot be read (worded as ``_cheap_problem``,
    the views' check). Rows that do not fit the schema still raise SchemaError."""
    try:
        return _read_shard(root, table, key)
    except FileNotFoundError:
        return "missing"
    except (OSError, pa.ArrowException) as error:  # pyarrow's ArrowInvalid: not Parquet
        return f"not a readable Parquet file ({str(error).splitlines()[0][:80]})"


def compact(
    wh: Warehouse | Path,
    config: CompactionConfig | None = None,
    on_damage: Callable[[str], None] | None = None,
) -> CompactionReport:
    """Build a new compacted version from the shards on disk and make it current.

    Incremental: parts whose shards are unchanged are reused (hard links); the rest are
    re-packed. The derived views of ``MATERIALISED`` are computed once over the new version and
    stored beside it. Old versions beyond ``keep_versions`` and abandoned builds are removed.

    on_damage : gets one line per changed shard that cannot be read (path, reason, and whether
        it was left out or its previous compacted rows kept; module docstring); the lines are in
        the report's ``damaged`` too.
    """
    config = config or CompactionConfig()
    root = Path(wh.root if isinstance(wh, Warehouse) else wh)
    started = time.perf_counter()
    previous_version = current_version(root)
    previous = load_manifest(root, previous_version) if previous_version else None
    version = _new_version()
    out = compacted_dir(root) / version
    out.mkdir(parents=True)
    manifest: dict = {
        "format": MANIFEST_FORMAT,
        "version": version,
        "dir_mtimes": (root / "tables" / DIR_MTIMES_MARKER).exists(),
        "tables": {},
        "materialised": {},
    }
    rebuilt, rows_per_table, damaged = [], {}, []
    n_read = n_written = n_kept = 0
    try:
        for table in SCHEMAS:
            old = (
                load_table_shards(root, previous, table)
                if previous
                else {"shards": {}, "parts": []}
            )
            dir_mtime = _settled_dir_mtime(root, table, config.racy_margin_s)
            entry, stats = _compact_table(root, table, old, previous_version, out, version, config)
            for key, problem in sorted(stats["damaged"].items()):
                fate = "its compacted rows kept" if key in old["shards"] else "left out"
                line = f"tables/{table}/shard={key}/{SHARD_FILE}: {problem}; {fate} in {version}"
                damaged.append(line)
                if on_damage is not None:
                    on_damage(line)
            atomic_write_bytes(json.dumps(entry).encode(), out / table / SHARDS_FILE)
            manifest["tables"][table] = {
                "parts": [{"file": p["file"], "rows": p["rows"]} for p in entry["parts"]],
                "dir_mtime_ns": dir_mtime,
                "n_shards": len(entry["shards"]),
            }
            rows_per_table[table] = sum(p["rows"] for p in entry["parts"])
            n_read += stats["read"]
            n_written += stats["written"]
            n_kept += stats["kept"]
            if stats["written"] or stats["dropped"]:
                rebuilt.append(table)
        manifest["materialised"] = _materialise(
            root, manifest, out, version, config, previous, set(rebuilt)
        )
        atomic_write_bytes(json.dumps(manifest).encode(), out / MANIFEST)
        atomic_write_bytes(json.dumps({"version": version}).encode(), compacted_dir(root) / CURRENT)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    _remove_old_versions(root, version, config.keep_versions)
    return CompactionReport(
        version=version,
        seconds=time.perf_counter() - started,
        tables_rebuilt=tuple(rebuilt),
        shards_read=n_read,
        parts_written=n_written,
        parts_kept=n_kept,
        rows=rows_per_table,
        damaged=tuple(damaged),
    )


def _materialise(
    root: Path, manifest: dict, out: Path, version: str, config, previous, rebuilt: set[str]
) -> dict:
    """Compute each view of ``MATERIALISED`` once over the new version, in order; its files +
    the hash of the committed view SQL they were computed with. A view whose tables were not
    rebuilt and whose SQL is unchanged keeps the previous version's files (hard links). Each
    view, once stored, is read from its files by the views built after it."""
    import duckdb

    done = {}
    views_hash = _views_hash()
    for name, depends in MATERIALISED.items():
        old = (previous or {}).get("materialised", {}).get(name)
        if old and old["views_hash"] == views_hash and not rebuilt.intersection(depends):
            (out / name).mkdir(parents=True, exist_ok=True)
            for part in old["parts"]:
                source = compacted_dir(root) / previous["version"] / part["file"]
                try:
                    os.link(source, out / part["file"])
                except OSError:
                    shutil.copy2(source, out / part["file"])
            done[name] = old
    if len(done) == len(MATERIALISED):
        return done
    con = duckdb.connect()
    con.execute("SET enable_progress_bar = false")
    try:
        con.execute("SET VARIABLE da2_root = ?", [str(root.resolve())])
        con.execute("CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')")
        create_views(con, root, manifest)
        for name in MATERIALISED:
            relative = f"{name}/part-{version}-00000.parquet"
            target = _quote(str(out / relative))
            if name not in done:
                started = time.perf_counter()
                (out / name).mkdir(parents=True, exist_ok=True)
                order = MATERIALISED_ORDER.get(name)
                select = f"SELECT * FROM {name}" + (f" ORDER BY {order}" if order else "")
                con.execute(
                    f"COPY ({select}) TO {target} (FORMAT parquet, COMPRESSION "
                    f"{MATERIALISED_COMPRESSION}, ROW_GROUP_SIZE {int(config.row_group_rows)})"
                )
                rows = con.sql(f"SELECT count(*) FROM read_parquet({target})").fetchall()[0][0]
                done[name] = {
                    "parts": [{"file": relative, "rows": rows}],
                    "views_hash": views_hash,
                    "seconds": round(time.perf_counter() - started, 3),
                }
            files = ", ".join(_quote(str(out / p["file"])) for p in done[name]["parts"])
            con.execute(f"CREATE OR REPLACE VIEW {name} AS SELECT * FROM read_parquet([{files}])")
        return done
    finally:
        con.close()


def _compact_table(
    root: Path,
    table: str,
    old: dict,
    old_version: str | None,
    out: Path,
    version: str,
    config: CompactionConfig,
) -> tuple[dict, dict]:
    import pyarrow.compute as pc  # compaction only: not at every connection's import

    current = scan_shards(root, table)
    old_shards = {k: tuple(v) for k, v in old["shards"].items()}
    changed = {k for k, stat in current.items() if old_shards.get(k) != stat}
    removed = set(old_shards) - set(current)
    # A compacted shard whose file is gone from its folder is damage, not a removal (a removed
    # or superseded shard takes its folder): its compacted rows stay, as the views serve them.
    damaged = {k: "missing" for k in removed if shard_file(root, table, k).parent.is_dir()}
    removed -= set(damaged)
    stale = changed | removed
    small = config.small_part_fraction * config.part_rows
    keep, dirty = [], []
    for part in old["parts"]:  # nothing changed: every part stays, whatever its size
        if stale and (stale.intersection(part["keys"]) or part["rows"] < small):
            dirty.append(part)
        else:
            keep.append(part)
    folder = out / table
    folder.mkdir(parents=True, exist_ok=True)
    parts = []
    for part in keep:  # unchanged: the same file, linked into the new version
        source = compacted_dir(root) / old_version / part["file"]
        target = out / part["file"]
        try:
            os.link(source, target)
        except OSError:
            shutil.copy2(source, target)
        parts.append(part)
    written = buffered = 0
    buffer: list[pa.Table] = []

    def flush() -> None:
        nonlocal written, buffered
        rows = pa.concat_tables(buffer).combine_chunks()
        buffer.clear()
        buffered = 0
        order = pc.sort_indices(rows, sort_keys=[(SHARD_COLUMN, "ascending")])
        rows = rows.take(order)  # stable: each shard's rows keep their order
        name = f"{table}/part-{version}-{written:05d}.parquet"
        pq.write_table(rows, out / name, compression="zstd", row_group_size=config.row_group_rows)
        keys = pc.unique(rows.column(SHARD_COLUMN)).to_pylist()
        parts.append({"file": name, "rows": rows.num_rows, "keys": sorted(keys)})
        written += 1

    to_read = sorted(k for k in changed if k != EMPTY_SHARD)
    for piece in _pieces(root, table, dirty, old_version, stale, to_read, config, damaged):
        if not piece.num_rows:
            continue
        if buffer and buffered + piece.num_rows > config.part_rows:
            flush()  # parts hold whole shards: cut before the piece that would overflow
        buffer.append(piece)
        buffered += piece.num_rows
    if buffer:
        flush()
    parts.sort(key=lambda p: p["keys"][0] if p["keys"] else "")
    # A damaged shard's record is its previous one (its rows kept) or none (left out): never
    # its file's stat, so it stays changed for the views and the next compaction.
    record = {k: v for k, v in current.items() if k not in damaged}
    record |= {k: old_shards[k] for k in damaged if k in old_shards}
    entry = {"shards": {k: list(v) for k, v in sorted(record.items())}, "parts": parts}
    stats = {
        "read": len(to_read) - len(set(damaged).intersection(to_read)),
        "written": written,
        "kept": len(keep),
        "dropped": len(dirty),
        "damaged": damaged,
    }
    return entry, stats


def _pieces(root, table, dirty, old_version, stale, to_read, config, damaged: dict[str, str]):
    """The rows to re-pack, a whole shard at a time at most: the unchanged shards of dirty
    parts (read from the part, cheaper than from the shards), then the changed shards in key
    order, read by a thread pool a batch at a time (memory stays about one part's worth).

    damaged : {key: problem}, filled in with each changed shard that cannot be read; at the
        end, the rows the dirty parts hold of those previously compacted are re-packed as they
        were (what the views serve for them).
    """
    import pyarrow.compute as pc

    stale_keys = pa.array(sorted(stale), pa.string())
    for part in dirty:
        data = pq.read_table(compacted_dir(root) / old_version / part["file"])
        yield data.filter(pc.invert(pc.is_in(data.column(SHARD_COLUMN), stale_keys)))
    batch = max(1, config.read_threads) * 16
    with ThreadPoolExecutor(max_workers=max(1, config.read_threads)) as pool:
        for start in range(0, len(to_read), batch):
            keys = to_read[start : start + batch]
            for key, piece in zip(
                keys, pool.map(lambda k: _read_shard_or_problem(root, table, k), keys), strict=True
            ):
                if isinstance(piece, str):
                    damaged[key] = piece
                else:
                    yield piece
    kept = pa.array(sorted(set(damaged).intersection(stale)), pa.string())
    for part in dirty if len(kept) else []:  # the damaged shards' compacted rows, unchanged
        if set(kept.to_pylist()).intersection(part["keys"]):
            data = pq.read_table(compacted_dir(root) / old_version / part["file"])
            yield data.filter(pc.is_in(data.column(SHARD_COLUMN), kept))


def _remove_old_versions(root: Path, current: str, keep: int) -> list[Path]:
    """Delete versions older than the ``keep`` newest published ones, and abandoned builds
    (a folder newer than none of them whose builder is dead); a live build stays."""
    folder = compacted_dir(root)
    versions = sorted(p for p in folder.iterdir() if p.is_dir())
    published = [p for p in versions if (p / MANIFEST).exists()]
    kept = {p.name for p in published if p.name <= current}
    kept = set(sorted(kept)[-max(1, keep) :]) | {current}
    removed = []
    for path in versions:
        if path.name in kept:
            continue
        pid_text = path.name.rsplit("-", 1)[-1]
        if not (path / MANIFEST).exists() and pid_text.isdigit() and _pid_alive(int(pid_text)):
            continue  # another process is building this version now
        if path.name > current and (path / MANIFEST).exists():
            continue  # published by a concurrent compaction after ours
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    return removed


# ------------------------------------------------------------------------- views


def _quote(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def _path_expr(relative: str) -> str:
    """A path under the warehouse as SQL: the root from the ``da2_root()`` macro."""
    return "da2_root() || " + _quote("/" + relative)


def _column_list(table: str) -> str:
    return ", ".join('"' + f.name.replace('"', '""') + '"' for f in SCHEMAS[table])


def _parts_select(table: str, version: str, parts: list[dict], stale: list[str]) -> str:
    files = ", ".join(_path_expr(f"{COMPACTED}/{version}/{p['file']}") for p in parts)
    where = ""
    if stale:
        where = f" WHERE {SHARD_COLUMN} NOT IN ({', '.join(_quote(k) for k in stale)})"
    return f"SELECT {_column_list(table)} FROM read_parquet([{files}]){where}"


def table_view_select(
    root: Path,
    table: str,
    manifest: dict | None,
    on_damage: Callable[[str], None] | None = None,
) -> tuple[str, bool]:
    """The SELECT of a table's view, and whether it reads the compacted files only.

    Compacted parts minus the rows of shards changed or removed since, plus the current files
    of shards not (or no longer) in the compaction; columns in the schema's order. With the
    writers' folder-mtime hook (``note_write``) an untouched table costs one ``stat``;
    otherwise every shard is ``stat``-ed (exact either way) and the changed ones' footers
    read: a damaged one is named through ``on_damage`` and left out, or, when the compacted
    version holds its rows, served from there (module docstring).
    """
    entry = (manifest or {}).get("tables", {}).get(table)
    if manifest is None or entry is None:
        current, record = scan_shards(root, table), {"shards": {}, "parts": []}
    else:
        marker = (Path(root) / "tables" / DIR_MTIMES_MARKER).exists()
        untouched = entry["dir_mtime_ns"] is not None and (
            _dir_mtime(root, table) == entry["dir_mtime_ns"]
        )
        if manifest.get("dir_mtimes") and marker and untouched and entry["parts"]:
            return _parts_select(table, manifest["version"], entry["parts"], []), True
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
        problem = _cheap_problem(shard_file(root, table, key), None)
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
    columns = _column_list(table)
    branches = []
    if record["parts"]:
        branches.append(_parts_select(table, manifest["version"], record["parts"], stale))
    if fresh or not branches:
        keys = fresh or [EMPTY_SHARD]  # the zero-row shard gives an empty table its types
        if not fresh and _cheap_problem(shard_file(root, table, EMPTY_SHARD), None):
            return "", not stale  # no readable file at all: create_views makes it empty
        files = ", ".join(_path_expr(f"tables/{table}/shard={k}/{SHARD_FILE}") for k in keys)
        branches.append(
            f"SELECT {columns} FROM read_parquet([{files}], union_by_name = true)"
            if len(keys) > 1
            else f"SELECT {columns} FROM read_parquet([{files}])"
        )
    return " UNION ALL ".join(branches), not stale and not fresh


def _create_table_view(con, name: str, table: str, select: str) -> None:
    if not select:  # not even the zero-row shard reads: an empty view of the right types
        con.register(f"_da2_empty_{table}", SCHEMAS[table].empty_table())
        select = f"SELECT * FROM _da2_empty_{table}"
    con.execute(f"CREATE OR REPLACE VIEW {name} AS {select}")


_LOAD = object()  # create_views' default: read the current compacted version's manifest


def create_views(
    con,
    root: Path,
    manifest=_LOAD,
    prefix: str = "",
    on_damage: Callable[[str], None] | None = None,
) -> None:
    """Define every table's view over the compacted layer (see ``table_view_select``), then
    the derived views of ``sql/views_*.sql``; a derived view of ``MATERIALISED`` whose tables
    are all unchanged since the compaction then reads its materialised files. The connection
    needs the ``da2_root()`` macro (``Warehouse.connect`` defines it).

    manifest : a compacted version's manifest; None: no compaction (each view reads the
        shards); default: the current version's (``load_manifest``).
    prefix : name the table views ``<prefix><table>`` instead, and define nothing else
        (version_filter_views uses it).
    on_damage : gets one line per damaged shard the views see (left out, or served from the
        compacted version).
    """
    import duckdb

    root = Path(root)
    if manifest is _LOAD:
        manifest = load_manifest(root)
    assert manifest is None or isinstance(manifest, dict)
    current = set()
    for table in SCHEMAS:
        _check_identifier(table)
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
    whole = manifest is not None and current.issuperset(SCHEMAS)
    con.execute("SET VARIABLE da2_compacted = ?", [manifest["version"] if whole else ""])
    materialised = (manifest or {}).get("materialised", {})
    views_hash = _views_hash() if materialised else None
    served = {}  # the materialised views whose tables are current: read from their files
    for name, depends in MATERIALISED.items():
        done = materialised.get(name)
        if done and done["views_hash"] == views_hash and current.issuperset(depends):
            served[name] = ", ".join(
                _path_expr(f"{COMPACTED}/{manifest['version']}/{p['file']}") for p in done["parts"]
            )
    con.execute("SET parquet_metadata_cache = true")  # each footer read once per connection
    for name, statement in _view_statements().items():  # in file order; binding a served
        if name in served:  # view's SQL would read every footer it depends on, for nothing
            files = served[name]
            con.execute(f"CREATE OR REPLACE VIEW {name} AS SELECT * FROM read_parquet([{files}])")
        else:
            con.execute(statement)


# ------------------------------------------------------------------------- dataset versions

VERSION_PREFIX = "da2_all_"  # the unfiltered views under version_filter_views
LATEST = "latest"  # version_filter_views: the latest run's version (the current dataset)


def record_dataset_version(
    wh: Warehouse, run_id: str, object_ids: Iterable[str], fingerprint: str | None = None
) -> Path:
    """Write the ``dataset_versions`` shard of a run: the objects its sources produced.

    The current dataset is the latest run's version; an object whose source file was removed
    is simply absent from later versions, and its rows (and earlier versions) stay.
    """
    import datetime as dt

    ids = sorted(set(object_ids))
    now = dt.datetime.now(dt.UTC)
    return wh.write(
        "dataset_versions",
        run_id,
        {"run_id": [run_id] * len(ids), "object_id": ids, "recorded_at": [now] * len(ids)},
        fingerprint,
    )


def dataset_version_ids(con) -> list[str]:
    """Run ids with a recorded dataset version, oldest first."""
    rows = con.sql(
        "select run_id from dataset_versions group by run_id order by max(recorded_at)"
    ).fetchall()
    return [r[0] for r in rows]


def version_filter_views(
    con, root: Path, run_id: str, on_damage: Callable[[str], None] | None = None
) -> None:
    """Redefine the views of a connection so they show the dataset as of run ``run_id``.

    Tables with an ``object_id`` column keep the objects of that run's version; ``runs`` and
    ``dataset_versions`` keep that run and the earlier ones (so the score settings are that
    run's); ``run_id`` "latest" is the latest run's version, the current dataset (the plain
    views show every object the warehouse holds, also those whose source files were removed
    since). The unfiltered views stay available as ``da2_all_<table>``. Raises ValueError
    naming the known versions when ``run_id`` has none. A damaged shard is handled (and
    named through ``on_damage``) as by ``create_views``.
    """
    known = dataset_version_ids(con)
    if run_id == LATEST and known:
        run_id = known[-1]
    if run_id not in known:
        shown = ", ".join(known[-5:]) or "none recorded"
        raise ValueError(f"no dataset version for run {run_id!r} (latest: {shown})")
    create_views(con, root, prefix=VERSION_PREFIX, on_damage=on_damage)
    run = _quote(run_id)
    objects = f"SELECT object_id FROM {VERSION_PREFIX}dataset_versions WHERE run_id = {run}"
    cutoff = f"(SELECT max(recorded_at) FROM {VERSION_PREFIX}dataset_versions WHERE run_id = {run})"
    for table, schema in SCHEMAS.items():
        base = f"{VERSION_PREFIX}{table}"
        if table == "dataset_versions":
            where = f"recorded_at <= {cutoff}"
        elif table == "runs":
            where = (
                f"finished_at <= (SELECT finished_at FROM {VERSION_PREFIX}runs "
                f"WHERE run_id = {run}) OR run_id = {run}"
            )
        elif "object_id" in schema.names:
            where = f"object_id IN ({objects})"
        else:
            continue
        con.execute(f"CREATE OR REPLACE VIEW {table} AS SELECT * FROM {base} WHERE {where}")
    for sql_file in sorted(SQL_DIR.glob("views_*.sql")):  # computed over the version's rows,
        con.execute(sql_file.read_text())  # never from the (whole-warehouse) materialised files
    con.execute("SET VARIABLE da2_compacted = ''")  # nor from cached query results


# ------------------------------------------------------------------------- cached query results


def connect(root: Path, on_damage: Callable[[str], None] | None = None):
    """An in-memory DuckDB connection with the ``da2_root()`` macro and ``create_views``
    (``Warehouse.connect`` without its sandbox and version options)."""
    return Warehouse(Path(root)).connect(on_damage=on_damage)


QUERY_CACHE = "queries"  # under a compacted version: results of committed queries


def whole_version(root: Path, manifest=_LOAD) -> str | None:
    """The compacted version whose files alone hold every table's rows (no shard changed,
    added or removed since; the check ``create_views`` makes, here without DuckDB: one
    ``stat`` per untouched table); None otherwise (or never compacted, or unreadable)."""
    root = Path(root)
    try:
        manifest = load_manifest(root) if manifest is _LOAD else manifest
    except CompactionError:
        return None
    if not isinstance(manifest, dict):
        return None
    for table in SCHEMAS:
        if not table_view_select(root, table, manifest, None)[1]:
            return None
    return str(manifest["version"])


def query_result_path(root: Path, version: str, name: str, sql: str, params: dict) -> Path:
    """Where a committed query's result over a compacted version is stored: keyed by the
    query's text, its parameters and the derived views' SQL."""
    import hashlib

    blob = json.dumps([sql, sorted((k, str(v)) for k, v in params.items()), _views_hash()])
    key = hashlib.sha256(blob.encode()).hexdigest()[:16]
    return compacted_dir(root) / version / QUERY_CACHE / f"{name}-{key}.parquet"


def stored_query_result(root: Path, name: str, sql: str, params: dict) -> Path | None:
    """The stored result of a committed query (``cached_query``) that a connection to
    ``root`` would read back now, or None: the file exists, and the current compacted
    version holds every table's rows. For a reader that needs no connection (``da2 sql
    --query`` prints a stored answer without opening DuckDB)."""
    version = whole_version(root)
    if version is None:
        return None
    path = query_result_path(root, version, name, sql, params)
    return path if path.is_file() else None


def _write_query_result(result: pa.Table, path: Path) -> None:
    """Atomically, snappy-compressed in DuckDB-sized row groups: a stored result is read back
    whole (a bulk one in parallel by row group), or by its first row group only (``da2 sql``
    prints the first rows of a bulk answer)."""
    atomic_write_table(
        result, path, MATERIALISED_COMPRESSION, row_group_size=CompactionConfig().row_group_rows
    )


def cached_query(
    con, name: str, sql: str, params: dict, run, max_rows: int | None = None
) -> pa.Table:
    """A committed query's result, computed once per compacted version.

    When the connection's views read a compacted version with no newer shard (create_views
    records it), the result of ``run()`` is stored beside that version, keyed by the query's
    text, its parameters and the derived views' SQL (``query_result_path``), and later calls
    read it back; a new compaction starts afresh. Otherwise ``run()`` is simply called.
    ``run`` returns a pyarrow Table (``run_query`` passes its own body). A result of more
    than ``max_rows`` rows (default ``CompactionConfig.cache_max_rows``) is returned and not
    stored; the run's end (``flows.finish.warm_query_cache``) stores the parameterless
    queries' results whatever their size.
    """
    import contextlib

    import duckdb

    try:
        version = con.sql("SELECT getvariable('da2_compacted')").fetchall()[0][0]
        root = Path(con.sql("SELECT da2_root()").fetchall()[0][0])
    except duckdb.Error:  # a connection made without create_views
        version = None
    if not version:
        return run()
    path = query_result_path(root, version, name, sql, params)
    if path.exists():
        try:  # one file: ParquetFile, not read_table, whose pyarrow.dataset import alone
            return pq.ParquetFile(path).read()  # costs a fresh process 0.3 s
        except (OSError, pa.ArrowInvalid):
            pass  # damaged: computed again below
    result = run()
    limit = CompactionConfig().cache_max_rows if max_rows is None else max_rows
    if result.num_rows > limit:
        return result  # a bulk answer: computed each time, never copied beside the version
    if (compacted_dir(root) / version).is_dir():  # not removed by a newer compaction meanwhile
        with contextlib.suppress(OSError):  # a read-only warehouse: the result still returns
            _write_query_result(result, path)
    return result
