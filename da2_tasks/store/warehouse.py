"""Warehouse I/O: atomic Parquet shards, content-addressed meshes, DuckDB views.

Layout under a warehouse root::

    tables/<table>/shard=<key>/data.parquet   one shard per (table, object|scene|run)
    meshes/<object_id>.ply                    normalised meshes (object frame), written once
    clouds/<scene_id>.npz                     each scene's object points (float32, world frame)
    sources/builtin/                          the embedded procedural set, as mesh files
    cache/                                    Prefect task results (the cache records)
    da2.duckdb                                the same views, for the DuckDB CLI

Parquet is the truth; DuckDB only reads it through one view per table (generated from ``schemas.SCHEMAS``) and the derived views of ``da2_tasks/store/sql/views_*.sql``
(committed SQL). Every shard is written to a temporary file in its own folder and
``os.replace``d, so an interrupted run never leaves a partial shard.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from schemas import PARTITION_KEY, SCHEMAS

SQL_DIR = Path(__file__).resolve().parent / "sql"  # committed SQL, shipped as package data
EMPTY_SHARD = "_empty"
FINGERPRINT_KEY = b"da2.fingerprint"  # Parquet metadata: the cache key of the task that wrote it


class SchemaError(ValueError):
    """Rows that do not match a table's schema."""


@dataclass(frozen=True)
class Warehouse:
    root: Path

    @property
    def tables_dir(self) -> Path:
        return self.root / "tables"

    @property
    def meshes_dir(self) -> Path:
        return self.root / "meshes"

    @property
    def cache_dir(self) -> Path:
        return self.root / "cache"

    @property
    def duckdb_path(self) -> Path:
        return self.root / "da2.duckdb"

    def shard_path(self, table: str, key: str) -> Path:
        return self.tables_dir / table / f"shard={key}" / "data.parquet"

    def mesh_path(self, object_id: str) -> Path:
        return self.meshes_dir / f"{object_id}.ply"

    def init(self) -> Warehouse:
        """Create the folders and a zero-row shard per table, so every view always exists."""
        for table, schema in SCHEMAS.items():
            path = self.shard_path(table, EMPTY_SHARD)
            if not path.exists():
                atomic_write_table(schema.empty_table(), path)
        self.meshes_dir.mkdir(parents=True, exist_ok=True)
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        return self

    def write(
        self, table: str, key: str, rows: pa.Table | dict, fingerprint: str | None = None
    ) -> Path:
        """Validate ``rows`` against the table's schema and write its shard atomically.

        fingerprint : the cache key of the task writing it, kept in the file's metadata, so a
            later cache hit can tell whether the shard on disk is still the one it produced.
        """
        data = to_table(table, rows)
        if fingerprint is not None:
            data = data.replace_schema_metadata(
                {**(data.schema.metadata or {}), FINGERPRINT_KEY: fingerprint.encode()}
            )
        path = self.shard_path(table, key)
        atomic_write_table(data, path)
        return path

    def supersede(self, object_ids: set[str], label: str) -> list[Path]:
        """Move every shard and cloud of these objects to ``superseded/<label>/``.

        For objects replaced by a newer version of the same source (another seed, config or
        normalisation): the views stop seeing them, and nothing is deleted.
        """
        if not object_ids:
            return []
        destination = self.root / "superseded" / label
        moved = []
        for table, key in PARTITION_KEY.items():
            if key not in ("object_id", "scene_id"):
                continue
            for folder in sorted((self.tables_dir / table).glob("shard=*")):
                shard = folder.name.removeprefix("shard=")
                owner = shard if key == "object_id" else shard.rsplit("-", 1)[0]
                if owner in object_ids:
                    target = destination / "tables" / table / folder.name
                    target.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(folder, target)
                    moved.append(target)
        for cloud in sorted((self.root / "clouds").glob("*.npz")):
            if cloud.stem.rsplit("-", 1)[0] in object_ids:
                target = destination / "clouds" / cloud.name
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(cloud, target)
                moved.append(target)
        return moved

    def shard_fingerprint(self, table: str, key: str) -> str | None:
        """The fingerprint a shard was written with (None: no shard, or none recorded)."""
        try:
            metadata = pq.read_schema(self.shard_path(table, key)).metadata or {}
        except (OSError, pa.ArrowInvalid):
            return None
        value = metadata.get(FINGERPRINT_KEY)
        return value.decode() if value is not None else None

    def read(self, table: str, key: str) -> pa.Table:
        return pq.read_table(self.shard_path(table, key), schema=SCHEMAS[table])

    def connect(self, read_only_file: bool = False):
        """An in-memory DuckDB connection with every table as a view.

        Tables added to the schemas after this warehouse was built get their zero-row shard
        here, so the views of an older warehouse stay valid.
        """
        import duckdb

        self.init()
        con = duckdb.connect()
        con.execute("SET VARIABLE da2_root = ?", [str(self.root.resolve())])
        con.execute("CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')")
        _create_views(con)
        return con

    def write_duckdb_file(self) -> Path:
        """(Re)write ``da2.duckdb`` holding the same views, for users of the DuckDB CLI.

        The file's ``da2_root()`` macro holds the warehouse's absolute path as a SQL string
        literal (DDL takes no bound parameters); quotes are escaped.
        """
        import duckdb

        tmp = self.duckdb_path.with_suffix(".duckdb.tmp")
        tmp.unlink(missing_ok=True)
        con = duckdb.connect(str(tmp))
        try:
            literal = "'" + str(self.root.resolve()).replace("'", "''") + "'"
            con.execute("CREATE OR REPLACE MACRO da2_root() AS " + literal)
            _create_views(con)
        finally:
            con.close()
        os.replace(tmp, self.duckdb_path)
        return self.duckdb_path


_TABLE_NAME = re.compile(r"[a-z][a-z0-9_]*")
TABLE_VIEW_SQL = (
    "CREATE OR REPLACE VIEW {table} AS SELECT * EXCLUDE (shard) FROM read_parquet("
    "da2_root() || '/tables/{table}/*/*.parquet', hive_partitioning = true, union_by_name = true)"
)  # one view per table of ``schemas.SCHEMAS``; the zero-row shard=_empty keeps each valid


def _create_views(con) -> None:
    """A view per table (over its shards), then the derived views of ``sql/views_*.sql``.

    View DDL takes no bound parameters: table names come from ``schemas.SCHEMAS`` (checked to
    be plain identifiers), the root from the ``da2_root()`` macro.
    """
    for table in SCHEMAS:
        if not _TABLE_NAME.fullmatch(table):
            raise SchemaError(f"table name {table!r} is not a plain identifier")
        con.execute(TABLE_VIEW_SQL.format(table=table))
    for sql_file in sorted(SQL_DIR.glob("views_*.sql")):
        con.execute(sql_file.read_text())


def to_table(table: str, rows: pa.Table | dict) -> pa.Table:
    """Rows as a pyarrow Table of exactly the table's schema (column order, types)."""
    schema = SCHEMAS[table]
    try:
        if isinstance(rows, pa.Table):
            return rows.select(schema.names).cast(schema)
        missing = set(schema.names) - set(rows)
        extra = set(rows) - set(schema.names)
        if missing or extra:
            raise SchemaError(
                f"{table}: missing columns {sorted(missing)}, unknown {sorted(extra)}"
            )
        return pa.Table.from_pydict({name: rows[name] for name in schema.names}, schema=schema)
    except (pa.ArrowInvalid, pa.ArrowTypeError, KeyError) as error:
        raise SchemaError(f"{table}: {error}") from error


def _temp_prefix() -> str:
    """Temp files carry their writer's PID, so a later run can tell abandoned ones."""
    return f".{os.getpid()}-"


def remove_abandoned_temp_files(root: Path) -> list[Path]:
    """Delete temp files whose writer is gone (killed mid-write); those of live writers stay.

    They are invisible to the views (not ``*.parquet``) but would pile up after kills.
    """
    removed = []
    for path in Path(root).rglob(".*.tmp"):
        pid_text = path.name[1:].split("-", 1)[0]
        if not pid_text.isdigit():
            continue
        try:
            os.kill(int(pid_text), 0)
            continue  # the writer is alive: its write is in progress
        except ProcessLookupError:
            pass
        except PermissionError:
            continue  # alive, another user's
        path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _umask_mode() -> int:
    """Permissions an ordinary new file gets (mkstemp makes 0600 files)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_table(data: pa.Table, path: Path) -> None:
    """Write a Parquet file via a temp file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_temp_prefix(), suffix=".parquet.tmp")
    os.close(fd)
    try:
        pq.write_table(data, tmp, compression="zstd")
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(data: bytes, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_temp_prefix(), suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_public(data: bytes, path: Path) -> Path:
    """``atomic_write_bytes``, then world-readable (reports are for people to open and share)."""
    atomic_write_bytes(data, path)
    os.chmod(path, 0o644)
    return path


def fixed_width(table: pa.Table, column: str, width: int) -> np.ndarray:
    """A fixed_size_list column as an (n, width) float64 array (zero-copy where possible)."""
    values = table.column(column).combine_chunks().flatten().to_numpy(zero_copy_only=False)
    return np.asarray(values, dtype=np.float64).reshape(-1, width)
